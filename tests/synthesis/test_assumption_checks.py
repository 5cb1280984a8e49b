"""The assumption checks of :mod:`esiac_sym.synthesis.lie` on hand-derivable models.

Each class of defect has tests that a design refuses it (naming the quantity, the reason and a point of
the domain) and accepts its harmless variant (and says why):

1. non-smooth operations in f, g, h (Assumption 1), reached on X or not;
2. f, g, h, xi, b not finite at a sample;
3. scale: boxes near the largest floats and of width 1e-20, too narrow a box, and zero_tol / rank_tol relative;
4. LinearizationOptions validated when built;
5. size: simplification bounded, decisions independent of it, progress logged.
"""

import logging
import re

import casadi as ca
import numpy as np
import pytest

import esiac_sym as es
from esiac_sym.synthesis import lie, smoothness
from systems import HAND, random_points

X2 = ca.SX.sym("x", 2)
x1, x2 = X2[0], X2[1]


def double_integrator(h=None, g2=None, f2=None, domain=([-1, -1], [1, 1]), g=None, name="t"):
    """x1' = x2, x2' = f2 + g2 u, y = h: by hand r = 2 with A = dh/dx1 g2 when h depends on x1 only."""
    return es.System(name=name, x=X2, f=ca.vertcat(x2, 0 if f2 is None else f2),
                     g=ca.vertcat(0, 1) if g is None and g2 is None else (g if g is not None else ca.vertcat(0, g2)),
                     h=x1 if h is None else h, domain=domain)


def point_of(message: str) -> np.ndarray:
    """The point ``x=[...]`` a message names."""
    m = re.search(r"x=\[([^\]]*)\]", message)
    assert m, message
    return np.array([float(v) for v in m.group(1).split(",")])


# ------------------------------------------------------------------------------ 1. non-smooth operations
def test_fabs_of_a_state_is_accepted_and_stated_when_the_domain_keeps_its_sign():
    lin = es.linearize(double_integrator(h=ca.fabs(x1), domain=([0.5, -1], [1, 1])))
    assert lin.relative_degree == (2,)
    assert lin.checks.smoothness == (
        "fabs(x1) in h row 1 (output y1): smooth on X, its argument keeps its sign (within [0.5, 1])",)
    assert lin.checks.to_dict()["smoothness"] == list(lin.checks.smoothness)
    # on X, |x1| = x1: A = 1 (the derivative of |x1| there), as by hand
    assert float(lin.A([0.7, 0.3])) == 1.0


def test_the_summary_says_why_an_accepted_non_smooth_operation_is_harmless():
    res = es.design(double_integrator(h=ca.fabs(x1), domain=([0.5, -1], [1, 1])), es.Design(uncertainty=None, mes=None))
    text = res.summary()
    assert "smoothness (Assumption 1): 1 non-smooth operation(s) of f, g, h, none reached on X:" in text
    assert "    fabs(x1) in h row 1 (output y1): smooth on X, its argument keeps its sign (within [0.5, 1])" in text


@pytest.mark.parametrize("domain", [([-1, -1], [1, 1]), ([-0.7, -1], [1.3, 1])], ids=["0 sampled", "0 between samples"])
def test_fabs_of_a_state_is_refused_when_the_domain_crosses_zero(domain):
    """|x1| has a kink at x1 = 0: L_g L_f h = sign(x1) jumps there (today's code accepted the second box)."""
    with pytest.raises(es.LinearizationError, match=r"^h row 1 \(output y1\): fabs\(x1\) is not smooth on the domain "
                                                    r"\(Assumption 1.*\): its argument changes sign at x=\[") as err:
        es.linearize(double_integrator(h=ca.fabs(x1), domain=domain))
    assert abs(point_of(str(err.value))[0]) < 1e-12


