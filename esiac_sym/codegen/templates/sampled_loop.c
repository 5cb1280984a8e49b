/* The sampled loop of esiac_sym's verification (generated; do not edit). */
#include <math.h>
#include <string.h>
#include "@{name}_esiac.h"

int esiac_sampled_plant(const double** arg, double** res, long long int* iw, double* w, int mem);

#define ESIAC_MAX_DELAY 8

/* delay: samples between reading the state and applying the torque computed from it (0 .. ESIAC_MAX_DELAY); the
   plant gets the torque computed `delay` samples before, and in a cycle's first `delay` samples the first one. */
int esiac_sampled_run(const @{p}config* cfg, int iterations, int samples, const double* x0, double* J,
                      double* dh, double* X, double* U, signed char* status, const int* slot, int delay) {
  @{p}ctx ctx;
  double x[@{N}NX], xn[@{N}NX], u[@{N}NU], ring[ESIAC_MAX_DELAY + 1][@{N}NU], tau, t0, T_s = cfg->T_s;
  const double* ua;
  const double* arg[4];
  double* res[1];
  long long int iw[@{sz_iw}];
  double w[@{sz_w}];
  int k, j, i, st;
  if (delay < 0 || delay > ESIAC_MAX_DELAY) return -2;
  if (@{p}init(&ctx, cfg) != @{N}OK) return -1;
  for (k = 0; k < iterations; ++k) {
    const double* d = @{p}delta_hat(&ctx);
    t0 = (double)k * @{t_f_repr};
    for (i = 0; i < @{N}NDELTA; ++i) dh[k * @{N}NDELTA + i] = d[i];
    memcpy(x, x0, sizeof x);
    for (j = 0; j < samples; ++j) {
      long s = (long)k * samples + j;
      tau = (double)j * T_s;
      st = @{p}step(&ctx, tau, x, NULL, u);
      status[s] = (signed char)st;
      if (slot[k] >= 0) {  /* a recorded cycle */
        long r = (long)slot[k] * samples + j;
        memcpy(X + r * @{N}NX, x, sizeof x);
        memcpy(U + r * @{N}NU, u, sizeof u);
      }
      ua = u;
      if (delay > 0) {
        memcpy(ring[j % (ESIAC_MAX_DELAY + 1)], u, sizeof u);
        ua = ring[(j >= delay ? j - delay : 0) % (ESIAC_MAX_DELAY + 1)];
      }
      arg[0] = x; arg[1] = ua; arg[2] = &tau; arg[3] = &t0;
      res[0] = xn;
      esiac_sampled_plant(arg, res, iw, w, 0);
      for (i = 0; i < @{N}NX; ++i) {
        if (!isfinite(xn[i]) || fabs(xn[i]) > 1e6) {
          J[k] = @{p}last_cost(&ctx);
          return k;
        }
      }
      memcpy(x, xn, sizeof x);
    }
    J[k] = @{p}last_cost(&ctx);
  }
  {
    const double* d = @{p}delta_hat(&ctx);
    for (i = 0; i < @{N}NDELTA; ++i) dh[iterations * @{N}NDELTA + i] = d[i];
  }
  return iterations;
}
