"""The averaged MES maps (issue 12, section 3) against simulated iterations and numerical averages.

Simulations iterate the built estimator itself (``MESModel.step``, or the continuous ``rhs`` integrated over
each cycle with ``J`` held, as verify/simulate.py runs it) on a quadratic ``J(d) = (d - d*)' H (d - d*)/2 + J*``.
The measured estimate is the parameter state without dither (``x`` of eqs. esa/mes, ``th`` of the filtered
forms) and ``D^`` itself for the esa_gen forms. Halving iterations are measured on the mean over 32 start phases
(the cycle counter starts at ``k0``), which removes the dither and the J-proportional oscillation; the start
offsets of the paper's forms average to zero over the phases, so the map is compared with its offsets zeroed.
"""

from __future__ import annotations

import dataclasses
import math

import casadi as ca
import numpy as np
import pytest

import esiac_sym as es
from esiac_sym.synthesis.estimator.averaging import _halving, washout_gain, averaged_map, gain_warnings

H1 = np.diag([1.5, 0.4])
H2 = np.array([[1.2, 0.5], [0.5, 0.7]])
DSTAR = np.array([0.3, -0.2])
PHASES = tuple(range(0, 32 * 97, 97))


def _run(mes, H, dstar, N, j_star=0.0, k0=0, d0=None):
    """The estimate (state part) over ``N`` iterations started at cycle ``k0``."""
    n = mes.n_params
    state = np.asarray(mes.initial_state, float).copy()
    if d0 is not None:
        state[:n] = d0
    if mes.kind == "continuous":
        s, t, Jp, t0 = ca.SX.sym("s", len(state)), ca.SX.sym("t"), ca.SX.sym("J"), ca.SX.sym("t0")
        F = ca.integrator("m", "cvodes", {"x": s, "p": ca.vertcat(Jp, t0), "t": t, "ode": mes.rhs(t0 + t, s, Jp)},
                          0.0, mes.t_f, {"reltol": 1e-10, "abstol": 1e-12})
        dh = np.array(mes.output(k0 * mes.t_f, state)).ravel()
    else:
        dh = np.array(mes.step(k0 - 1, 0.0, state)[1]).ravel() if k0 else np.asarray(mes.initial_delta_hat, float)
        if d0 is not None and mes.variant in ("esa_gen_discrete",):
            dh = state[:n].copy()
    est, Js = [state[:n].copy()], []
    for k in range(k0, k0 + N):
        e = dh - dstar
        J = 0.5 * e @ H @ e + j_star
        Js.append(J)
        if mes.kind == "discrete":
            if k == k0 and mes.variant in ("filtered_es", "newton_es"):
                state[-1] = J  # the washout starts at the first cost (as the step does at k = 0)
            sn, d = mes.step(k, J, state)
            state, dh = np.array(sn).ravel(), np.array(d).ravel()
        else:
            state = np.array(F(x0=state, p=[J, k * mes.t_f])["xf"]).ravel()
            dh = np.array(mes.output((k + 1) * mes.t_f, state)).ravel()
        if not np.all(np.isfinite(state)) or np.max(np.abs(state)) > 1e6:
            break
        est.append(state[:n].copy())
    return np.array(est), np.array(Js)


def _phase_averaged_error(mes, H, dstar, N):
    runs = [_run(mes, H, dstar, N, k0=k0)[0] for k0 in PHASES]
    return np.linalg.norm(np.mean(runs, axis=0) - dstar, axis=1)


def _no_offsets(m):
    n = m.n_params
    return dataclasses.replace(m, start_offset=(0.0,) * n, start_offset_per_j=(0.0,) * n)


def _fh(H, th, h):
    n = len(th)
    F = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            F[i, j] = washout_gain(2 * th[i], h) if i == j else 0.5 * (washout_gain(th[i] - th[j], h) + washout_gain(th[i] + th[j], h))
    return F * H


_TH = np.array([1.9, 1.5])