# (label, g2 with the kink at x1 = c inside [-1, 1], c, what the message says, an accepted variant's g2)
KINKS = [
    ("sign", 2 + ca.sign(x1 - 0.31), 0.31, r"sign\(\(x1-0\.31\)\) is not smooth.*its argument changes sign",
     2 + ca.sign(x1 + 3)),
    ("fmax", 3 + ca.fmax(x1, 0.2), 0.2, r"fmax\(x1,0\.2\) is not smooth.*its two arguments cross", 3 + ca.fmax(x1, 2)),
    ("fmin", 3 + ca.fmin(x1, -0.4), -0.4, r"fmin\(x1,-0\.4\) is not smooth.*its two arguments cross",
     3 + ca.fmin(x1, 2)),
    ("floor", 3 + ca.floor(x1 + 0.5), -0.5, r"floor\(\(x1\+0\.5\)\) is not smooth.*crosses the integer 0",
     3 + ca.floor(0.4 * x1 + 0.5)),
    ("ceil", 3 + ca.ceil(0.5 * x1 - 0.25), 0.5, r"ceil\(\(\(0\.5\*x1\)-0\.25\)\) is not smooth.*crosses the integer 0",
     3 + ca.ceil(0.4 * x1 + 0.5)),
    ("comparison", ca.if_else(x1 < 0.3, 1, 2), 0.3, r"\(x1<0\.3\) is not smooth.*it changes value",
     ca.if_else(x1 < -2, 1, 2)),
    ("fmod", 3 + ca.fmod(x1 + 3.5, 2), 0.5, r"fmod\(\(x1\+3\.5\),2\) is not smooth.*crosses the integer 2",
     3 + ca.fmod(0.2 * x1 + 3, 2)),
    ("copysign", 3 + ca.copysign(1, x1 - 0.1), 0.1, r"copysign\(.*is not smooth.*second argument changes sign",
     3 + ca.copysign(1, x1 + 2)),
]


@pytest.mark.parametrize("label, g2, c, what, ok", KINKS, ids=[k[0] for k in KINKS])
def test_each_non_smooth_operation_is_refused_where_reached_and_stated_where_not(label, g2, c, what, ok):
    with pytest.raises(es.LinearizationError, match=r"^g row 2, column 1 \(state x2, input u1\): " + what) as err:
        es.linearize(double_integrator(g2=g2))
    assert point_of(str(err.value))[0] == pytest.approx(c, abs=1e-9)
    lin = es.linearize(double_integrator(g2=ok))
    assert lin.relative_degree == (2,)
    assert len(lin.checks.smoothness) == 1 and "in g row 2, column 1 (state x2, input u1): smooth on X" in \
        lin.checks.smoothness[0]


def test_a_comparison_that_only_touches_the_domain_boundary_is_constant_and_accepted():
    """if_else(x1 < 0, -x1, x1) = |x1| is x1 on [0, 1]: x1 < 0 never holds there."""
    lin = es.linearize(double_integrator(h=ca.if_else(x1 < 0, -x1, x1), domain=([0, -1], [1, 1])))
    assert lin.relative_degree == (2,)
    assert lin.checks.smoothness == ("(x1<0) in h row 1 (output y1): smooth on X, its value is constant, its two sides "
                                     "do not cross (difference within [0, 1])",)


def test_a_kink_reached_only_between_the_samples_is_found_by_the_local_search():
    """|s| with s < 0 only in a disc of radius 1e-3 around (0.31415, 0.2718): no sample falls in it."""
    s = (x1 - 0.31415) ** 2 + (x2 - 0.2718) ** 2 - 1e-6
    with pytest.raises(es.LinearizationError, match=r"^g row 2, column 1 \(state x2, input u1\): fabs\(.*\) is not smooth "
                                                    r"on the domain .*: its argument changes sign at x=\[") as err:
        es.linearize(double_integrator(g2=3 + ca.fabs(s)))
    np.testing.assert_allclose(point_of(str(err.value)), [0.31415, 0.2718], atol=2e-3)


