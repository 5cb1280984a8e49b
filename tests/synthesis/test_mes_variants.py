"""The ES variants beyond the paper (filtered and Newton ES) and box bounds on every MES (issue 12, section 5).

References are independent: NumPy re-implementations of the formulas of the
brief (written here, not read from the module), SX expressions of the paper's
variants copied from the code before bounds existed, and the compiled C.
"""

from __future__ import annotations

import math
import shutil
from functools import partial

import casadi as ca
import numpy as np
import pytest

import esiac_sym as es
from esiac_sym.artifacts import write_folder
from esiac_sym.codegen import build as cbuild, generate as codegen
from esiac_sym.verify.scenario import IntegratorSpec, Scenario
from esiac_sym.verify.simulate import simulate

T_F = 4.0
W3 = (9.9, 9.8, 9.7)  # theta = w t_f mod 2 pi = 1.90, 1.50, 1.10 rad per cycle
CC = next((cc for cc in ("gcc", "clang", "cc") if shutil.which(cc)), None)


def _js(n=30):
    """A made-up cost sequence (positive, varying, not produced by any model)."""
    k = np.arange(n)
    return 2.0 + np.sin(0.37 * k) + 0.3 * np.cos(1.3 * k + 0.2) + 0.02 * k


def _clip(v, bounds):
    return v if bounds is None else np.minimum(np.maximum(v, bounds[0]), bounds[1])


def _filtered_np(a, gamma, w, h, lp, d0, bounds, Js):
    """FilteredMES by the brief's formulas: states [th, xi, jf] and the estimates, one per cycle."""
    a, gamma, theta = np.asarray(a), np.asarray(gamma), np.asarray(w) * T_F
    th, xi, jf = _clip(np.asarray(d0, float), bounds), np.zeros(len(a)), 0.0
    out = []
    for k, J in enumerate(Js):
        jk = J if k == 0 else jf
        eta = J - jk
        jf = jk + h * eta
        xi = xi + lp * (eta * np.sin(theta * k) - xi)
        th = _clip(th - gamma * xi, bounds)
        out.append((np.concatenate([th, xi, [jf]]), _clip(th + a * np.sin(theta * (k + 1)), bounds)))
    return out


def _newton_np(a, gamma, w, h, lp, r, G0, d0, bounds, Js):
    """NewtonMES by the brief's formulas: states [th, g, vec Hh, vec Gam, jf] (column-major) and the estimates."""
    a, theta = np.asarray(a), np.asarray(w) * T_F
    n = len(a)
    th, g, Hh, Gam, jf = _clip(np.asarray(d0, float), bounds), np.zeros(n), np.linalg.inv(G0), np.array(G0), 0.0
    out = []
    for k, J in enumerate(Js):
        jk = J if k == 0 else jf
        eta = J - jk
        jf = jk + h * eta
        s = np.sin(theta * k)
        M = 2.0 / a * s
        N = np.empty((n, n))
        for i in range(n):
            for j in range(n):
                N[i, j] = 16.0 / a[i] ** 2 * (s[i] ** 2 - 0.5) if i == j else 4.0 / (a[i] * a[j]) * s[i] * s[j]
        g = g + lp * (M * eta - g)
        Hh = Hh + lp * (N * eta - Hh)
        Gam = Gam + r * (Gam - Gam @ Hh @ Gam)
        th = _clip(th - gamma * Gam @ g, bounds)
        state = np.concatenate([th, g, Hh.ravel(order="F"), Gam.ravel(order="F"), [jf]])
        out.append((state, _clip(th + a * np.sin(theta * (k + 1)), bounds)))
    return out


def _run_step(m, Js):
    s = np.asarray(m.initial_state, float)
    out = []
    for k, J in enumerate(Js):
        s, d = (np.array(v).ravel() for v in m.step(k, J, s))
        out.append((s, d))
    return out


def _compare(got, want, rtol=1e-12):
    for k, ((s, d), (hs, hd)) in enumerate(zip(got, want)):
        assert np.all(np.isfinite(hs)), k
        scale = max(1.0, float(np.max(np.abs(hs))))
        np.testing.assert_allclose(s, hs, rtol=rtol, atol=rtol * scale, err_msg=f"state, iteration {k}")
        np.testing.assert_allclose(d, hd, rtol=rtol, atol=rtol, err_msg=f"delta_hat, iteration {k}")


