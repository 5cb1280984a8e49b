"""Verification stage: the set-valued integrator of a loop that switches with the exact sign.

With the exact ``sign`` of eq. ``case2`` (or eq. ``case3``) the closed loop is

    xdot = F(x, tau) + G(x, tau) phi,   phi in Sgn(s(x, tau)),   s = w = Bt' P z,

``F = f + g u_c + Delta f`` and ``G = g U``, where ``u = u_c + U sign(w)``
exactly (:attr:`esiac_sym.synthesis.robust.Controller.switched`; ``u`` is
affine in ``sign(w)``). ``F`` holds the stiff, linear-in-``z`` high-gain term
``w ||L||^2`` (a gain of about ``|G|^2 = 2.2e4`` for the manipulator); the
switching is the ``sign`` of the known function ``s``. The paper's proofs are
about the Filippov solution of this system (``Sgn`` set-valued at 0), and an
explicit fixed step chatters around ``s = 0`` instead of sliding on it.

One step (the implicit, set-valued discretization of the sign, which is
chattering-free and converges to the Filippov solution: Acary and Brogliato
2010, *Numerical Methods for Nonsmooth Dynamical Systems*, Springer; the
smooth part linearly implicit, Rosenbrock-Euler)::

    W = I - h J,   J = dF/dx,  S = ds/dx,  at the start of the macro-step
    d0 = W^-1 h (F(x_k, tau_k) + h dF/dtau),   D = W^-1 h G(x_k, tau_k)
    lambda in Sgn(a - B lambda),   a = s(x_k, tau_k) + h ds/dtau + S d0,   B = -S D
    x_{k+1} = x_k + d0 + D lambda

``lambda in Sgn(a - B lambda)`` says: ``lambda_i = sign(s_i)`` at the new
state where it is not 0, and ``|lambda_i| <= 1`` where the step lands on the
switching surface (``s_i = 0``: sliding, ``lambda`` the discrete equivalent
control). It is the optimality condition of ``min 1/2 l' B l - a' l`` over the
box ``[-1, 1]^m`` (``B`` is ``h |D^| |L| Bt' P Bt``-like, positive definite for
``h`` small), solved by projected Gauss-Seidel sweeps (exact in one when ``B``
is diagonal).

Extrapolation (as LIMEX, Deuflhard 1985): over one macro-step ``H`` the step
is taken with ``n_j = 1, ..., order`` equal substeps, the Jacobians frozen at
the macro-step's start, and the results are combined by the Aitken-Neville
table: order ``order`` where the solution is smooth, first order locally at a
switching instant. ``J`` and ``int |u|^2`` ride along by the trapezoid rule of
each substep (``lambda`` of the substep at both ends).

Step grid: the cycle starts at ``x0``, where the stiff mode's transient is:
steps graded from ``h0`` (default ``0.02 / rho``, ``rho`` the loop's spectral
radius) by a factor 1.6 up to ``H``, then ``ceil(dt / H)`` equal macro-steps
per sample interval ``dt``.

Built once per scenario as one CasADi function ``(x0, z0, p) -> xf`` with the
signature of a ``casadi.integrator`` on the cycle's samples (``p = [delta_hat,
t0, tau0]``), compiled to C like the RK4 loop.
"""

from __future__ import annotations

from typing import List, Optional, Sequence, Tuple

import casadi as ca
import numpy as np

__all__ = ["METHOD", "ORDER", "GROWTH", "H0_FRACTION", "step_grid", "cycle_function"]

#: The method's name in ``IntegratorSpec(method=...)`` and in the reports.
METHOD = "implicit_sign"
#: Default number of extrapolation stages (order where the solution is smooth).
ORDER = 4
#: Growth factor of the graded steps at the cycle's start.
GROWTH = 1.6
#: First step of the graded start as a fraction of the stiff time scale ``1 / rho``.
H0_FRACTION = 0.02