def _spec(name, H):
    if name == "esa":
        return es.DiscreteMES(a=[0.08, 0.165], omega=[0.06, 0.075], t_f=10.0)
    if name == "esa_gen_discrete":
        return es.DiscreteMESGen(alpha=[0.015, 0.015], kappa=[0.05, 0.05], omega=[9.9, 9.8], t_f=4.0)
    if name == "mes":
        return es.ContinuousMES(a=[0.08, 0.16], omega=[0.1, 0.13], t_f=10.0)
    if name == "esa_gen":
        return es.ContinuousMESGen(a=[0.016, 0.02], k=[0.4, 0.8], omega=[0.1, 0.13], t_f=10.0)
    if name == "filtered_es":
        return es.FilteredMES(a=[0.05, 0.05], gamma=[1.5, 4.0], omega=list(_TH / 4), t_f=4.0)
    if name == "filtered_es_lowpass":
        return es.FilteredMES(a=[0.05, 0.05], gamma=[1.5, 4.0], omega=list(_TH / 4), t_f=4.0, l=0.5)
    assert name == "newton_es"
    return es.NewtonMES(a=[0.15, 0.15], gamma=0.05, omega=list(_TH / 4), t_f=4.0, l=0.1, r=0.02,
                        Gamma0=np.linalg.inv(_fh(H, _TH, 0.5)).tolist())


VARIANTS = ("esa", "esa_gen_discrete", "mes", "esa_gen", "filtered_es", "filtered_es_lowpass", "newton_es")


@pytest.mark.slow
@pytest.mark.parametrize("H", [H1, H2], ids=["diag", "full"])
@pytest.mark.parametrize("name", VARIANTS)
def test_halving_iteration_matches_simulation(name, H):
    mes = es.build_mes(_spec(name, H), 2)
    m = _no_offsets(averaged_map(mes))
    err = _phase_averaged_error(mes, H, DSTAR, 150)
    measured = _halving(err)
    predicted = m.halving_iteration(H, -DSTAR)
    assert measured is not None and predicted is not None
    assert 8 <= predicted <= 60
    assert abs(measured - predicted) <= 0.3 * predicted, (measured, predicted)


@pytest.mark.parametrize("name", ["mes", "filtered_es"])
def test_single_run_with_start_offsets(name):
    """One run from cycle 0 (dither and J-excursion included), the map with its start offsets."""
    mes = es.build_mes(_spec(name, H1), 2)
    est, _ = _run(mes, H1, DSTAR, 120)
    measured = _halving(np.linalg.norm(est - DSTAR, axis=1))
    predicted = averaged_map(mes).halving_iteration(H1, -DSTAR)
    assert abs(measured - predicted) <= 0.3 * predicted, (measured, predicted)


def test_second_order_matches_hand_formula():
    """1-D eq. esa: the second-order mean, derived by hand: c = c0 + c1 Jbar + a^4 t_f^2 H (2 s + sin(5 th/2)) / (32 s)."""
    a, t_f, w, H, js = 0.18, 10.0, 0.13, 0.4, 0.02
    m = averaged_map(es.build_mes(es.DiscreteMES(a=[a], omega=[w], t_f=t_f), 1))
    th = w * t_f
    s = math.sin(th / 2)
    jbar = js + a ** 2 * H / 4
    c = a ** 2 * t_f * math.cos(th) / 2 + a ** 2 * t_f ** 2 * jbar / 4 \
        + a ** 4 * t_f ** 2 * H * (2 * s + math.sin(2.5 * th)) / (32 * s)
    assert m.effective_gain([[H]], js)[0, 0] == pytest.approx(c * H, rel=2e-3)
    assert m.effective_gain([[H]], js, order=1)[0, 0] == pytest.approx((c0 := a ** 2 * t_f * math.cos(th) / 2
                                                                       + a ** 2 * t_f ** 2 * jbar / 4) * H, rel=1e-12)
    assert c0 != pytest.approx(c, rel=1e-2)  # the second-order term is not negligible here