BOUNDS = {1: ([-0.06], [0.02]), 3: ([-0.06, -0.3, -1.0], [0.02, 0.3, 1.0])}


# ----------------------------------------------------------------------------- steps against NumPy
@pytest.mark.parametrize("bounded", [False, True])
@pytest.mark.parametrize("n", [1, 3])
def test_filtered_step_matches_numpy(n, bounded):
    a, gamma, w = [0.05, 0.04, 0.03][:n], [0.8, 1.5, 0.6][:n], W3[:n]
    d0 = [0.01, -0.2, 0.4][:n]
    bounds = BOUNDS[n] if bounded else None
    m = es.build_mes(es.FilteredMES(a=a, gamma=gamma, omega=w, t_f=T_F, h=0.7, l=0.6, delta0=d0, bounds=bounds), n)
    assert m.variant == "filtered_es" and m.kind == "discrete" and "not in the paper" in m.equation
    assert len(m.initial_state) == 2 * n + 1
    want = _filtered_np(a, gamma, w, 0.7, 0.6, d0, bounds, _js())
    _compare(_run_step(m, _js()), want)
    np.testing.assert_array_equal(m.initial_delta_hat, _clip(np.array(d0), bounds))
    if bounded:  # the bounds were reached: the test exercises the projection
        assert any(np.any(np.isclose(d, BOUNDS[n][1]) | np.isclose(d, BOUNDS[n][0])) for _, d in want)


@pytest.mark.parametrize("bounded", [False, True])
@pytest.mark.parametrize("n", [1, 3])
def test_newton_step_matches_numpy(n, bounded):
    a, w = [0.2, 0.3, 0.25][:n], W3[:n]
    G0 = np.array([[0.8, 0.1, 0.0], [0.1, 1.2, -0.2], [0.0, -0.2, 0.5]])[:n, :n]
    d0 = [0.01, -0.2, 0.4][:n]
    bounds = BOUNDS[n] if bounded else None
    spec = es.NewtonMES(a=a, gamma=0.05, omega=w, t_f=T_F, h=0.6, l=0.3, r=0.2, Gamma0=G0, delta0=d0, bounds=bounds)
    m = es.build_mes(spec, n)
    assert m.variant == "newton_es" and "Ghaffari" in m.equation and "not in the paper" in m.equation
    assert len(m.initial_state) == 2 * n + 2 * n * n + 1
    np.testing.assert_allclose(m.initial_state[2 * n:2 * n + n * n], np.linalg.inv(G0).ravel(order="F"), rtol=1e-14)
    assert m.param("Gamma0") == tuple(G0.ravel())
    Js = 1e-3 * _js()  # small enough that the Hessian estimate N eta stays moderate and Gam bounded
    want = _newton_np(a, 0.05, w, 0.6, 0.3, 0.2, G0, d0, bounds, Js)
    assert max(np.max(np.abs(s)) for s, _ in want) < 1e3
    _compare(_run_step(m, Js), want, rtol=1e-10)
    if bounded:
        assert any(np.any(np.isclose(d, BOUNDS[n][1]) | np.isclose(d, BOUNDS[n][0])) for _, d in want)