def step_grid(tau: Sequence[float], H: float, h0: Optional[float],
              growth: float = GROWTH) -> Tuple[List[float], List[int]]:
    """The steps of one cycle and the index (number of steps taken) at each sample ``tau``.

    The first sample interval starts with steps ``h0, 1.6 h0, ...`` below ``H``; every interval then ends with
    equal steps of at most ``H``, so that the samples are hit exactly.
    """
    tau = np.asarray(tau, float)
    grid: List[float] = []
    idx = [0]
    for j in range(tau.size - 1):
        dt = float(tau[j + 1] - tau[j])
        done = 0.0
        if j == 0 and h0 is not None and h0 < H:
            h = h0
            while h < H and done + 2 * h < dt:
                grid.append(h)
                done += h
                h *= growth
        rest = dt - done
        k = max(1, int(np.ceil(rest / H - 1e-9)))
        grid += [rest / k] * k
        idx.append(len(grid))
    return grid, idx


def _solve_step(n: int, m: int, sweeps: int) -> ca.Function:
    """The algebra of one step: ``(x, h, F, G, s, J, F_tau, S, s_tau) -> (x_next, lambda)`` (see the module
    docstring)."""
    x, h = ca.SX.sym("x", n), ca.SX.sym("h")
    F, G, s = ca.SX.sym("F", n), ca.SX.sym("G", n, m), ca.SX.sym("s", m)
    Jx, Ft, S, st = ca.SX.sym("Jx", n, n), ca.SX.sym("Ft", n), ca.SX.sym("S", m, n), ca.SX.sym("st", m)
    W = ca.SX.eye(n) - h * Jx
    sol = ca.solve(W, ca.horzcat(h * (F + h * Ft), h * G))
    d0, D = sol[:, 0], sol[:, 1:]
    a = s + h * st + ca.mtimes(S, d0)
    B = -ca.mtimes(S, D)
    lam = [ca.SX(0)] * m
    for _ in range(sweeps):  # projected Gauss-Seidel on lambda in Sgn(a - B lambda)
        for i in range(m):
            r = a[i] - sum((B[i, j] * lam[j] for j in range(m) if j != i), ca.SX(0))
            lam[i] = ca.if_else(B[i, i] > 0, ca.fmin(1, ca.fmax(-1, r / ca.fmax(B[i, i], 1e-300))), ca.sign(r))
    lv = ca.vertcat(*lam)
    return ca.Function("esiac_implicit_sign_solve", [x, h, F, G, s, Jx, Ft, S, st], [x + d0 + ca.mtimes(D, lv), lv])


def _substep(n: int, m: int, npar: int, loop: ca.Function, sweeps: int) -> ca.Function:
    """One set-valued linearly implicit Euler step with frozen Jacobians (see the module docstring).

    ``loop`` may be an SX function (inlined) or an MX one (e.g. calling compiled C through ``casadi.external``).
    """
    sym = ca.SX if loop.is_a("SXFunction") else ca.MX
    xa, tt, h = sym.sym("xa", n + 2), sym.sym("tt"), sym.sym("h")
    dh, t0 = sym.sym("delta_hat", npar), sym.sym("t0")
    Jx, Ft, S, st = sym.sym("Jx", n, n), sym.sym("Ft", n), sym.sym("S", m, n), sym.sym("st", m)
    x = xa[:n]
    F, G, s, Fc, uc, U = loop(x, tt, dh, t0)
    xn, lv = _solve_step(n, m, sweeps)(x, h, F, G, s, Jx, Ft, S, st)
    _, _, _, Fn, ucn, Un = loop(xn, tt + h, dh, t0)
    u0 = uc + ca.mtimes(U, lv)
    u1 = ucn + ca.mtimes(Un, lv)
    q = xa[n:] + h / 2 * ca.vertcat(Fc + Fn, ca.sumsqr(u0) + ca.sumsqr(u1))
    return ca.Function("esiac_implicit_sign_substep", [xa, tt, h, dh, t0, Jx, Ft, S, st], [ca.vertcat(xn, q)])