def test_gains_against_numerical_averages():
    """c_i from the mean over 10000 iterations of the exact demodulation products (independent of the closed forms)."""
    k = np.arange(10000)
    # eq. esa: update a t_f cos(th k) J(k); J(k) produced with the dither -a cos(th (k-1))
    a, w, t_f = np.array([0.05, 0.04]), np.array([7.4, 7.5]), 4.0
    m = averaged_map(es.build_mes(es.DiscreteMES(a=list(a), omega=list(w), t_f=t_f), 2))
    for i in range(2):
        th = w[i] * t_f
        num = -np.mean(a[i] * t_f * np.cos(th * k) * (-a[i] * np.cos(th * (k - 1))))
        assert m.gain[i] == pytest.approx(num, rel=1e-3, abs=1e-9)
    assert m.climbs == (0,)
    # discrete eq. esa_gen: the dither is the running sum of t_f alpha sqrt(w) cos(th m); update -t_f kappa sqrt(w) sin
    al, ka, w = np.array([0.01, 0.02]), np.array([0.03, 0.01]), np.array([9.9, 9.8])
    m = averaged_map(es.build_mes(es.DiscreteMESGen(alpha=list(al), kappa=list(ka), omega=list(w), t_f=t_f), 2))
    for i in range(2):
        th = w[i] * t_f
        D = np.concatenate([[0.0], np.cumsum(t_f * al[i] * np.sqrt(w[i]) * np.cos(th * k))[:-1]])
        D -= D.mean()
        num = -np.mean(-t_f * ka[i] * np.sqrt(w[i]) * np.sin(th * k) * D)
        assert m.gain[i] == pytest.approx(num, rel=1e-3)
        # the J-excursion: the running sum of -t_f kappa sqrt(w) sin(th m) per unit J, demodulated the same way
        X = np.concatenate([[0.0], np.cumsum(-t_f * ka[i] * np.sqrt(w[i]) * np.sin(th * k))[:-1]])
        X -= X.mean()
        assert m.gain_per_j[i] == pytest.approx(-np.mean(-t_f * ka[i] * np.sqrt(w[i]) * np.sin(th * k) * X), rel=1e-3)
        assert m.j_excursion[i] == pytest.approx((X.max() - X.min()) / 2, rel=1e-3)
        assert m.dither_amplitude[i] == pytest.approx((D.max() - D.min()) / 2, rel=1e-3)
    # sampled eq. mes: the cycle's integral of a cos(w t) J, and D^(k) = x(k) - a cos(th k)
    a, w, t_f = np.array([0.05, 0.07]), np.array([0.31, 0.47]), 4.0
    m = averaged_map(es.build_mes(es.ContinuousMES(a=list(a), omega=list(w)), 2), t_f)
    tq = np.linspace(0.0, t_f, 201)
    for i in range(2):
        th = w[i] * t_f
        integral = np.array([np.trapezoid(a[i] * np.cos(w[i] * (kk * t_f + tq)), tq) for kk in k[:2000]])
        num = -np.mean(integral * (-a[i] * np.cos(th * k[:2000])))
        assert m.gain[i] == pytest.approx(num, rel=2e-3)
    # sampled eq. esa_gen: dither (a/sqrt(w)) sin(w t) of D, update the cycle's integral of -k sqrt(w) sin(w t) J
    kk_, a = np.array([0.3, 0.2]), np.array([0.05, 0.07])
    m = averaged_map(es.build_mes(es.ContinuousMESGen(a=list(a), k=list(kk_), omega=list(w), t_f=t_f), 2))
    for i in range(2):
        integral = np.array([np.trapezoid(-kk_[i] * np.sqrt(w[i]) * np.sin(w[i] * (c * t_f + tq)), tq) for c in k[:2000]])
        num = -np.mean(integral * (a[i] / np.sqrt(w[i])) * np.sin(w[i] * t_f * k[:2000]))
        assert m.gain[i] == pytest.approx(num, rel=2e-3)
    # filtered ES: the washout recursion run on J = sin(th k), demodulated by sin(th k), times a gamma
    a, g, w, h = np.array([0.05, 0.1]), np.array([1.0, 2.0]), np.array([0.475, 0.375]), 0.7
    m = averaged_map(es.build_mes(es.FilteredMES(a=list(a), gamma=list(g), omega=list(w), t_f=t_f, h=h), 2))
    for i in range(2):
        th = w[i] * t_f
        J, jf, eta = np.sin(th * k), 0.0, np.empty(k.size)
        for kk in k:
            eta[kk] = J[kk] - jf
            jf += h * eta[kk]
        num = g[i] * a[i] * np.mean(eta[100:] * np.sin(th * k[100:]))
        assert m.gain[i] == pytest.approx(num, rel=2e-3)
        assert m.sign_factor[i][1] > 0


