    if (!yd) return @{E}E_ARG; /* the reference is given at run time: yd is required */
    if (!@{p}finite(yd, @{E}NYD)) status = @{E}E_REFERENCE;
    else @{n}_runtime_core_eval(x, yd, ctx->delta_hat, ucalc, F);
