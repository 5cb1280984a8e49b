"""MES variants against first iterations computed by hand with the math module."""

import math

import numpy as np
import pytest

import esiac_sym as es


def test_discrete_esa_table2_first_iterations():
    m = es.build_mes(es.DiscreteMES(a=[0.05, 0.04], omega=[7.4, 7.5], t_f=4.0), 2)
    assert m.initial_delta_hat == (0.0, 0.0) and m.initial_state == (0.0, 0.0)
    x = np.zeros(2)
    a, w, tf = [0.05, 0.04], [7.4, 7.5], 4.0
    for k, J in enumerate([6.0, 5.2, 4.1]):
        x_next, d = (np.array(v).ravel() for v in m.step(k, J, x))
        hand_x = [x[i] + a[i] * tf * math.sin(w[i] * tf * k + math.pi / 2) * J for i in range(2)]
        hand_d = [hand_x[i] + a[i] * math.sin(w[i] * tf * k - math.pi / 2) for i in range(2)]
        np.testing.assert_allclose(x_next, hand_x, rtol=1e-14, atol=1e-15)
        np.testing.assert_allclose(d, hand_d, rtol=1e-14, atol=1e-15)
        x = x_next
    # first step by hand: x(1) = a t_f J(0), delta(1) = x(1) - a
    m1 = np.array(m.step(0, 6.0, [0, 0])[1]).ravel()
    np.testing.assert_allclose(m1, [0.05 * 4 * 6 - 0.05, 0.04 * 4 * 6 - 0.04], rtol=1e-14)


def test_discrete_esa_gen_table3_first_iterations():
    m = es.build_mes(es.DiscreteMESGen(alpha=[0.01, 0.01], kappa=[0.01, 0.01], omega=[9.9, 9.8], t_f=4.0), 2)
    d = np.zeros(2)
    w, tf = [9.9, 9.8], 4.0
    for k, J in enumerate([7.0, 3.0]):
        nxt, out = (np.array(v).ravel() for v in m.step(k, J, d))
        hand = [d[i] + tf * (0.01 * math.sqrt(w[i]) * math.cos(w[i] * tf * k)
                             - 0.01 * math.sqrt(w[i]) * math.sin(w[i] * tf * k) * J) for i in range(2)]
        np.testing.assert_allclose(nxt, hand, rtol=1e-14)
        np.testing.assert_array_equal(nxt, out)
        d = nxt
    np.testing.assert_allclose(np.array(m.step(0, 7.0, [0, 0])[0]).ravel(),
                               [0.04 * math.sqrt(9.9), 0.04 * math.sqrt(9.8)], rtol=1e-14)


def test_continuous_mes_rhs_and_output():
    m = es.build_mes(es.ContinuousMES(a=[0.05, 0.04], omega=[7.4, 7.5]), 2)
    t, J, s = 0.37, 2.5, np.array([0.1, -0.2])
    np.testing.assert_allclose(np.array(m.rhs(t, s, J)).ravel(),
                               [0.05 * math.cos(7.4 * t) * J, 0.04 * math.cos(7.5 * t) * J], rtol=1e-14)
    np.testing.assert_allclose(np.array(m.output(t, s)).ravel(),
                               [0.1 - 0.05 * math.cos(7.4 * t), -0.2 - 0.04 * math.cos(7.5 * t)], rtol=1e-14)
    assert m.initial_delta_hat == pytest.approx((-0.05, -0.04))


def test_continuous_esa_gen_rhs():
    m = es.build_mes(es.ContinuousMESGen(a=[0.01, 0.02], k=[0.3, 0.4], omega=[9.9, 9.8]), 2)
    t, J = 1.3, 0.8
    hand = [0.01 * math.sqrt(9.9) * math.cos(9.9 * t) - 0.3 * math.sqrt(9.9) * math.sin(9.9 * t) * J,
            0.02 * math.sqrt(9.8) * math.cos(9.8 * t) - 0.4 * math.sqrt(9.8) * math.sin(9.8 * t) * J]
    np.testing.assert_allclose(np.array(m.rhs(t, [0, 0], J)).ravel(), hand, rtol=1e-14)
    np.testing.assert_array_equal(np.array(m.output(t, [0.5, 0.6])).ravel(), [0.5, 0.6])