def test_newton_hessian_factor_against_numerical_average():
    """Newton ES: Hh tracks F .* H; the demodulation N eta of the Hessian terms of J averaged over 20000 iterations."""
    a, w, t_f, h = np.array([0.1, 0.12]), np.array([0.475, 0.375]), 4.0, 0.5
    H = np.array([[1.0, 0.3], [0.3, 0.6]])
    th = w * t_f
    k = np.arange(20000)
    S = np.sin(np.outer(k, th))
    J = 0.5 * np.einsum("ki,ij,kj->k", S * a, H, S * a)
    jf, eta = J[0], np.empty(k.size)
    for kk in k:
        eta[kk] = J[kk] - jf
        jf += h * eta[kk]
    N = np.empty((2, 2))
    for i in range(2):
        for j in range(2):
            d = (16 / a[i] ** 2) * (S[:, i] ** 2 - 0.5) if i == j else (4 / (a[i] * a[j])) * S[:, i] * S[:, j]
            N[i, j] = np.mean(d[100:] * eta[100:])
    np.testing.assert_allclose(N, _fh(H, th, h), rtol=5e-3)
    m = averaged_map(es.build_mes(es.NewtonMES(a=list(a), gamma=0.5, omega=list(w), t_f=t_f, h=h), 2))
    G = m.effective_gain(np.diag([1.5, 0.4]))
    np.testing.assert_allclose(np.diag(G), m.gain, rtol=1e-12)  # diagonal H: the reported per-parameter gain


def test_climbing_parameter_moves_away():
    """eq. esa with cos(theta) < 0 for both parameters: the simulated estimate leaves d*, as the map predicts."""
    mes = es.build_mes(es.DiscreteMES(a=[0.08, 0.12], omega=[0.22, 0.25], t_f=10.0), 2)
    m = _no_offsets(averaged_map(mes))
    assert m.climbs == (0, 1) and all(v < 0 for _, v in m.sign_factor)
    assert m.rate(H1) > 1.0 and m.halving_iteration(H1, -DSTAR) is None
    err = _phase_averaged_error(mes, H1, DSTAR, 40)
    pred = m.predict(H1, -DSTAR, 40)
    assert np.all(np.diff(err[::5]) > 0) and err[40] > 1.2 * err[0] and pred[40] > 1.2 * pred[0]
    assert err[40] - err[0] == pytest.approx(pred[40] - pred[0], rel=0.3)


def test_step_bound_predicts_divergence():
    """step_bound >= 2: the simulation diverges; a small one converges (< 2 is necessary, not sufficient: see
    AveragedMap.instant_gain)."""
    H = H1
    for gamma, diverges in (([55.0, 180.0], True), ([2.1, 6.9], False)):
        mes = es.build_mes(es.FilteredMES(a=[0.05, 0.05], gamma=gamma, omega=list(_TH / 4), t_f=4.0), 2)
        m = averaged_map(mes)
        assert (m.step_bound(H) >= 2.0) == diverges and (m.rate(H) > 1.0) == diverges
        est, _ = _run(mes, H, DSTAR, 60)
        final = np.linalg.norm(est[-1] - DSTAR)
        assert (final > 3 * np.linalg.norm(DSTAR)) == diverges, final


