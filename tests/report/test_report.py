"""The report stage: text written for the design at hand, every signal plotted with units, reproducible files.

Three small designs, each verified once (3 iterations, no probes, no SIL):

* a pendulum with Case 1 (no switching term), written twice for byte identity, and its nominal twin
  (nothing estimated);
* a two-output plant with units (one output and one input without a unit) and an actuator limit, the
  state-dependent law with the exact sign, and a boundary-layer variant;
* a three-link arm (3 outputs, 3 inputs), figures built but not written, for clipping.

Facts are compared with quantities computed here from the simulated states (``h(x)``, the reference
expression, the controller function), not with the metrics the report itself reads.
"""

import json
import math
import os
import re

import casadi as ca
import numpy as np
import pytest

import esiac_sym as es
from esiac_sym.report.figures import scenario_figures
from esiac_sym.report.tables import summary_table

LIMIT_F = 0.2  # N, the actuator limit of input F of the two-output plant


def _pendulum():
    x = ca.SX.sym("x", 2)
    return es.System(name="pend", x=x, f=ca.vertcat(x[1], -9.8 * ca.sin(x[0])), g=ca.vertcat(0, 1), h=x[0],
                     domain=([-1.5, -5], [1.5, 5]))


@pytest.fixture(scope="module")
def t():
    return ca.SX.sym("t")


@pytest.fixture(scope="module")
def pend(tmp_path_factory, t):
    """Case 1 pendulum, verified and written twice (two folders)."""
    d = es.Design(reference=es.Reference.symbolic(t, ca.sin(t)), gains=es.PoleGains([[-2, -2]]), uncertainty=es.Case1(),
                  mes=es.DiscreteMESGen(alpha=[0.01], kappa=[0.01], omega=[9.9], t_f=4.0),
                  cost=es.QuadraticCost(weights=(1.0, 1.0)), scenarios=[es.Scenario("s", delta=[0.5], iterations=3)])
    res = es.design(_pendulum(), d)
    base = tmp_path_factory.mktemp("pend")
    runs = [es.verify_design(res, out_dir=str(base / f"r{i}"), sil=None, iterations=3, probes=False) for i in range(2)]
    return res, runs


@pytest.fixture(scope="module")
def nominal(t):
    d = es.Design(reference=es.Reference.symbolic(t, ca.sin(t)), gains=es.PoleGains([[-2, -2]]), uncertainty=None,
                  mes=None, scenarios=[es.Scenario("nom", x0=(0.3, 0.0), iterations=3)])
    return es.verify_design(es.design(_pendulum(), d), write=False, sil=None, iterations=3, probes=False)


@pytest.fixture(scope="module")
def two(tmp_path_factory, t):
    """Two outputs p [m] and s (no unit); input F [N] limited to +-LIMIT_F, input G without unit or limit."""
    y = ca.SX.sym("y", 4)
    system = es.System(name="plant2", x=y, f=ca.vertcat(y[2], y[3], -ca.sin(y[0]), -0.5 * y[3]),
                       g=ca.DM([[0, 0], [0, 0], [1, 0], [0, 1]]), h=ca.vertcat(y[0], y[1]), domain=([-2] * 4, [2] * 4),
                       state_names=["p", "s", "v", "w"], input_names=["F", "G"], output_names=["p", "s"],
                       state_units=["m", "", "m/s", "1/s"], input_units=["N", ""], output_units=["m", ""],
                       input_limits=((-LIMIT_F, -np.inf), (LIMIT_F, np.inf)))
    d = es.Design(reference=es.Reference.symbolic(t, ca.vertcat(0.5 * ca.sin(t), 0.5 * ca.cos(t))),
                  gains=es.PoleGains([[-2, -2], [-2, -2]]),
                  uncertainty=es.StateDependent(L=ca.vertcat(1 + 0.1 * y[0] ** 2, 1), structure="diagonal"),
                  switching=es.Sign(), mes=es.DiscreteMES(a=[0.05, 0.04], omega=[7.4, 7.5], t_f=4.0),
                  cost=es.QuadraticCost(weights=(1.0, 1.0)),
                  scenarios=[es.Scenario("sign", delta=[0.3, -0.2], iterations=3),
                             es.Scenario("bl", kind="improvement", delta=[0.3, -0.2], iterations=3,
                                         variant={"switching": es.BoundaryLayer(0.01)}),
                             es.Scenario("rk4", kind="sensitivity", delta=[0.3, -0.2], iterations=2,
                                         integrator=es.IntegratorSpec(method="rk4"))])
    res = es.design(system, d)
    out = str(tmp_path_factory.mktemp("two") / "rep")
    vr = es.verify_design(res, out_dir=out, sil=None, iterations=3, probes=False)
    return res, vr


