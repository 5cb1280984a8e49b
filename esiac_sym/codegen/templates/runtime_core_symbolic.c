    if (yd) {  /* the caller's reference instead of the generated one */
      if (!@{p}finite(yd, @{E}NYD)) status = @{E}E_REFERENCE;
      else {
        @{n}_controller_eval(x, yd, ctx->delta_hat, ucalc);
        @{n}_cost_integrand_eval(x, yd, F);
      }
    } else {
      tt[0] = t;
      @{n}_runtime_core_eval(tt, x, ctx->delta_hat, ydbuf, ucalc, F);
      if (!@{p}finite(ydbuf, @{E}NYD)) status = @{E}E_REFERENCE;
    }