def test_continuous_counterparts_by_hand():
    """rhs/output of the filtered and Newton ES: the brief's continuous forms, evaluated with NumPy."""
    a, w, n = np.array([0.05, 0.04]), np.array([9.9, 9.8]), 2
    t, J = 1.37, 2.3
    m = es.build_mes(es.FilteredMES(a=a, gamma=[0.8, 1.5], omega=w, t_f=T_F, h=0.7, l=0.6), n)
    s = np.array([0.1, -0.2, 0.3, 0.4, 1.9])
    e = J - s[4]
    want = np.concatenate([-(np.array([0.8, 1.5]) / T_F) * s[2:4], (0.6 / T_F) * (e * np.sin(w * t) - s[2:4]),
                           [(0.7 / T_F) * e]])
    np.testing.assert_allclose(np.array(m.rhs(t, s, J)).ravel(), want, rtol=1e-14)
    np.testing.assert_allclose(np.array(m.output(t, s)).ravel(), s[:2] + a * np.sin(w * t), rtol=1e-14)
    # the continuous output at t = (k + 1) t_f is the discrete estimate for cycle k + 1
    st, d = m.step(3, J, s)
    np.testing.assert_allclose(np.array(m.output(4 * T_F, st)).ravel(), np.array(d).ravel(), rtol=1e-14)

    m = es.build_mes(es.NewtonMES(a=a, gamma=0.3, omega=w, t_f=T_F, h=0.7, l=0.6, r=0.2), n)
    rng = np.random.default_rng(1)
    th, g, Hh, Gam, jf = rng.normal(size=2), rng.normal(size=2), rng.normal(size=(2, 2)), rng.normal(size=(2, 2)), 0.4
    s = np.concatenate([th, g, Hh.ravel(order="F"), Gam.ravel(order="F"), [jf]])
    e, sn = J - jf, np.sin(w * t)
    M = 2 / a * sn
    N = np.array([[16 / a[0] ** 2 * (sn[0] ** 2 - 0.5), 4 / (a[0] * a[1]) * sn[0] * sn[1]],
                  [4 / (a[0] * a[1]) * sn[0] * sn[1], 16 / a[1] ** 2 * (sn[1] ** 2 - 0.5)]])
    want = np.concatenate([-(0.3 / T_F) * Gam @ g, (0.6 / T_F) * (M * e - g), ((0.6 / T_F) * (N * e - Hh)).ravel("F"),
                           ((0.2 / T_F) * (Gam - Gam @ Hh @ Gam)).ravel("F"), [(0.7 / T_F) * e]])
    np.testing.assert_allclose(np.array(m.rhs(t, s, J)).ravel(), want, rtol=1e-13)
    np.testing.assert_allclose(np.array(m.output(t, s)).ravel(), th + a * sn, rtol=1e-14)


# ----------------------------------------------------------------------------- bounds
def _old_functions(spec, k, J, t, s):
    """The four paper variants' expressions as the code wrote them before bounds (copied), on the given symbols."""
    wv = ca.DM(spec.omega)
    if isinstance(spec, es.DiscreteMES):
        av = ca.DM(spec.a)
        x_next = s + av * T_F * ca.sin(wv * T_F * k + math.pi / 2) * J
        return {"step": [x_next, x_next + av * ca.sin(wv * T_F * k - math.pi / 2)],
                "rhs": [av * ca.sin(wv * t + math.pi / 2) * J], "output": [s + av * ca.sin(wv * t - math.pi / 2)]}
    if isinstance(spec, es.DiscreteMESGen):
        sw = ca.sqrt(wv)
        d = s + T_F * (ca.DM(spec.alpha) * sw * ca.cos(wv * T_F * k) - ca.DM(spec.kappa) * sw * ca.sin(wv * T_F * k) * J)
        return {"step": [d, d], "rhs": [ca.DM(spec.alpha) * sw * ca.cos(wv * t) - ca.DM(spec.kappa) * sw
                                        * ca.sin(wv * t) * J], "output": [s]}
    av = ca.DM(spec.a)
    if isinstance(spec, es.ContinuousMES):
        return {"rhs": [av * ca.sin(wv * t + math.pi / 2) * J], "output": [s + av * ca.sin(wv * t - math.pi / 2)]}
    sw = ca.sqrt(wv)
    return {"rhs": [av * sw * ca.cos(wv * t) - ca.DM(spec.k) * sw * ca.sin(wv * t) * J], "output": [s]}


def _symbols():
    return {"k": ca.SX.sym("k"), "J": ca.SX.sym("J"), "t": ca.SX.sym("t"), "state": ca.SX.sym("state", 2)}


PAPER = [
    es.DiscreteMES(a=[0.05, 0.04], omega=[7.4, 7.5], t_f=T_F),
    es.DiscreteMESGen(alpha=[0.01, 0.02], kappa=[0.3, 0.4], omega=[9.9, 9.8], t_f=T_F),
    es.ContinuousMES(a=[0.05, 0.04], omega=[7.4, 7.5]),
    es.ContinuousMESGen(a=[0.01, 0.02], k=[0.3, 0.4], omega=[9.9, 9.8]),
]


@pytest.mark.parametrize("spec", PAPER, ids=lambda s: type(s).__name__)
def test_no_bounds_gives_the_old_expressions(spec):
    """bounds=None: the very SX expressions of before (printed alike) and the same values."""
    m = es.build_mes(spec, 2)
    sy = _symbols()
    old = _old_functions(spec, sy["k"], sy["J"], sy["t"], sy["state"])
    assert m.bounds is None and "bounds" not in m.to_dict() and "state_layout" not in m.to_dict()
    assert (m.step is None) == ("step" not in old)
    rng = np.random.default_rng(0)
    for role, outs in old.items():
        f = getattr(m, role)
        ins = [sy[f.name_in(i)] for i in range(f.n_in())]
        ref = ca.Function("ref", ins, outs)
        for got, want in zip(f.call(ins), outs):
            assert str(got) == str(want), role
        for _ in range(5):
            vals = [rng.uniform(-3, 3, f.numel_in(i)) for i in range(f.n_in())]
            for got, want in zip(f.call(vals), ref.call(vals)):
                np.testing.assert_array_equal(np.array(got), np.array(want))