@pytest.fixture(scope="module")
def arm3(t):
    arm = es.library.planar_manipulator(3, q_max=1.5, dq_max=5.0)
    qd = 0.5 * ca.sin(t)
    d = es.Design(reference=es.Reference.symbolic(t, ca.vertcat(qd, qd, qd)), gains=es.PoleGains([[-2, -2]] * 3),
                  uncertainty=es.Case1(), mes=es.DiscreteMESGen(alpha=[0.01] * 3, kappa=[0.01] * 3,
                                                                omega=[9.9, 9.8, 9.7], t_f=2.0),
                  scenarios=[es.Scenario("arm", delta=[0.5, 0.2, -0.3], iterations=2)])
    return es.verify_design(es.design(arm.system, d), write=False, sil=None, iterations=2, probes=False)


def _md(vr):
    with open(os.path.join(vr.out_dir, "report.md"), encoding="utf-8") as fh:
        return fh.read()


def _section(md, title):
    start = md.index(f"## {title}")
    end = md.find("\n## ", start + 3)
    return md[start:end if end > 0 else None]


def _bullet(section, name):
    """The Integration bullet that names scenario ``name``."""
    hits = [ln for ln in section.splitlines() if ln.startswith("- ") and f"`{name}`" in ln.split(":")[0]]
    assert len(hits) == 1, section
    return hits[0]


def _labels(fig):
    return [ax.get_ylabel() for ax in fig.axes if ax.get_visible()]


def _axis(fig, ylabel):
    hits = [ax for ax in fig.axes if ax.get_ylabel() == ylabel]
    assert len(hits) == 1, (ylabel, _labels(fig))
    return hits[0]


def _has_line(ax, y, atol=1e-9):
    return any(len(ln.get_ydata()) == len(y) and np.allclose(ln.get_ydata(), y, atol=atol) for ln in ax.get_lines())


# -- text written for the design at hand ----------------------------------------------------------------------
@pytest.mark.slow
def test_case1_report_names_its_law_and_no_switching_term(pend):
    res, runs = pend
    assert res.controller.case == "case1"
    md = _md(runs[0])
    integ = _section(md, "Integration")
    assert "eq. case1" in integ and "no switching term" in integ
    assert "case2" not in md and "L = G" not in md and "|G|^2" not in md and "sign(w)" not in md
    assert "switching term: none" in _section(md, "Design")
    method = runs[0].scenarios[0].simulation.integrator.method
    assert method == "cvodes" and "CVODES" in _bullet(integ, "s") and "RK4" not in integ
    record = json.loads(open(os.path.join(runs[0].out_dir, "report.json")).read())
    assert record["design"]["robust"]["switching"] is None  # not the unused default Sign()


@pytest.mark.slow
def test_switched_laws_name_the_sign_or_the_boundary_layer(two):
    res, vr = two
    md = _md(vr)
    integ = _section(md, "Integration")
    sign, bl, rk4 = vr.scenarios
    assert sign.simulation.integrator.method == "implicit_sign" and bl.simulation.integrator.method == "cvodes"
    line = _bullet(integ, "sign")
    rho = sign.simulation.integrator.rho
    assert "exact sign(w)" in line and "set-valued" in line and "Filippov" in line and "eq. case2" in line
    opts = dict(sign.simulation.integrator.options)
    assert f"rho = {rho:.4g} 1/s" in line and f"order {opts['order']}" in line
    assert f"{opts['steps_per_cycle']} macro-steps per cycle" in line
    line = _bullet(integ, "rk4")  # set in the scenario: the explicit fixed step below the stability limit
    rho = rk4.simulation.integrator.rho
    assert "exact sign(w)" in line and "fixed-step RK4" in line and "set in the scenario" in line
    assert f"rho = {rho:.4g} 1/s" in line and f"2.785 / rho = {2.785 / rho:.4g} s" in line
    line = _bullet(integ, "bl")
    assert "tanh(w / 0.01)" in line and "CVODES" in line and "rho" not in line and "sign(w) of" not in line
    assert "switching term: the exact sign(w)" in _section(md, "Design")
    variant = _section(md, "Scenario `bl`")
    assert "boundary layer tanh(w / eps), eps = 0.01" in variant