def test_atan2_is_refused_on_its_branch_cut_and_accepted_away_from_it():
    with pytest.raises(es.LinearizationError, match=r"atan2\(x2,x1\) is not smooth.*branch cut \(y = 0, x <= 0\)"):
        es.linearize(double_integrator(g2=3 + ca.atan2(x2, x1)))
    lin = es.linearize(double_integrator(g2=5 + ca.atan2(x2, x1 + 2)))
    assert "atan2" in lin.checks.smoothness[0] and "stays off its branch cut" in lin.checks.smoothness[0]


@pytest.mark.parametrize("g2, what", [
    (1 / (x1 - 0.3141), r"\(1\./\(x1-0\.3141\)\) is singular on the domain.*its denominator changes sign"),
    (ca.log((x1 - 0.3141) ** 2), r"log\(sq\(\(x1-0\.3141\)\)\) is singular.*its argument reaches 0 or below"),
    (3 + ca.sqrt(x1 * x1 - 0.6282 * x1 + 0.3141 ** 2), r"sqrt\(.*\) is singular.*its argument reaches 0 or below"),
    (3 + ca.asin(1 - (x1 - 0.3141) ** 2), r"asin\(.*\) is singular.*reaches \|\.\| >= 1"),
], ids=["pole", "log", "sqrt", "asin"])
def test_a_singularity_between_the_samples_is_refused(g2, what):
    """Each is singular at x1 = 0.3141 only, which no sample hits: every sample is finite (today's code accepted them)."""
    with pytest.raises(es.LinearizationError, match=r"^g row 2, column 1 \(state x2, input u1\): " + what) as err:
        es.linearize(double_integrator(g2=g2))
    assert point_of(str(err.value))[0] == pytest.approx(0.3141, abs=1e-4)


def test_smooth_models_state_nothing_and_keep_their_record():
    arm = es.library.two_link_manipulator()
    d = es.linearize(arm.system).checks.to_dict()
    assert "smoothness" not in d and "notes" not in d
    # divisions far from their poles are checked silently
    lin = es.linearize(double_integrator(g2=1 / (x1 + 3)))
    assert lin.checks.smoothness == ()


def test_non_smooth_operations_of_a_mechanical_form_are_checked_in_its_factors():
    """Coulomb friction sign(q') in fM jumps at q' = 0, inside the arm's domain."""
    x = ca.SX.sym("x", 2)
    s = es.System.mechanical(name="fric", x=x, f0=ca.vertcat(x[1], 0), gB=ca.vertcat(0, 1), M=ca.SX(2),
                             fM=-0.3 * ca.sign(x[1]), h=x[0], domain=([-1, -1], [1, 1]))
    with pytest.raises(es.LinearizationError, match=r"^form\.fM row 1 \(input u1\): sign\(x2\) is not smooth.*x=\["):
        es.linearize(s)


# ------------------------------------------------------------------------------------------ 2. finiteness
@pytest.mark.parametrize("system, what", [
    (lambda: double_integrator(f2=ca.sqrt(x1)), r"^f row 2 \(state x2\) is not finite \(nan\) at x=\[-1, -1\]"),
    (lambda: double_integrator(g2=1 / x1), r"^g row 2, column 1 \(state x2, input u1\) is not finite \(inf\) at "
                                           r"x=\[0, "),
    (lambda: double_integrator(h=x1 + ca.sqrt(x2 - 0.5)),
     r"^h row 1 \(output y1\) is not finite \(nan\) at x=\[-1, -1\]"),
], ids=["sqrt of a negative state in f", "division by a state in g", "sqrt in h"])
def test_f_g_h_not_finite_at_a_sample_are_refused_naming_the_entry(system, what):
    with pytest.raises(es.LinearizationError, match=what + r".*defined on all of the domain"):
        es.linearize(system())