def test_old_expressions_copy_is_not_vacuous():
    """The printed comparison tells a changed expression apart: a bounded build prints differently."""
    spec = es.DiscreteMESGen(alpha=[0.01, 0.02], kappa=[0.3, 0.4], omega=[9.9, 9.8], t_f=T_F, bounds=([-1, -1], [1, 1]))
    sy = _symbols()
    old = _old_functions(spec, sy["k"], sy["J"], sy["t"], sy["state"])["step"][0]
    assert str(es.build_mes(spec, 2).step(sy["k"], sy["J"], sy["state"])[0]) != str(old)


def _esa_np(a, w, bounds, Js):
    """Eq. esa with the box: x(k+1) = P(x + a t_f sin(w t_f k + pi/2) J), D(k+1) = P(x(k+1) + a sin(w t_f k - pi/2))."""
    x, out = np.zeros(len(a)), []
    for k, J in enumerate(Js):
        x = _clip(x + np.asarray(a) * T_F * np.sin(np.asarray(w) * T_F * k + np.pi / 2) * J, bounds)
        out.append((x, _clip(x + np.asarray(a) * np.sin(np.asarray(w) * T_F * k - np.pi / 2), bounds)))
    return out


def _esa_gen_np(al, ka, w, bounds, Js):
    """Discrete eq. esa_gen with the box: D(k+1) = P(D + t_f (alpha sqrt(w) cos(w t_f k) - kappa sqrt(w) sin J))."""
    d, w, out = np.zeros(len(al)), np.asarray(w), []
    for k, J in enumerate(Js):
        d = _clip(d + T_F * (np.asarray(al) * np.sqrt(w) * np.cos(w * T_F * k)
                             - np.asarray(ka) * np.sqrt(w) * np.sin(w * T_F * k) * J), bounds)
        out.append((d, d))
    return out


BOX = ([-0.2], [0.1])
DISCRETE_BOUNDED = {  # spec with the box, the NumPy reference, the costs fed in
    "esa": (lambda b: es.DiscreteMES(a=[0.05], omega=[7.4], t_f=T_F, bounds=b),
            lambda Js: _esa_np([0.05], [7.4], BOX, Js), 1.0),
    "esa_gen_discrete": (lambda b: es.DiscreteMESGen(alpha=[0.01], kappa=[0.3], omega=[9.9], t_f=T_F, bounds=b),
                         lambda Js: _esa_gen_np([0.01], [0.3], [9.9], BOX, Js), 0.1),
    "filtered_es": (lambda b: es.FilteredMES(a=[0.05], gamma=[2.0], omega=[9.9], t_f=T_F, bounds=b),
                    lambda Js: _filtered_np([0.05], [2.0], [9.9], 0.5, 1.0, [0.0], BOX, Js), 0.3),
    "newton_es": (lambda b: es.NewtonMES(a=[0.2], gamma=0.5, omega=[9.9], t_f=T_F, l=0.5, bounds=b),
                  lambda Js: _newton_np([0.2], 0.5, [9.9], 0.5, 0.5, 0.1, np.eye(1), [0.0], BOX, Js), 0.5),
}


@pytest.mark.parametrize("variant", sorted(DISCRETE_BOUNDED))
def test_estimate_pushed_past_hi_stays_at_hi(variant):
    """Every discrete variant with a box: the projected formulas (NumPy), all inside the box, and where the free
    update from the same state leaves the box above, the bounded centre is exactly hi (below: exactly lo)."""
    make, reference, scale = DISCRETE_BOUNDED[variant]
    m, free = es.build_mes(make(BOX), 1), es.build_mes(make(None), 1)
    assert m.to_dict()["bounds"] == {"lo": [-0.2], "hi": [0.1]} and m.bounds == ((-0.2,), (0.1,))
    Js = scale * _js(40)
    got = _run_step(m, Js)
    _compare(got, reference(Js))
    s = np.asarray(m.initial_state, float)
    pushed = {"hi": 0, "lo": 0}
    for k, (J, (s_next, d)) in enumerate(zip(Js, got)):
        assert -0.2 <= d[0] <= 0.1 and -0.2 <= s_next[0] <= 0.1
        c_free = float(np.array(free.step(k, J, s)[0])[0, 0])
        if c_free > 0.1:
            assert s_next[0] == 0.1
            pushed["hi"] += 1
        elif c_free < -0.2:
            assert s_next[0] == -0.2
            pushed["lo"] += 1
        else:
            assert s_next[0] == c_free
        s = s_next
    assert pushed["hi"] >= 3 and pushed["lo"] >= 1, pushed