def _jacobians(n: int, npar: int, loop: ca.Function) -> ca.Function:
    x, tt = ca.SX.sym("x", n), ca.SX.sym("tt")
    dh, t0 = ca.SX.sym("delta_hat", npar), ca.SX.sym("t0")
    F, _, s, _, _, _ = loop(x, tt, dh, t0)
    return ca.Function("esiac_implicit_sign_jac", [x, tt, dh, t0],
                       [ca.jacobian(F, x), ca.jacobian(F, tt), ca.jacobian(s, x), ca.jacobian(s, tt)])


def _macro(n: int, m: int, npar: int, loop: ca.Function, order: int, sweeps: int,
           jacobian_loop: ca.Function) -> ca.Function:
    """One macro-step ``([xa; tau], H, delta_hat, t0) -> [xa; tau + H]``, extrapolated over ``1..order`` substeps."""
    sub = _substep(n, m, npar, loop, sweeps)
    jac = _jacobians(n, npar, jacobian_loop)
    z, H = ca.MX.sym("z", n + 3), ca.MX.sym("H")
    dh, t0 = ca.MX.sym("delta_hat", npar), ca.MX.sym("t0")
    xa, tt = z[:n + 2], z[n + 2]
    Jx, Ft, S, st = jac(xa[:n], tt, dh, t0)
    seq = list(range(1, order + 1))
    table: List[List[ca.MX]] = []
    for j, nj in enumerate(seq):
        y = xa
        for i in range(nj):
            y = sub(y, tt + i * H / nj, H / nj, dh, t0, Jx, Ft, S, st)
        row = [y]
        for k in range(1, j + 1):  # Aitken-Neville for an expansion in powers of the step
            row.append(row[k - 1] + (row[k - 1] - table[j - 1][k - 1]) / (seq[j] / seq[j - k] - 1))
        table.append(row)
    return ca.Function("esiac_implicit_sign_step", [z, H, dh, t0], [ca.vertcat(table[-1][-1], tt + H)])


def cycle_function(switched_loop: ca.Function, n: int, m: int, npar: int, tau: Sequence[float], H: float,
                   h0: Optional[float], order: int = ORDER, sweeps: Optional[int] = None,
                   final_only: bool = False, jacobian_loop: Optional[ca.Function] = None,
                   name: str = "cycle") -> Tuple[ca.Function, int]:
    """The cycle ``(x0, z0, p) -> xf`` on the samples ``tau`` (or their last, ``final_only``) and its step count.

    ``switched_loop`` is :attr:`esiac_sym.verify.closed_loop.ClosedLoop.switched` (or the same outputs computed by
    compiled C, an MX function); ``x0`` has ``J`` and ``int |u|^2`` appended (``n + 2``), ``p = [delta_hat, t0,
    tau0]``, the time of sample ``j`` is ``tau0 + tau_j``. ``jacobian_loop`` (an SX function, default
    ``switched_loop``) gives the Jacobians of the linearly implicit step: any bounded approximation keeps the
    method convergent, so a loop of compiled C (no derivatives) takes its symbolic twin's.
    """
    sweeps = (1 if m == 1 else 2 * m) if sweeps is None else sweeps
    tau = np.asarray(tau, float)
    grid, idx = step_grid(tau - tau[0], H, h0)
    step = _macro(n, m, npar, switched_loop, order, sweeps,
                  switched_loop if jacobian_loop is None else jacobian_loop)
    acc = step.mapaccum("esiac_implicit_sign_steps", len(grid))
    x0, z0, p = ca.MX.sym("x0", n + 2), ca.MX.sym("z0", 0), ca.MX.sym("p", npar + 2)
    dh, t0, tau0 = p[:npar], p[npar], p[npar + 1]
    Z = acc(ca.vertcat(x0, tau0 + tau[0]), ca.DM(grid).T, dh, t0)
    if final_only:
        xf = Z[:n + 2, -1]
    else:
        allz = ca.horzcat(ca.vertcat(x0, tau0 + tau[0]), Z)
        xf = allz[:n + 2, idx]
    return ca.Function(name, [x0, z0, p], [xf], ["x0", "z0", "p"], ["xf"]), len(grid)