def test_b_not_finite_at_a_sample_is_refused():
    """f1 = x2 + exp(exp(6.5 x1)) is finite on X (1e289 at most); b = L_f^2 h = (d f1 / dx1) f1 overflows near x1 = 1."""
    s = es.System(name="bov", x=X2, f=ca.vertcat(x2 + ca.exp(ca.exp(6.5 * x1)), 0), g=ca.vertcat(0, 1), h=x1,
                  domain=([-1, -1], [1, 1]))
    with pytest.raises(es.LinearizationError, match=r"^output y1: b = L_f\^2 h is not finite \(inf\) at x=\[") as err:
        es.linearize(s)
    assert point_of(str(err.value))[0] > 0.85


def test_a_normal_form_coordinate_not_finite_is_named():
    """The coordinates xi = (h, L_f h, ...) are checked with b, the lowest one that fails named first."""
    s = double_integrator()
    X = es.sample_domain(*s.domain)
    chain = (x1, 1 / (x1 - X[0, 7]))  # a stand-in for L_f h, infinite at the 8th sample's x1
    with pytest.raises(es.LinearizationError, match=r"^output y1: xi entry L_f\^1 h is not finite \(-?inf\) at "):
        lie._check_chain_finite(s, [chain], ca.vertcat(1 / (x1 - X[0, 7])), X)


# ------------------------------------------------------------------------------------------------ 3. scale
@pytest.mark.parametrize("lo, hi", [(-1e300, 1e300), (1e308, 1.7e308), (-1.7976931348623157e308, -1e308)])
def test_samples_of_a_box_near_the_largest_floats_are_finite_and_inside(lo, hi):
    X = es.sample_domain([lo, -1], [hi, 1])
    assert np.all(np.isfinite(X))
    assert X[0].min() == lo and X[0].max() == hi  # the corners, exactly
    assert X.shape[1] == es.sample_domain([-1, -1], [1, 1]).shape[1]


def test_a_design_on_a_box_of_1e300_is_decided_inside_the_box():
    lin = es.linearize(double_integrator(f2=-x1, domain=([-1e300, -1e300], [1e300, 1e300])))
    assert lin.relative_degree == (2,)
    assert all(abs(v) <= 1e300 for v in lin.checks.worst_condition_point)


def test_a_box_1e_20_wide_is_sampled_like_the_unit_box():
    X, U = es.sample_domain([-1e-20, -1e-20], [1e-20, 1e-20]), es.sample_domain([-1, -1], [1, 1])
    assert X.shape == U.shape
    np.testing.assert_allclose(X, 1e-20 * U, rtol=1e-14, atol=1e-35)


def test_a_vanishing_decoupling_term_on_a_box_1e_20_wide_is_found():
    """L_g L_f h = x1 vanishes at x1 = 0 (today's rounding collapsed the box to one sample and accepted it)."""
    with pytest.raises(es.LinearizationError, match=r"L_g L_f h vanishes at x=\[0, 0\] but not everywhere"):
        es.linearize(double_integrator(g2=x1, domain=([-1e-20, -1e-20], [1e-20, 1e-20])))
    assert es.linearize(double_integrator(domain=([-1e-20, -1e-20], [1e-20, 1e-20]))).relative_degree == (2,)


def test_a_box_narrower_than_the_float_resolution_is_refused():
    with pytest.raises(es.LinearizationError, match=r"^domain of state 1: \[1\.0, 1\.0000000000000004\] is narrower than "
                                                    r"the float resolution at its magnitude \(2 units in the last place"):
        es.linearize(double_integrator(domain=([1, -1], [1 + 4.5e-16, 1])))
    # 16 units in the last place are enough
    assert es.sample_domain([1], [1 + 16 * 2.220446049250313e-16]).shape[1] > 3


@pytest.mark.parametrize("c", [1e-10, 1.0, 1e10])
def test_a_small_or_large_input_gain_is_not_zero(c):
    """g = [0, c]: L_g L_f h = c everywhere, A = c (today's absolute 1e-9 refused c = 1e-10)."""
    lin = es.linearize(double_integrator(g2=c))
    assert lin.relative_degree == (2,)
    assert float(lin.A([0.2, 0.1])) == c