CONTINUOUS_BOUNDED = [
    es.ContinuousMES(a=[0.05, 0.04], omega=[7.4, 7.5], bounds=([-0.5, -1.0], [0.5, 1.0])),
    es.ContinuousMESGen(a=[0.01, 0.02], k=[0.3, 0.4], omega=[9.9, 9.8], bounds=([-0.5, -1.0], [0.5, 1.0])),
    es.FilteredMES(a=[0.05, 0.04], gamma=[1.0, 2.0], omega=[9.9, 9.8], t_f=T_F, bounds=([-0.5, -1.0], [0.5, 1.0])),
    es.NewtonMES(a=[0.05, 0.04], gamma=0.5, omega=[9.9, 9.8], t_f=T_F, bounds=([-0.5, -1.0], [0.5, 1.0])),
]


@pytest.mark.parametrize("spec", CONTINUOUS_BOUNDED, ids=lambda s: type(s).__name__)
def test_continuous_projection_operator(spec):
    """Entry i of the centre's derivative is 0 at hi_i when it points up, at lo_i when it points down; else as free."""
    m = es.build_mes(spec, 2)
    free = es.build_mes(type(spec)(**{**{f: getattr(spec, f) for f in spec.__dataclass_fields__}, "bounds": None}), 2)
    lo, hi = np.array([-0.5, -1.0]), np.array([0.5, 1.0])
    rng = np.random.default_rng(4)
    seen = set()
    for _ in range(400):
        s = rng.uniform(-1, 1, len(m.initial_state))
        s[:2] = np.where(rng.random(2) < 0.3, hi, np.where(rng.random(2) < 0.4, lo, rng.uniform(-0.4, 0.4, 2)))
        t, J = rng.uniform(0, 10), rng.uniform(-3, 3)
        r, rf = np.array(m.rhs(t, s, J)).ravel(), np.array(free.rhs(t, s, J)).ravel()
        for i in range(2):
            frozen = (s[i] >= hi[i] and rf[i] > 0) or (s[i] <= lo[i] and rf[i] < 0)
            assert r[i] == (0.0 if frozen else rf[i])
            seen.add(("frozen" if frozen else "at bound" if s[i] in (lo[i], hi[i]) else "inside"))
        np.testing.assert_array_equal(r[2:], rf[2:])
        np.testing.assert_array_equal(np.array(m.output(t, s)).ravel(),
                                      np.clip(np.array(free.output(t, s)).ravel(), lo, hi))
    assert seen == {"frozen", "at bound", "inside"}


def test_initial_estimate_is_projected():
    b = ([-0.1, -0.1], [0.1, 0.2])
    m = es.build_mes(es.DiscreteMESGen(alpha=[0.01] * 2, kappa=[0.01] * 2, omega=[9.9, 9.8], t_f=T_F,
                                       delta0=[0.5, -0.5], bounds=b), 2)
    assert m.initial_delta_hat == (0.1, -0.1) and m.initial_state == (0.1, -0.1)
    m = es.build_mes(es.ContinuousMES(a=[0.05, 0.04], omega=[7.4, 7.5], bounds=b), 2)
    assert m.initial_delta_hat == (-0.05, -0.04)
    m = es.build_mes(es.ContinuousMES(a=[0.5, 0.04], omega=[7.4, 7.5], bounds=b), 2)
    assert m.initial_delta_hat == (-0.1, -0.04)
    m = es.build_mes(es.NewtonMES(a=[0.05, 0.04], gamma=0.5, omega=[9.9, 9.8], t_f=T_F, delta0=[1, 1], bounds=b), 2)
    assert m.initial_delta_hat == (0.1, 0.2) and m.initial_state[:2] == (0.1, 0.2)


