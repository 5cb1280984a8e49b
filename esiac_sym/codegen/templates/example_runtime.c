  {  /* the runtime: the design's configuration, x held, one cycle (its last sample runs the MES
      * update) and one sample more; the reference is the model's own when it is generated */
    @{p}config cfg;
    @{p}ctx ctx;
    @{rt} ur[@{N}_ESIAC_NU], tj[1], cost[1], cycles[1], code[1];
    int j;
    @{p}config_default(&cfg);
    if (@{p}init(&ctx, &cfg) != @{N}_ESIAC_OK) return 1;
    for (j = 0; j <= @{samples}; ++j) {
      int st;
      tj[0] = (@{rt})(j % @{samples}) * cfg.T_s;
      st = @{p}step(&ctx, tj[0], x, @{yd}, ur);
      if (st < 0) status = 1;
      if (@{shown}) {
        code[0] = (@{rt})st;
        cost[0] = @{p}last_cost(&ctx);
        cycles[0] = (@{rt})@{p}cycles(&ctx);
        printf("@{p}step");
        print_vector("t", tj, 1);
        print_vector("x", x, @{nx});
        printf(" ->");
        print_vector("status", code, 1);
        print_vector("u", ur, @{nu});
        print_vector("delta_hat", @{p}delta_hat(&ctx), @{ndelta});
        print_vector("J", cost, 1);
        print_vector("cycles", cycles, 1);
        printf("\n");
      }
    }
  }