def test_step_bound_of_low_pass_uses_jury_bound():
    """With the low-pass l, stability iff mu < 2 (2 - l) / l: step_bound = mu l / (2 - l), against eig(Phi)."""
    mes = es.build_mes(es.FilteredMES(a=[0.05, 0.05], gamma=[1.0, 1.0], omega=list(_TH / 4), t_f=4.0, l=0.4), 2)
    m = averaged_map(mes)
    for scale in (0.5, 0.99, 1.01, 1.5):
        Hs = H2 * scale * 2.0 / m.step_bound(H2)
        assert (m.rate(Hs) < 1.0) == (scale < 1.0)


@pytest.mark.parametrize("name", ["filtered_es", "esa_gen_discrete", "esa"])
def test_dither_penalty_against_simulated_mean_cost(name):
    spec = {"filtered_es": es.FilteredMES(a=[0.1, 0.08], gamma=[1.0, 1.0], omega=list(_TH / 4), t_f=4.0),
            "esa_gen_discrete": es.DiscreteMESGen(alpha=[0.02, 0.02], kappa=[1e-4, 1e-4], omega=[9.9, 9.8], t_f=4.0),
            "esa": es.DiscreteMES(a=[0.1, 0.08], omega=[0.06, 0.075], t_f=10.0)}[name]
    mes = es.build_mes(spec, 2)
    m = averaged_map(mes)
    d0 = DSTAR - np.asarray(m.start_offset)  # the mean estimate starts at d*
    _, Js = _run(mes, H2, DSTAR, 3000, d0=d0)
    assert np.mean(Js) == pytest.approx(m.dither_penalty(H2), rel=0.05)


def test_example_warnings():
    sd = es.build_mes(es.DiscreteMES(a=[0.05, 0.04], omega=[7.4, 7.5], t_f=4.0), 2)  # Table 2
    w = gain_warnings(sd)
    assert w == ("MES parameter 1 (delta_hat_1): averaged update climbs the cost: cos(omega_1 t_f) = cos(29.6) = -0.243 "
                 "(eq. esa demodulates J(k) one step after the dither that produced it); choose omega_1 with "
                 "cos(omega_1 t_f) > 0",)
    m = averaged_map(sd)
    assert m.sign_factor[1][0] == "cos(omega_2 t_f)" and m.sign_factor[1][1] == pytest.approx(math.cos(30.0))
    tv = es.build_mes(es.DiscreteMESGen(alpha=[0.01, 0.01], kappa=[0.01, 0.01], omega=[9.9, 9.8], t_f=4.0), 2)
    assert gain_warnings(tv) == ()
    bad = es.build_mes(es.DiscreteMESGen(alpha=[0.01], kappa=[0.01], omega=[1.0], t_f=4.0), 1)  # 4 rad: in (pi, 2 pi)
    (line,) = gain_warnings(bad)
    assert "cot(omega_1 t_f / 2) = cot(4 / 2) = -0.458" in line


def test_bad_input():
    m = averaged_map(es.build_mes(es.DiscreteMES(a=[0.05, 0.04], omega=[7.4, 7.5], t_f=4.0), 2))
    with pytest.raises(es.DesignError, match="Hessian must be a finite 2 x 2"):
        m.rate(np.eye(3))
    with pytest.raises(es.DesignError, match="e0 has 3 entries"):
        m.predict(H1, [1, 2, 3], 5)
    with pytest.raises(es.DesignError, match="needs the cycle time"):
        averaged_map(es.build_mes(es.ContinuousMES(a=[0.1], omega=[1.0]), 1))