def test_scaling_the_output_changes_no_decision():
    for k in (1e-12, 1.0, 1e12):
        lin = es.linearize(double_integrator(h=k * x1, g2=2 + ca.cos(x1)))
        assert lin.relative_degree == (2,)
        assert lin.checks.worst_condition == 1.0


def test_round_off_of_a_cancellation_in_g_is_still_zero():
    """sin(2 a) - 2 sin a cos a is 0 but evaluates to about 1e-16 (not simplified away by CasADi)."""
    a = x1 * x2
    zero = ca.sin(2 * a) - 2 * ca.sin(a) * ca.cos(a)
    lin = es.linearize(double_integrator(g=ca.vertcat(zero, 1)))
    assert lin.relative_degree == (2,)
    assert re.match(r"y1: L_g h == 0 \(numerical: \|L_g h\| <= \S+ \|grad h\| \|g\| at 5097 samples",
                    lin.checks.zero_tests[0][0])


def test_zero_tol_is_the_cosine_between_the_gradient_and_g():
    """g = [1e-10, 1], h = x1: |L_g h| / (|grad h| |g|) = 1e-10; zero for zero_tol 1e-9, not for 1e-11."""
    s = double_integrator(g=ca.vertcat(1e-10, 1))
    assert es.linearize(s).relative_degree == (2,)
    lin = es.linearize(s, allow_internal_dynamics=True, options=es.LinearizationOptions(zero_tol=1e-11))
    assert lin.relative_degree == (1,) and float(lin.A([0, 0])) == 1e-10


def test_a_chain_that_is_round_off_is_refused():
    """f1 = x2 z with z = sin(2 a) - 2 sin a cos a ~ 1e-16: L_f h is round-off, the input never reaches y."""
    a = x1 * x2
    z = ca.sin(2 * a) - 2 * ca.sin(a) * ca.cos(a)
    s = es.System(name="noise", x=X2, f=ca.vertcat(x2 * z, x1), g=ca.vertcat(0, 1), h=x1, domain=([-1, -1], [1, 1]))
    with pytest.raises(es.LinearizationError, match=r"^output y1: no relative degree: L_f h is zero to round-off on the "
                                                    r"domain \(\|L_f h\| <= .* \|grad h\| \|f\| at every sample\)"):
        es.linearize(s)


@pytest.mark.parametrize("c", [1e-150, 1.0, 1e150])
def test_rank_tol_is_relative(c):
    """A = c [[1, x1], [x1, 1]] on |x1| <= 0.7: worst condition number (1 + 0.7) / (1 - 0.7) whatever c."""
    x = ca.SX.sym("x", 2)
    g = c * ca.vertcat(ca.horzcat(1, x[0]), ca.horzcat(x[0], 1))
    s = es.System(name="rk", x=x, f=ca.SX.zeros(2, 1), g=g, h=x, domain=([-0.7, -1], [0.7, 1]))
    assert es.linearize(s).checks.worst_condition == pytest.approx(1.7 / 0.3, rel=1e-6)