# ----------------------------------------------------------------------------- convergence on a quadratic
H = np.diag([2.0, 0.5])
D_STAR = np.array([0.3, -0.2])


def _quadratic_run(spec, iterations=200):
    m = es.build_mes(spec, 2)
    s, d = np.asarray(m.initial_state, float), np.asarray(m.initial_delta_hat, float)
    err = []
    for k in range(iterations):
        J = 0.5 * (d - D_STAR) @ H @ (d - D_STAR)
        s, d = (np.array(v).ravel() for v in m.step(k, J, s))
        err.append(np.max(np.abs(s[:2] - D_STAR)))
    return np.array(err)


def test_filtered_es_converges_on_a_quadratic():
    a = 0.05
    err = _quadratic_run(es.FilteredMES(a=[a, a], gamma=[2.0, 2.0], omega=[9.9, 9.8], t_f=T_F))
    assert err[0] > 5 * a and err[150:].max() < 0.2 * a, (err[0], err[150:].max())


def test_newton_es_converges_on_a_quadratic():
    """Newton ES with slow filters (l = 0.03, r = 0.05): the Hessian estimate needs them to stay positive definite."""
    a = 0.1
    err = _quadratic_run(es.NewtonMES(a=[a, a], gamma=0.05, omega=[9.9, 9.8], t_f=T_F, l=0.03, r=0.05))
    assert err[0] > 2.5 * a and err[150:].max() < 0.5 * a, (err[0], err[150:].max())


def test_newton_es_learns_the_inverse_hessian():
    """At the optimum, the Riccati filter's Gam tends to the inverse of the Hessian estimate (~ H scaled by the
    washout's gain at 2 theta), far from the identity it starts at."""
    a = 0.1
    m = es.build_mes(es.NewtonMES(a=[a, a], gamma=1e-9, omega=[9.9, 9.8], t_f=T_F, l=0.02, r=0.05,
                                  delta0=list(D_STAR)), 2)
    s, d = np.asarray(m.initial_state, float), np.asarray(m.initial_delta_hat, float)
    for k in range(600):
        s, d = (np.array(v).ravel() for v in m.step(k, 0.5 * (d - D_STAR) @ H @ (d - D_STAR), s))
    Hh, Gam = s[4:8].reshape(2, 2, order="F"), s[8:12].reshape(2, 2, order="F")
    np.testing.assert_allclose(np.diag(Gam), 1.0 / np.diag(Hh), rtol=0.15)
    assert np.all(np.abs(np.diag(Gam) - 1.0) > 0.4)
    ratio = np.diag(Hh) / np.diag(H)
    assert 1.0 < ratio.min() and ratio.max() < 1.6 and abs(ratio[0] / ratio[1] - 1) < 0.15, ratio