# -- figures --------------------------------------------------------------------------------------------------
def test_figures_plot_every_output_and_input_with_units(two):
    res, vr = two
    rep = vr.scenarios[0]
    figs = dict(scenario_figures(rep))
    md = _md(vr)
    for name in figs:
        assert os.path.exists(os.path.join(vr.out_dir, name)) and f"]({name})" in md
    for name in ("sign_tracking.png", "sign_inputs.png", "sign_estimates.png", "sign_cost.png", "sign_iss.png"):
        assert name in figs
    sim = rep.simulation
    N = sim.iterations
    tau, X = sim.tau, sim.X
    track = figs["sign_tracking.png"]
    # outputs y = h(x) = (x0, x1) and the reference (0.5 sin, 0.5 cos), from the states, not the metrics
    yd = np.vstack([0.5 * np.sin(tau), 0.5 * np.cos(tau)])
    for i, (lab, err) in enumerate((("p [m]", "p - p_d [m]"), ("s", "s - s_d"))):
        assert _has_line(_axis(track, lab), X[N - 1, i], atol=1e-12)
        assert _has_line(_axis(track, lab), X[0, i], atol=1e-12)
        assert _has_line(_axis(track, lab), yd[i], atol=1e-12)
        assert _has_line(_axis(track, err), X[N - 1, i] - yd[i], atol=1e-12)
    assert track.axes[-1].get_xlabel() == "time in the cycle tau [s]"
    # inputs: u from the controller at the simulated states; limits only on F
    inputs = figs["sign_inputs.png"]
    ref = np.array(res.reference.generator.map(tau.size)(tau[None, :]))
    u = np.array(res.controller.controller.map(tau.size)(X[N - 1], ref, np.tile(sim.delta_hat[N - 1][:, None],
                                                                                (1, tau.size))))
    for j, lab in enumerate(("F [N]", "G")):
        assert _has_line(_axis(inputs, lab), u[j], atol=1e-9)

    def flat(ax):  # the horizontal lines of an axes
        return sorted(ln.get_ydata()[0] for ln in ax.get_lines() if np.ptp(ln.get_ydata()) == 0)

    assert flat(_axis(inputs, "F [N]")) == [-LIMIT_F, LIMIT_F] and flat(_axis(inputs, "G")) == []
    assert set(_labels(figs["sign_estimates.png"])) == {"Delta_1 (p)", "Delta_2 (s)"}
    for fig in figs.values():
        texts = _labels(fig) + [ax.get_xlabel() for ax in fig.axes]
        assert not any("[]" in s for s in texts), texts


def test_case1_estimates_carry_the_unit_of_the_output_derivative(pend):
    res, runs = pend
    figs = dict(scenario_figures(runs[0].scenarios[0]))
    assert _labels(figs["s_estimates.png"]) == ["Delta_1 (y1) [1/s^2]"]  # y1 has no unit, r = 2
    assert _labels(figs["s_tracking.png"]) == ["y1", "y1 - y1_d"]


def test_actuator_limit_exceedance_is_counted(two):
    res, vr = two
    rep = vr.scenarios[0]
    sim, tau = rep.simulation, rep.simulation.tau
    ref = np.array(res.reference.generator.map(tau.size)(tau[None, :]))
    F = res.controller.controller.map(tau.size)
    u = np.stack([np.array(F(sim.X[k], ref, np.tile(sim.delta_hat[k][:, None], (1, tau.size))))
                  for k in range(sim.iterations)])
    frac = float(np.mean(np.abs(u[:, 0]) > LIMIT_F))
    assert 0 < frac < 1  # the plant is set up so that F crosses its limit part of the time
    record = json.loads(open(os.path.join(vr.out_dir, "report.json")).read())
    got = record["scenarios"][0]["input_limits_exceeded"]
    assert [g["input"] for g in got] == ["F"] and math.isclose(got[0]["fraction_of_samples"], frac, rel_tol=1e-5)
    assert f"F outside [-0.2, 0.2] N at {100 * frac:.4g} % of the samples" in _md(vr)


