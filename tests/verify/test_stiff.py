"""The set-valued integrator of loops that switch with the exact sign (esiac_sym.verify.stiff).

Checked against Filippov solutions derived by hand: a scalar sliding mode (reaching time and the cost in closed
form), a stiff one (the high-gain term of eq. case2 in miniature), two coupled sliding components, and a smooth
loop (no switching) for the order of the extrapolation; the step grid against its definition.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from esiac_sym.verify import stiff


def _loop(F, G, s, cost, n, m):
    """A ``switched_loop`` (x, tau, delta_hat, t0) -> (F, G, s, F_cost, u_c, U) from expressions of x and tau."""
    x, tau, dh, t0 = ca.SX.sym("x", n), ca.SX.sym("tau"), ca.SX.sym("dh", 1), ca.SX.sym("t0")
    Fe, Ge, se, ce = F(x, tau), G(x, tau), s(x, tau), cost(x, tau)
    return ca.Function("loop", [x, tau, dh, t0], [Fe, Ge, se, ce, ca.SX.zeros(m, 1), ca.SX.eye(m)])


def _run(loop, n, m, tau, H, h0=None, order=stiff.ORDER, x0=None):
    f, steps = stiff.cycle_function(loop, n, m, 1, tau, H, h0, order=order)
    xa = np.concatenate([np.asarray(x0, float), [0.0, 0.0]])
    return np.array(f(xa, np.zeros(0), [0.0, 0.0, 0.0])), steps


@pytest.mark.parametrize("order", [1, 4])
def test_scalar_sliding_mode_reaches_zero_and_slides(order):
    """xdot = d - c sign(x), |d| < c: x = x0 - (c - d) t until t* = x0 / (c - d), then x = 0 (Filippov, lambda = d/c)."""
    c, d, x0 = 2.0, 0.5, 1.0
    loop = _loop(lambda x, t: ca.DM([d]), lambda x, t: ca.DM([[-c]]), lambda x, t: x, lambda x, t: x ** 2, 1, 1)
    tau = np.linspace(0.0, 2.0, 201)
    X, _ = _run(loop, 1, 1, tau, 0.01, x0=[x0])
    ts = x0 / (c - d)
    exact = np.maximum(x0 - (c - d) * tau, 0.0)
    assert np.max(np.abs(X[0] - exact)) < 1e-12  # piecewise linear: the step is exact, and lands on x = 0
    assert np.all(X[0, tau > ts + 0.01] == 0.0)  # no chattering: it stays on the surface
    J = x0 ** 3 / (3 * (c - d))  # int x^2
    assert abs(X[1, -1] - J) < 1e-4 * J  # trapezoid over the substeps, the kink at t* inside a step


def test_stiff_high_gain_sliding_mode_converges_to_filippov():
    """xdot = -k x + d - c sign(x), k = 1e4 (as |G|^2 of eq. case2): from x0 > 0 the exact solution is
    x = (x0 + (c - d)/k) e^{-k t} - (c - d)/k until it reaches 0, then 0."""
    k, c, d, x0 = 1.0e4, 2.0, 0.5, 0.3
    loop = _loop(lambda x, t: -k * x + d, lambda x, t: ca.DM([[-c]]), lambda x, t: x, lambda x, t: x ** 2, 1, 1)
    tau = np.linspace(0.0, 0.01, 11)
    a = (c - d) / k
    ts = np.log((x0 + a) / a) / k
    exact = np.where(tau < ts, (x0 + a) * np.exp(-k * tau) - a, 0.0)
    J = ((x0 + a) ** 2 * (1 - np.exp(-2 * k * ts)) / (2 * k) - 2 * a * (x0 + a) * (1 - np.exp(-k * ts)) / k
         + a ** 2 * ts)
    errs = []
    for H in (1e-3, 5e-4):
        X, _ = _run(loop, 1, 1, tau, H, h0=0.02 / k, x0=[x0])
        errs.append(abs(X[1, -1] - J) / J)
        # first order locally where it reaches the surface (the extrapolation mixes substeps on both sides)
        assert np.max(np.abs(X[0] - exact)) < 2e-5 * x0
        assert np.all(X[0, tau > 2 * ts] == 0.0)
    assert max(errs) < 1e-3


def test_two_coupled_components_slide_together():
    """xdot = A x - C sign(x) + d with a coupled, diagonally dominant C: the origin is reached and kept, with the
    Filippov selection lambda = C^-1 d (|lambda_i| < 1) found by the projected Gauss-Seidel sweeps."""
    A = np.array([[-1.0, 0.3], [0.2, -2.0]])
    C = np.array([[2.0, 0.4], [0.3, 1.5]])
    d = np.array([0.5, -0.4])
    loop = _loop(lambda x, t: ca.mtimes(ca.DM(A), x) + ca.DM(d), lambda x, t: -ca.DM(C), lambda x, t: x,
                 lambda x, t: ca.sumsqr(x), 2, 2)
    tau = np.linspace(0.0, 3.0, 301)
    X, _ = _run(loop, 2, 2, tau, 0.01, x0=[0.4, -0.3])
    lam = np.linalg.solve(C, d)
    assert np.all(np.abs(lam) < 1)  # the precondition of sliding at the origin
    assert np.max(np.abs(X[:2, -50:])) < 1e-12
    # before either reaches 0 the sign is constant: compare with the matrix exponential of the affine system
    from scipy.linalg import expm
    s0 = np.sign([0.4, -0.3])
    b = d - C @ s0
    t1 = 0.05
    M = expm(np.block([[A, b[:, None]], [np.zeros((1, 3))]]) * t1)
    exact = (M @ np.array([0.4, -0.3, 1.0]))[:2]
    assert np.max(np.abs(X[:2, 5] - exact)) < 1e-9


def test_smooth_loop_order_of_the_extrapolation():
    """xdot = -x + sin(tau) (no switching: G = 0): the error falls like H^order (order 4: >= 3.5 measured)."""
    loop = _loop(lambda x, t: -x + ca.sin(t), lambda x, t: ca.DM([[0.0]]), lambda x, t: x, lambda x, t: x ** 2, 1, 1)
    tau = np.linspace(0.0, 2.0, 3)
    x0 = 1.0
    T = tau[-1]
    exact = (x0 + 0.5) * np.exp(-T) + 0.5 * (np.sin(T) - np.cos(T))
    errs = [abs(_run(loop, 1, 1, tau, H, x0=[x0])[0][0, -1] - exact) for H in (0.1, 0.05)]
    assert errs[0] / errs[1] > 2 ** 3.5
    e1 = [abs(_run(loop, 1, 1, tau, H, order=1, x0=[x0])[0][0, -1] - exact) for H in (0.01, 0.005)]
    assert 1.8 < e1[0] / e1[1] < 2.2  # the plain step is first order


def test_step_grid_hits_every_sample_and_grades_the_start():
    tau = np.linspace(0.0, 4.0, 401)
    grid, idx = stiff.step_grid(tau, 0.01, 1e-6)
    assert idx[0] == 0 and len(idx) == tau.size
    ends = np.concatenate([[0.0], np.cumsum(grid)])[idx]
    assert np.max(np.abs(ends - tau)) < 1e-12
    assert grid[0] == 1e-6 and all(b / a == pytest.approx(stiff.GROWTH) for a, b in zip(grid[:5], grid[1:6]))
    assert max(grid) <= 0.01 + 1e-15 and len(grid) == 400 + idx[1] - 1