# ----------------------------------------------------------------------------- bad input
BAD = [
    (lambda: es.FilteredMES(a=[0.05], gamma=[-1.0], omega=[9.9], t_f=T_F), r"MES gamma_1 = -1 must be positive"),
    (lambda: es.NewtonMES(a=[0.05], gamma=-0.5, omega=[9.9], t_f=T_F), r"MES gamma = -0.5 \(Newton step\) must be "
     "positive"),
    (lambda: es.FilteredMES(a=[0.05], gamma=[1.0], omega=[9.9], t_f=T_F, h=2), r"MES h = 2 \(washout\) must be in "
     r"0 < h < 2"),
    (lambda: es.NewtonMES(a=[0.05], gamma=0.5, omega=[9.9], t_f=T_F, r=1), r"MES r = 1 \(Riccati rate\) must be in "
     r"0 < r < 1"),
    (lambda: es.NewtonMES(a=[0.05], gamma=0.5, omega=[9.9], t_f=T_F, h="x"), r"MES h \(washout\) must be a number"),
    (lambda: es.NewtonMES(a=[0.05, 0.04], gamma=0.5, omega=[9.9, 9.8], t_f=T_F, Gamma0=[[1, 0], [0, -1]]),
     r"NewtonMES.Gamma0 must be positive definite \(smallest eigenvalue -1\)"),
    (lambda: es.NewtonMES(a=[0.05, 0.04], gamma=0.5, omega=[9.9, 9.8], t_f=T_F, Gamma0=[[1, 0.5], [0, 1]]),
     r"NewtonMES.Gamma0 must be symmetric"),
    (lambda: es.NewtonMES(a=[0.05, 0.04], gamma=0.5, omega=[9.9, 9.8], t_f=T_F, Gamma0=[[1, 0, 0]] * 3),
     r"NewtonMES.Gamma0 has shape \(3, 3\) but must be 2 x 2"),
    (lambda: es.DiscreteMES(a=[0.05, 0.04], omega=[7.4, 7.5], t_f=T_F, bounds=([0, 1], [1, 1])),
     r"MES bounds lo_2 = 1 must be below hi_2 = 1"),
    (lambda: es.ContinuousMES(a=[0.05], omega=[7.4], bounds=([2], [1])), r"MES bounds lo_1 = 2 must be below hi_1 = 1"),
    (lambda: es.FilteredMES(a=[0.05, 0.04], gamma=[1, 1], omega=[9.9, 9.8], t_f=T_F, bounds=([0], [1])),
     r"MES bounds lo has 1 entries but delta_hat has 2"),
    (lambda: es.DiscreteMESGen(alpha=[0.1], kappa=[0.1], omega=[9.9], t_f=T_F, bounds=([0], [float("inf")])),
     r"MES bounds hi must be finite"),
    (lambda: es.ContinuousMESGen(a=[0.1], k=[0.1], omega=[9.9], bounds=[0, 1]), r"MES bounds lo must be a list"),
    (lambda: es.ContinuousMESGen(a=[0.1], k=[0.1], omega=[9.9], bounds=([0], [1], [2])),
     r"MES bounds must be a pair \(lo, hi\)"),
    (lambda: es.FilteredMES(a=[0.05, 0.04], gamma=[1.0], omega=[9.9, 9.8], t_f=T_F),
     r"FilteredMES.gamma has 1 entries but FilteredMES.a has 2"),
    (lambda: es.NewtonMES(a=[0.05], gamma=0.5, omega=[9.9, 9.8], t_f=T_F), r"NewtonMES.omega has 2 entries"),
    (lambda: es.build_mes(es.FilteredMES(a=[0.05], gamma=[1.0], omega=[9.9], t_f=T_F), 2),
     r"MES omega has 1 entries but delta_hat has 2"),
    (lambda: es.build_mes(es.NewtonMES(a=[0.05], gamma=0.5, omega=[9.9], t_f=T_F, bounds=([0], [1])), 2),
     r"MES omega has 1 entries but delta_hat has 2"),
    (lambda: es.FilteredMES(a=[0.05], gamma=[1.0], omega=[math.pi / 2], t_f=T_F), r"multiple of 2 pi"),
    (lambda: es.build_mes(object(), 1), r"FilteredMES or NewtonMES, got object"),
]


@pytest.mark.parametrize("make,match", BAD)
def test_bad_input(make, match):
    with pytest.raises(es.DesignError, match=match):
        make()


def test_bad_low_pass_constant():
    with pytest.raises(es.DesignError, match=r"MES l = 0 \(low-pass\) must be in 0 < l <= 1"):
        es.NewtonMES(a=[0.05], gamma=0.5, omega=[9.9], t_f=T_F, l=0)
    with pytest.raises(es.DesignError, match=r"MES l = 1.5 \(low-pass\)"):
        es.FilteredMES(a=[0.05], gamma=[1.0], omega=[9.9], t_f=T_F, l=1.5)


def test_design_accepts_the_new_variants():
    with pytest.raises(es.DesignError, match=r"es.FilteredMES, es.NewtonMES or None"):
        es.Design(mes="filtered")


# ----------------------------------------------------------------------------- C and closed loop
def _pendulum(name: str, mes) -> es.DesignResult:
    x = ca.SX.sym("x", 2)
    system = es.System(name=name, x=x, f=ca.vertcat(x[1], -9.8 * ca.sin(x[0])), g=ca.vertcat(0, 1), h=x[0],
                       domain=([-1.5, -5], [1.5, 5]), state_names=["theta", "omega"], input_names=["torque"],
                       output_names=["theta"])
    t = ca.SX.sym("t")
    return es.design(system, es.Design(reference=es.Reference.symbolic(t, ca.sin(t)), gains=es.PoleGains([[-2, -2]]),
                                       uncertainty=es.Case1(), mes=mes, cost=es.QuadraticCost(weights=(1.0, 1.0))))