def test_the_hadamard_gradient_matches_finite_differences():
    x = ca.SX.sym("x", 3)
    A = ca.vertcat(ca.horzcat(1 + x[0] ** 2, ca.sin(x[1]), x[2]), ca.horzcat(x[0] * x[1], 2 + ca.cos(x[2]), 0.5))
    ratio = lie._hadamard(A, x)
    z = np.array([0.3, -0.4, 0.7])
    r, grad = ratio(z)
    Av = np.array(ca.Function("A", [x], [A])(z))
    assert r == pytest.approx(np.linalg.det(Av @ Av.T) / np.prod(np.sum(Av ** 2, axis=1)), rel=1e-12)
    fd = [(ratio(z + e)[0] - ratio(z - e)[0]) / 2e-6 for e in 1e-6 * np.eye(3)]
    np.testing.assert_allclose(grad, fd, rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("rule, lo, hi, kink", [
    ("_FLOOR", 0.2, 0.8, None), ("_FLOOR", 0.2, 1.0, 1.0), ("_FLOOR", 0.0, 0.5, None),
    ("_CEIL", 0.0, 0.5, 0.0), ("_CEIL", 0.5, 1.0, None), ("_TRUNC", -0.5, 0.5, None), ("_TRUNC", 0.5, 1.5, 1.0),
    ("_TRUNC", -1.5, -0.5, -1.0), ("_ROUND", 0.1, 0.4, None), ("_ROUND", 0.1, 0.6, 0.5),
    ("_LT", 0.0, 1.0, None), ("_LE", 0.0, 1.0, 0.0), ("_LT", -1.0, 0.0, 0.0), ("_EQ", 0.0, 0.0, None),
])
def test_kink_rules_by_hand(rule, lo, hi, kink):
    """floor is constant on [0, 1), ceil on (0, 1], trunc (fmod) steps at nonzero integers, rint at half-integers."""
    assert smoothness._reached(getattr(smoothness, rule), lo, hi, 0.0) == kink


def test_ties_are_ordered_by_sample_and_rounding_flips_do_not_reorder():
    assert list(lie.stable_order(np.array([1.0 + 1e-15, 1.0, 0.5, np.inf]))) == [2, 0, 1, 3]


# ------------------------------------------------------------------------------------------------ 4. options
@pytest.mark.parametrize("field, value, what", [
    ("zero_tol", float("nan"), r"zero_tol must be a number in \[0, 1\) \(a relative tolerance\), got nan"),
    ("rank_tol", float("inf"), r"rank_tol must be a number in \[0, 1\).*got inf"),
    ("zero_tol", -1e-9, r"zero_tol must be a number in \[0, 1\)"),
    ("zero_tol", 1.0, r"zero_tol must be a number in \[0, 1\)"),
    ("rank_tol", "1e-9", r"rank_tol must be a number.*got '1e-9'"),
    ("zero_tol", True, r"zero_tol must be a number.*got True"),
    ("random_points", -1, r"random_points must be an int from 0 to 1000000, got -1"),
    ("grid_points", 10.5, r"grid_points must be an int.*got 10\.5"),
    ("max_corners", 10 ** 9, r"max_corners must be an int from 0 to 1000000"),
    ("seed", -3, r"seed must be an int >= 0, got -3"),
    ("random_points", False, r"random_points must be an int.*got False"),
    ("refine", 1, r"refine must be True or False, got 1"),
])
def test_options_are_checked_when_built(field, value, what):
    with pytest.raises(es.DesignError, match=r"^LinearizationOptions\." + what):
        es.LinearizationOptions(**{field: value})


def test_options_are_normalized_and_recorded():
    o = es.LinearizationOptions(zero_tol=1e-8, random_points=np.int64(5), refine=np.bool_(False))
    assert o.to_dict() == {"zero_tol": 1e-8, "rank_tol": 1e-9, "random_points": 5, "grid_points": 4096,
                           "max_corners": 1024, "seed": 0, "refine": False}
    assert type(o.random_points) is int and type(o.refine) is bool
    with pytest.raises(es.DesignError, match=r"linearization options must be an es\.LinearizationOptions, got dict"):
        es.linearize(double_integrator(), options={"zero_tol": 1e-9})


def test_nan_options_in_a_model_file_are_one_error_line(tmp_path, capsys):
    from esiac_cli.main import main

    path = tmp_path / "m.py"
    path.write_text("import casadi as ca\nimport esiac_sym as es\nx = ca.SX.sym('x', 2)\n"
                    "system = es.System(name='m', x=x, f=ca.vertcat(x[1], 0), g=ca.vertcat(0, 1), h=x[0], "
                    "domain=([-1, -1], [1, 1]))\n"
                    "design = es.Design(linearization=es.LinearizationOptions(zero_tol=float('nan')))\n",
                    encoding="utf-8")
    assert main([str(path), "--no-write"]) == 1
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "LinearizationOptions.zero_tol must be a number in [0, 1)" in lines[0]
    assert "internal error" not in lines[0]


# ------------------------------------------------------------------------------------------------- 5. size
@pytest.mark.parametrize("key", sorted(HAND))
def test_decisions_and_results_do_not_depend_on_simplification(key, monkeypatch):
    system, A, b, xi = HAND[key]()
    ref = es.linearize(system)
    monkeypatch.setattr(lie, "SIMPLIFY_MAX_INSTRUCTIONS", 0)
    bare = es.linearize(system)
    assert bare.relative_degree == ref.relative_degree
    assert bare.checks.notes and bare.checks.notes[0].startswith("CasADi simplification skipped for ")
    assert bare.checks.to_dict()["notes"] == list(bare.checks.notes)
    for v in random_points(system, 20, seed=2):
        np.testing.assert_allclose(np.array(bare.A(v)), A(v), rtol=1e-12, atol=1e-13)
        np.testing.assert_allclose(np.array(bare.b(v)).ravel(), b(v), rtol=1e-11, atol=1e-12)
        np.testing.assert_allclose(np.array(bare.xi(v)).ravel(), xi(v), rtol=1e-12, atol=1e-13)


def test_the_simplification_budget_is_shared_by_the_whole_linearization(monkeypatch):
    system = HAND["flexible_joint"]()[0]
    monkeypatch.setattr(lie, "SIMPLIFY_BUDGET", 1.0)
    lin = es.linearize(system)
    assert lin.relative_degree == (4,) and "CasADi simplification skipped" in lin.checks.notes[0]
    res = es.design(system, es.Design(uncertainty=None, mes=None))
    assert "  note: CasADi simplification skipped for " in res.summary()


def test_progress_is_logged_per_output_and_lie_derivative(caplog):
    with caplog.at_level(logging.INFO, logger="esiac_sym.synthesis.lie"):
        es.linearize(HAND["mimo_mixed"]()[0])
    text = caplog.text
    assert "linearize mimo: n = 3, m = 2, p = 2; " in text
    assert "output y1: L_g h == 0 (symbolic)" in text and "output y1: L_g L_f h (" in text
    assert "output y2: L_g h (" in text and "decoupling matrix A (2 x 2) at " in text


def test_a_generic_coupled_chain_of_30_states_is_linearized():
    """30 states, 10 outputs of relative degree 3 each, couplings that keep it so: A = diag(2 + cos x_3i) + E."""
    rng = np.random.default_rng(0)
    m = 10
    x = ca.SX.sym("x", 3 * m)
    f, g = [], ca.SX(3 * m, m)
    for i in range(m):
        j, k = (int(v) for v in rng.integers(0, m, 2))
        f += [x[3 * i + 1] + 0.1 * ca.sin(x[3 * j]) * x[3 * j + 1], x[3 * i + 2] + 0.1 * ca.cos(x[3 * k + 2]),
              -x[3 * i] + 0.2 * ca.tanh(x[3 * j + 2])]
        g[3 * i + 2, i] = 2 + ca.cos(x[3 * i])
        g[3 * i + 2, (i + 1) % m] = 0.1 * ca.sin(x[3 * k + 1])
    s = es.System(name="chain30", x=x, f=ca.vertcat(*f), g=g, h=ca.vertcat(*[x[3 * i] for i in range(m)]),
                  domain=([-1] * 3 * m, [1] * 3 * m))
    lin = es.linearize(s, options=es.LinearizationOptions(random_points=200, max_corners=64))
    assert lin.relative_degree == (3,) * m
    v = random_points(s, 1, seed=5)[0]
    A = np.array(lin.A(v))
    assert np.all(np.diag(A) >= 1) and lin.checks.worst_condition < 2