@pytest.mark.slow
def test_three_outputs_are_all_plotted_and_nothing_is_clipped(arm3, two):
    rep = arm3.scenarios[0]
    figs = dict(scenario_figures(rep))
    assert {"q1 [rad]", "q2 [rad]", "q3 [rad]", "q3 - q3_d [rad]"} <= set(_labels(figs["arm_tracking.png"]))
    assert _labels(figs["arm_inputs.png"]) == ["tau1 [N m]", "tau2 [N m]", "tau3 [N m]"]
    assert _labels(figs["arm_derivatives.png"]) == ["q1' [rad/s]", "q2' [rad/s]", "q3' [rad/s]"]
    figs.update(scenario_figures(two[1].scenarios[1]))  # the boundary layer's long ISS bound in the title
    for name, fig in figs.items():
        fig.canvas.draw()
        r = fig.canvas.get_renderer()
        box = fig.bbox
        # what is drawn of each axes (tick labels, axis labels, title) and the figure title, inside the canvas
        parts = [ax.get_tightbbox(r) for ax in fig.axes if ax.get_visible()]
        parts += [fig._suptitle.get_window_extent(r)] if fig._suptitle is not None else []
        assert len(parts) >= 2
        for e in parts:
            assert e.x0 >= box.x0 - 0.5 and e.y0 >= box.y0 - 0.5 and e.x1 <= box.x1 + 0.5 and e.y1 <= box.y1 + 0.5, \
                (name, e, box)


# -- summary --------------------------------------------------------------------------------------------------
def _summary_row(vr, name):
    rows = [ln for ln in summary_table(vr).splitlines() if ln.startswith(name + " ")]
    assert len(rows) == 1
    return rows[0]


def test_summary_shows_the_change_of_J_and_of_the_estimate_error(pend, nominal):
    res, runs = pend
    rep = runs[0].scenarios[0]
    J = rep.simulation.J
    dJ = 100 * (np.mean(J[-10:]) - J[0]) / J[0]
    err = np.abs(rep.simulation.delta_hat[:, 0] - 0.5)  # the true Delta is the constant 0.5
    de = 100 * (err[-1] - err[0]) / err[0]
    row = _summary_row(runs[0], "s")
    assert f"{dJ:+.4g} %" in row and f"{de:+.4g} %" in row
    assert row in _md(runs[0])
    row = _summary_row(nominal, "nom")
    J = nominal.scenarios[0].simulation.J  # no learning: every cycle is the same up to round-off
    assert J[0] > 0.01 and np.max(np.abs(J - J[0])) <= 1e-13 * J[0]
    cells = row.split()  # so no change of J is reported, and nothing is estimated
    assert cells[2] == "3/3" and cells[6:9] == ["<", "1e-10", "%"] and cells[9:11] == ["n/a", "n/a"], row


# -- reproducible files ---------------------------------------------------------------------------------------
def _floats(v, path=""):
    if isinstance(v, dict):
        for k, x in v.items():
            yield from _floats(x, f"{path}/{k}")
    elif isinstance(v, list):
        for i, x in enumerate(v):
            yield from _floats(x, f"{path}[{i}]")
    elif isinstance(v, float):
        yield path, v


def test_report_json_floats_are_rounded_and_roundoff_is_marked(pend, two):
    for vr in (pend[1][0], two[1]):
        text = open(os.path.join(vr.out_dir, "report.json")).read()
        rec = json.loads(text)
        bad = [(p, v) for p, v in _floats(rec) if math.isfinite(v) and v != 0 and float(f"{v:.5e}") != v]
        assert not bad, bad[:5]
        for s in rec["scenarios"]:
            c = s["iss"]["vdot_general_vs_chain_rule_max_rel_difference"]
            assert c == "< 1e-12" or float(f"{c:.1e}") == c
        assert rec["design"]["lyapunov"]["residual_max_abs"] == "< 1e-12"
        assert not re.search(r'"(wall_s|run_s|build_s)"', text)
        md = _md(vr)
        digits = {tok: len(tok.split("e")[0].replace(".", "").lstrip("0"))
                  for tok in re.findall(r"(?<![\w.])\d+\.\d+(?:e[-+]?\d+)?", md)}
        assert digits and max(digits.values()) <= 4, {k: v for k, v in digits.items() if v > 4}
        assert "{'" not in md and md.count("significant digits") == 1
        table = []  # every markdown table keeps its column count (a "|" in a cell is escaped)
        for ln in md.splitlines() + [""]:
            if ln.startswith("|"):
                table.append(len(re.split(r"(?<!\\)\|", ln)))
            elif table:
                assert len(set(table)) == 1, table
                table = []


def test_the_same_run_twice_gives_byte_identical_files(pend):
    a, b = (r.out_dir for r in pend[1])
    names = sorted(os.listdir(a))
    assert names == sorted(os.listdir(b)) and sum(n.endswith(".png") for n in names) >= 5
    for name in names:
        if name == "timing.json":
            continue
        with open(os.path.join(a, name), "rb") as fa, open(os.path.join(b, name), "rb") as fb:
            assert fa.read() == fb.read(), f"{name} differs between two runs"
