/* The MuJoCo loop of esiac_sym's verification (generated; do not edit). */
#include <math.h>
#include <string.h>
#include <mujoco/mujoco.h>

#define NQ @{nq}

typedef int (*esiac_init_fn)(void* ctx, const void* cfg);
typedef int (*esiac_step_fn)(void* ctx, double t, const double* x, const double* yd, double* u);
typedef const double* (*esiac_delta_fn)(const void* ctx);
typedef double (*esiac_cost_fn)(const void* ctx);

int esiac_mujoco_delta_f(const double** arg, double** res, long long int* iw, double* w, int mem);

/* what the control callback needs (mjcb_control takes the model and the data only) */
static struct {
  int qadr[NQ], dadr[NQ], mode, fresh;
  double u[NQ], t0, acc[NQ], frc[NQ];
  long calls;
} G;
static long long int G_iw[@{sz_iw}];
static double G_w[@{sz_w}];

/* qfrc_applied = u + M(q) Delta f_v(x, t): at every RK4 stage (mode 1) or at a step's first stage (mode 2) */
static void esiac_mujoco_control(const mjModel* m, mjData* d) {
  double x[2 * NQ], df[2 * NQ], tau = d->time - G.t0;
  const double* arg[@{sz_arg}];
  double* res[@{sz_res}];
  int i;
  if (G.mode == 2 && !G.fresh) return;
  G.fresh = 0;
  ++G.calls;
  for (i = 0; i < NQ; ++i) {
    x[i] = d->qpos[G.qadr[i]];
    x[NQ + i] = d->qvel[G.dadr[i]];
  }
  arg[0] = x;
  arg[1] = &tau;
  arg[2] = &G.t0;
  res[0] = df;
  esiac_mujoco_delta_f(arg, res, G_iw, G_w, 0);
  for (i = 0; i < NQ; ++i) G.acc[G.dadr[i]] = df[NQ + i];
  mj_mulM(m, d, G.frc, G.acc);
  for (i = 0; i < NQ; ++i) d->qfrc_applied[G.dadr[i]] = G.u[i] + G.frc[G.dadr[i]];
}

/* counts: steps with active constraints, most constraints, uncertainty evaluations, fault kind (1, 2) */
int esiac_mujoco_run(const mjModel* m, mjData* d, esiac_init_fn init, esiac_step_fn step, esiac_delta_fn delta_hat,
                     esiac_cost_fn last_cost, void* ctx, const void* cfg, int iterations, int samples, int substeps,
                     double T_s, double t_f, int mode, const double* x0, const int* qadr, const int* dadr,
                     int ndelta, double* J, double* dh, double* X, double* U, signed char* status, long* counts) {
  mjfGeneric previous = mjcb_control;
  int k, j, s, i, done = iterations;
  if (init(ctx, cfg) != 0) return -1;
  for (i = 0; i < NQ; ++i) {
    G.qadr[i] = qadr[i];
    G.dadr[i] = dadr[i];
    G.acc[i] = 0.0;
  }
  G.mode = mode;
  G.calls = 0;
  for (i = 0; i < 4; ++i) counts[i] = 0;
  mjcb_control = mode ? esiac_mujoco_control : NULL;
  for (k = 0; k < iterations && done == iterations; ++k) {
    const double* dd = delta_hat(ctx);
    for (i = 0; i < ndelta; ++i) dh[k * ndelta + i] = dd[i];
    G.t0 = (double)k * t_f;
    mj_resetData(m, d);
    for (i = 0; i < NQ; ++i) {
      d->qpos[qadr[i]] = x0[i];
      d->qvel[dadr[i]] = x0[NQ + i];
    }
    for (j = 0; j < samples; ++j) {
      long r = (long)k * samples + j;
      double* x = X + r * 2 * NQ;
      double* u = U + r * NQ;
      d->time = G.t0 + (double)j * T_s;
      for (i = 0; i < NQ; ++i) {
        x[i] = d->qpos[qadr[i]];
        x[NQ + i] = d->qvel[dadr[i]];
      }
      status[r] = (signed char)step(ctx, (double)j * T_s, x, NULL, u);
      for (i = 0; i < NQ; ++i) {
        G.u[i] = u[i];
        d->qfrc_applied[dadr[i]] = u[i];
      }
      for (s = 0; s < substeps; ++s) {
        G.fresh = 1;
        mj_step(m, d);
        if (d->nefc > 0) {
          ++counts[0];
          if (d->nefc > counts[1]) counts[1] = d->nefc;
        }
      }
      if (d->warning[mjWARN_BADQACC].number > 0) counts[3] = 2;
      for (i = 0; i < NQ && !counts[3]; ++i) {
        if (!isfinite(d->qpos[qadr[i]]) || !isfinite(d->qvel[dadr[i]]) || fabs(d->qpos[qadr[i]]) > 1e6 ||
            fabs(d->qvel[dadr[i]]) > 1e6) counts[3] = 1;
      }
      if (counts[3]) {
        done = k;
        break;
      }
    }
    J[k] = last_cost(ctx);
  }
  if (done == iterations) {
    const double* dd = delta_hat(ctx);
    for (i = 0; i < ndelta; ++i) dh[iterations * ndelta + i] = dd[i];
  }
  counts[2] = G.calls;
  mjcb_control = previous;
  return done;
}
