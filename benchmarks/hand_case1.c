/*
 * Hand-written reference for the benchmark of the generated C (BENCHMARKS.md, section 3).
 *
 * The Case 1 law (Sec. 4, eq. case1) of the two-link manipulator of the time-varying example
 * (examples/manipulator_time_varying.py: Table 1, the paper's G_1, gains K = 1), written the way
 * a careful engineer would: the computed-torque form
 *
 *     u = H(q) v + C(q, q') q' + G(q),   v = yd'' - K1 e - K2 e' - w - delta_hat,   w = Bt' P z,
 *
 * one sincos per joint angle and cos(q1 + q2) by the angle-sum formula, every constant folded.
 * With K = 1 for both outputs, At = [[0, 1], [-1, -1]] per output and At' P + P At = -I gives
 * P = [[3/2, 1/2], [1/2, 1]], so w_i = e_i / 2 + e_i' and v_i = yd_i'' - 3/2 e_i - 2 e_i' - delta_hat_i.
 * Table 1: m1 = 10, m2 = 5, l1 = l2 = 1, lc1 = lc2 = 1/2, I1 = 10/12, I2 = 5/12, g = 9.8:
 *   H11 = 10 + 5 c2, H12 = 5/3 + 5/2 c2, H22 = 5/3, h = 5/2 s2,
 *   C q' = [-h (2 q1' q2' + q2'^2), h q1'^2],  G = [98 c1 + 49 c12, 49/2 c12].
 *
 * And the discrete MES step of eq. esa_gen (Sec. 5.4, Table 3: alpha = kappa = 0.01,
 * omega = (9.9, 9.8), t_f = 4): d_i(k+1) = d_i(k) + t_f sqrt(omega_i) (alpha_i cos(omega_i t_f k)
 * - kappa_i sin(omega_i t_f k) J).
 *
 * The benchmark checks both against the generated code at every input it times.
 */
#define _GNU_SOURCE /* sincos */
#include <math.h>

void hand_controller(const double x[4], const double yd[6], const double delta_hat[2], double u[2]) {
  double s1, c1, s2, c2;
  sincos(x[0], &s1, &c1);
  sincos(x[1], &s2, &c2);
  const double c12 = c1 * c2 - s1 * s2;
  const double e1 = x[0] - yd[0], de1 = x[2] - yd[1];
  const double e2 = x[1] - yd[3], de2 = x[3] - yd[4];
  const double v1 = yd[2] - 1.5 * e1 - 2.0 * de1 - delta_hat[0];
  const double v2 = yd[5] - 1.5 * e2 - 2.0 * de2 - delta_hat[1];
  const double h12 = 5.0 / 3.0 + 2.5 * c2;
  const double h = 2.5 * s2;
  const double g2 = 24.5 * c12;
  u[0] = (10.0 + 5.0 * c2) * v1 + h12 * v2 - h * (2.0 * x[2] + x[3]) * x[3] + 98.0 * c1 + 2.0 * g2;
  u[1] = h12 * v1 + (5.0 / 3.0) * v2 + h * x[2] * x[2] + g2;
}

void hand_mes_step(double k, double J, const double state[2], double state_next[2], double delta_hat[2]) {
  /* t_f sqrt(omega_i) alpha_i = t_f sqrt(omega_i) kappa_i: 4 * 0.01 * sqrt(9.9), 4 * 0.01 * sqrt(9.8) */
  static const double gain[2] = {0.12585706178041820, 0.12521980673998823};
  static const double wt[2] = {39.6, 39.2}; /* omega_i t_f */
  for (int i = 0; i < 2; i++) {
    double s, c;
    sincos(wt[i] * k, &s, &c);
    state_next[i] = state[i] + gain[i] * (c - s * J);
    delta_hat[i] = state_next[i];
  }
}

/* The floor of both controllers: the two sincos calls alone (their results summed so none is dropped). */
void hand_two_sincos(const double x[4], double out[2]) {
  double s1, c1, s2, c2;
  sincos(x[0], &s1, &c1);
  sincos(x[1], &s2, &c2);
  out[0] = s1 + c1 + s2 + c2;
  out[1] = 0.0;
}