def test_continuous_mes_descends_a_quadratic():
    """Averaged over the dither, eq. mes moves the estimate toward the minimum of J."""
    m = es.build_mes(es.ContinuousMES(a=[0.5], omega=[50.0]), 1)
    s, dt = np.array([0.0]), 1e-3
    for k in range(20000):
        t = k * dt
        d = float(m.output(t, s))
        J = (d - 1.0) ** 2
        s = s + dt * np.array(m.rhs(t, s, J)).ravel()
    # averaged: x' = -a^2 (x - 1) / 2 ... the estimate must end near the minimiser 1 and have left 0
    assert abs(float(s[0]) - 1.0) < 0.1


@pytest.mark.parametrize("make, msg", [
    (lambda: es.DiscreteMES(a=[0.1, 0.1], omega=[7.4, 7.4], t_f=4), r"omega_1 = omega_2 = 7.4"),
    (lambda: es.ContinuousMES(a=[0.1, 0.1, 0.1], omega=[1.5, 2.0, 3.5]), r"omega_1 \+ omega_2 = omega_3"),
    (lambda: es.ContinuousMES(a=[0.1, 0.1], omega=[1.0, 2.0]), r"omega_1 \+ omega_1 = omega_2"),
    (lambda: es.DiscreteMES(a=[0.1, -0.1], omega=[7.4, 7.5], t_f=4), r"a_2 = -0.1 must be positive"),
    (lambda: es.DiscreteMES(a=[0.1, 0.0], omega=[7.4, 7.5], t_f=4), r"a_2 = 0 must be positive"),
    (lambda: es.DiscreteMES(a=[0.1, 0.1], omega=[7.4, 7.5], t_f=0), r"t_f .* must be a positive number"),
    (lambda: es.DiscreteMES(a=[0.1, 0.1], omega=[7.4, 7.5], t_f=-4), r"t_f .* must be a positive number"),
    (lambda: es.DiscreteMESGen(alpha=[0.1, 0.1], kappa=[0.1, 0], omega=[9.9, 9.8], t_f=4), r"kappa_2 = 0 must be positive"),
    (lambda: es.DiscreteMES(a=[0.1], omega=[7.4], t_f=4), r"a has 1 entries but delta_hat has 2"),
    (lambda: es.DiscreteMES(a=[0.1, 0.1], omega=[1.0, 1.0 + 2 * math.pi / 4], t_f=4), r"alias to the same sampled"),
    (lambda: es.DiscreteMES(a=[0.1, 0.1], omega=[math.pi / 2, 7.5], t_f=4), r"multiple of 2 pi"),
])
def test_bad_mes(make, msg):
    """Refused where the spec is made (all but the count against delta_hat, which needs the design)."""
    if "delta_hat has" in msg:
        spec = make()
        with pytest.raises(es.DesignError, match=msg):
            es.build_mes(spec, 2)
    else:
        with pytest.raises(es.DesignError, match=msg):
            make()


def test_aliasing_check_can_be_disabled():
    spec = es.DiscreteMES(a=[0.1, 0.1], omega=[1.0, 1.0 + 2 * math.pi / 4], t_f=4, check_aliasing=False)
    assert es.build_mes(spec, 2).n_params == 2


def test_discrete_variants_carry_their_continuous_law():
    d = es.build_mes(es.DiscreteMES(a=[0.05, 0.04], omega=[7.4, 7.5], t_f=4.0), 2)
    c = es.build_mes(es.ContinuousMES(a=[0.05, 0.04], omega=[7.4, 7.5]), 2)
    dg = es.build_mes(es.DiscreteMESGen(alpha=[0.01, 0.02], kappa=[0.3, 0.4], omega=[9.9, 9.8], t_f=4.0), 2)
    cg = es.build_mes(es.ContinuousMESGen(a=[0.01, 0.02], k=[0.3, 0.4], omega=[9.9, 9.8]), 2)
    for t, J, s in ((0.3, 1.2, [0.1, 0.2]), (2.9, 0.4, [-0.3, 0.5])):
        for disc, cont in ((d, c), (dg, cg)):
            np.testing.assert_array_equal(np.array(disc.rhs(t, s, J)), np.array(cont.rhs(t, s, J)))
            np.testing.assert_array_equal(np.array(disc.output(t, s)), np.array(cont.output(t, s)))