def _mimo(name: str, mes) -> es.DesignResult:
    x = ca.SX.sym("x", 3)
    f = ca.vertcat(x[1], ca.sin(x[2]), 0)
    g = ca.vertcat(ca.horzcat(0, 0), ca.horzcat(1, 0), ca.horzcat(x[0], 1))
    s = es.System(name=name, x=x, f=f, g=g, h=ca.vertcat(x[0], x[2]), domain=([-1] * 3, [1] * 3))
    t = ca.SX.sym("t")
    return es.design(s, es.Design(reference=es.Reference.symbolic(t, ca.vertcat(0.5 * ca.sin(t), 0.3 * ca.cos(t))),
                                  gains=es.PoleGains([[-2, -2], [-3]]), uncertainty=es.Case1(), mes=mes))


C_DESIGNS = {
    "pend_filtered": partial(_pendulum, "pend_filtered",
                             es.FilteredMES(a=[0.05], gamma=[0.5], omega=[9.9], t_f=T_F, h=0.6, l=0.8,
                                            bounds=([-1.0], [1.0]))),
    "pend_newton": partial(_pendulum, "pend_newton", es.NewtonMES(a=[0.05], gamma=0.2, omega=[9.9], t_f=T_F, l=0.3)),
    "mimo_newton": partial(_mimo, "mimo_newton",
                           es.NewtonMES(a=[0.05, 0.04], gamma=0.2, omega=[9.9, 9.8], t_f=T_F, l=0.3, r=0.2,
                                        Gamma0=[[1.0, 0.2], [0.2, 0.7]], bounds=([-0.5, -0.5], [0.5, 0.5]))),
    "mimo_filtered": partial(_mimo, "mimo_filtered",
                             es.FilteredMES(a=[0.05, 0.04], gamma=[0.5, 0.3], omega=[9.9, 9.8], t_f=T_F)),
}


@pytest.mark.skipif(CC is None, reason="no C compiler")
@pytest.mark.parametrize("name", sorted(C_DESIGNS))
def test_generated_c_mes_matches_casadi(name, tmp_path):
    res = C_DESIGNS[name]()
    folder = write_folder(str(tmp_path / name), codegen.generate(res, "double"))
    lib = cbuild.load_library(cbuild.build_shared(folder, CC, out_dir=str(tmp_path / "lib")), folder)
    header = open(f"{folder}/{name}.h", encoding="utf-8").read()
    assert f"estimator state ({res.mes.equation}; {res.mes.state_layout})" in header  # the C docs name the blocks
    c_step, c_rhs = lib.role("mes_step"), lib.role("mes_rhs")
    s = np.asarray(res.mes.initial_state, float)
    for k, J in enumerate(1e-2 * _js(20)):
        want_s, want_d = (np.array(v).ravel() for v in res.mes.step(k, J, s))
        got_s, got_d = (np.asarray(v).ravel() for v in c_step(float(k), float(J), s))
        assert np.all(np.abs(got_s - want_s) <= 1e-12 * np.maximum(1.0, np.abs(want_s))), k
        assert np.all(np.abs(got_d - want_d) <= 1e-12 * np.maximum(1.0, np.abs(want_d))), k
        t = k * T_F + 0.37
        want_r = np.array(res.mes.rhs(t, s, J)).ravel()
        got_r = np.asarray(c_rhs(t, s, float(J))[0]).ravel()
        assert np.all(np.abs(got_r - want_r) <= 1e-12 * np.maximum(1.0, np.abs(want_r))), k
        s = want_s


@pytest.mark.parametrize("name", ["pend_filtered", "mimo_newton"])
def test_closed_loop_follows_the_casadi_step(name):
    res = C_DESIGNS[name]()
    delta = (0.3,) if res.mes.n_params == 1 else (0.3, -0.2)
    run = simulate(res, Scenario("learn", delta=delta, iterations=5,
                                 integrator=IntegratorSpec(method="rk4", step=0.01, jit=False)), progress=False)
    assert run.fault is None and run.iterations == 5
    s = np.asarray(res.mes.initial_state, float)
    d = np.asarray(res.mes.initial_delta_hat, float)
    for k in range(5):
        np.testing.assert_allclose(run.delta_hat[k], d, rtol=0, atol=1e-14)
        np.testing.assert_allclose(run.mes_state[k], s, rtol=0, atol=1e-14)
        s, d = (np.array(v).ravel() for v in res.mes.step(k, run.J[k], s))
    np.testing.assert_allclose(run.delta_hat_next, d, rtol=0, atol=1e-14)
    assert np.any(np.abs(run.delta_hat[1:] - run.delta_hat[0]) > 1e-6)  # it moved
