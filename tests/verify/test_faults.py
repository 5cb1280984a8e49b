"""Simulation faults end one scenario, reported, never the verification (issue 6).

An integrator failure (CVODES "too much work"), a diverging state, a NaN in the state and a
non-finite cost J each end their scenario as failed, with the iteration and the time (start of the
sample interval) where it happened and a hint; the other scenarios of the same design still run and
report; wall time and steps are bounded. The faults are placed by the scenario's true uncertainty
``delta_f`` switching on at a known global time t = k t_f + tau, so the expected iteration and time
are known exactly.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import subprocess
import sys

import casadi as ca
import numpy as np
import pytest

import esiac_sym as es
from esiac_sym.artifacts import dumps_json
from esiac_sym.report.markdown import report_markdown
from esiac_sym.report.record import report_record
from esiac_sym.report.tables import summary_table
from esiac_sym.verify.scenario import IntegratorSpec, Scenario
from esiac_sym.verify.simulate import Simulator, simulate
from esiac_sym.workflow.stages import verify_design
from esiac_sym.verify.verification import compute_metrics

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
BIN = os.path.join(os.path.dirname(sys.executable), "esiac-design")
CMD = [BIN] if os.path.exists(BIN) else [sys.executable, "-m", "esiac_cli.main"]
T_F = 4.0  # the example's cycle
FAST = IntegratorSpec(method="rk4", step=0.01, jit=False, samples=101)  # samples every 0.04 s
ZERO = ca.vertcat(0, 0, 0, 0)


def after(t_on, value):
    """``delta_f`` that is 0 before global time ``t_on`` and ``value(x, t)`` after."""
    return lambda x, t: ca.if_else(t > t_on, value(x, t), ZERO)


def stiff_scenario(name="stiff", **kw):  # from t = 8 (iteration 2) a 1e4 rad/s forcing: CVODES runs out of steps
    return Scenario(name, delta=(1.0, 1.0), iterations=4,
                    integrator=IntegratorSpec(method="cvodes", max_num_steps=50, samples=101),
                    delta_f=after(2 * T_F, lambda x, t: ca.vertcat(0, 0, 1e3 * ca.sin(1e4 * t), 0)), **kw)


def diverging_scenario(name="diverging", **kw):  # from t = 8 a destabilizing 40 x on the accelerations
    return Scenario(name, delta=(1.0, 1.0), iterations=4, integrator=FAST,
                    delta_f=after(2 * T_F, lambda x, t: ca.vertcat(0, 0, 40 * x[2], 40 * x[3])), **kw)


def nan_scenario(name="nan_state", integrator=FAST, **kw):  # from t = 10 (iteration 2, tau = 2) sqrt(-1)
    return Scenario(name, delta=(1.0, 1.0), iterations=4, integrator=integrator,
                    delta_f=after(2.5 * T_F, lambda x, t: ca.vertcat(0, 0, ca.sqrt(-1 - x[2] ** 2), 0)), **kw)


def good_scenario(name="good", **kw):
    return Scenario(name, **{"delta": (1.0, 1.0), "iterations": 4, "integrator": FAST, **kw})


@pytest.fixture(scope="module")
def tv(designs):
    return designs["time_varying"]  # conftest: examples/manipulator_time_varying.py, designed once per session


@pytest.fixture(scope="module")
def exp_cost(tv):
    """The example with F(z) = exp(2000 |z|^2) - 1: positive definite, overflows for |z| > 0.6."""
    spec = dataclasses.replace(tv.spec, cost=es.CustomCost(lambda z: ca.exp(2000 * ca.sumsqr(z)) - 1, "exp"),
                               scenarios=())
    return es.design(tv.system, spec)


def _check(fault, kind, iteration, time, message, hint):
    assert fault is not None, "the run ended without a fault"
    assert (fault.kind, fault.iteration) == (kind, iteration), fault
    assert fault.time == pytest.approx(time, abs=1e-12), fault
    assert message in fault.message and hint in fault.hint, fault
    text = str(fault)
    assert text.startswith(f"iteration {iteration} at tau = ") and kind in text


def test_integrator_failure_is_reported_with_iteration_and_time(tv):
    run = simulate(tv, stiff_scenario(), progress=False)
    _check(run.fault, "integrator failure", 2, 0.0, "CV_TOO_MUCH_WORK", "stiff or not smooth")
    assert run.iterations == 2 and np.all(np.isfinite(run.J))
    tiny = simulate(tv, good_scenario(integrator=IntegratorSpec(method="cvodes", max_num_steps=3)), progress=False)
    _check(tiny.fault, "integrator failure", 0, 0.0, "CV_TOO_MUCH_WORK", "method='rk4'")
    assert tiny.iterations == 0


def test_divergence_is_reported_with_iteration_and_time(tv):
    run = simulate(tv, diverging_scenario(), progress=False)
    assert run.fault is not None and run.fault.kind == "divergence" and run.fault.iteration == 2, run.fault
    assert 0.0 < run.fault.time < 1.0 and "diverges" in run.fault.hint and "|x| reached" in run.fault.message
    assert run.iterations == 2


@pytest.mark.parametrize("jit", [False, True])
def test_nan_in_the_state_is_a_fault_not_a_repeat_of_the_last_cycle(tv, jit):
    """Regression: CasADi's NaN check made the fixed-step integrator return status 1 without raising, and
    the cycle read the previous cycle's results from the buffer: iterations 2 and 3 reported iteration 1's J."""
    if jit and not (shutil.which("gcc") or shutil.which("cc") or shutil.which("clang")):
        assert not os.environ.get("CI"), "CI needs a C compiler"
        pytest.skip("no C compiler for the JIT")
    run = simulate(tv, nan_scenario(integrator=dataclasses.replace(FAST, jit=jit)), progress=False)
    _check(run.fault, "non-finite state", 2, 2.0, "", "NaN or Inf")
    assert "last good state x = [" in run.fault.message
    # the same loop without the NaN: delta_f = 0 before t = 10
    clean = simulate(tv, good_scenario(iterations=2, delta_f=lambda x, t: ZERO), progress=False)
    assert run.iterations == 2 and np.array_equal(run.J, clean.J)


def test_nan_result_of_a_cycle_is_never_stale(tv):
    sim = Simulator(tv, nan_scenario())
    sim.cycle(1, [0.1, 0.2])  # fills the buffer with a good cycle
    with pytest.raises(es.SimulationError, match="NaN or Inf detected"):
        sim.cycle(2, [0.1, 0.2])


def test_nonfinite_cost_is_reported_with_a_cost_hint(exp_cost):
    run = simulate(exp_cost, Scenario("J", delta=(1.0, 1.0), x0=(0, 0, 0, 0), iterations=3, integrator=FAST),
                   progress=False)
    _check(run.fault, "non-finite cost", 0, 0.0, "", "cost integrand F(z) overflowed")
    assert run.iterations == 0


def test_nonfinite_cost_within_a_cycle_is_located(tv, exp_cost):
    """From the reference, |z| grows under the uncertainty until exp(2000 |z|^2) overflows, at tau* < t_f.

    tau* is computed independently: iteration 0 does not depend on the cost, so the example's own run
    gives z(tau), and tau* is the first sample with 2000 |z|^2 > log(DBL_MAX).
    """
    sc = good_scenario("J", iterations=2)
    run = simulate(exp_cost, sc, progress=False)
    assert run.fault is not None and (run.fault.kind, run.fault.iteration) == ("non-finite cost", 0), run.fault
    assert "cost integrand F(z) overflowed" in run.fault.hint and "J so far" in run.fault.message
    clean = simulate(tv, sc, progress=False)
    m = compute_metrics(tv, clean)
    z = (m.xi - m.xi_ref)[0]
    exponent = 2000 * np.sum(z ** 2, axis=0)
    tau_star = clean.tau[np.argmax(exponent > np.log(np.finfo(float).max))]
    assert 0.5 < tau_star < T_F and abs(run.fault.time - tau_star) <= 2 * (clean.tau[1] - clean.tau[0])


def test_estimator_failure_ends_the_run_with_consistent_arrays(tv, monkeypatch):
    """The MES update after a cycle can fail too (the continuous MES runs CVODES): a fault, not a crash."""
    real = Simulator.mes_next

    def failing(self, k, J, state, dh):
        if k == 1:
            raise RuntimeError('CVode returned "CV_TOO_MUCH_WORK"')
        return real(self, k, J, state, dh)

    monkeypatch.setattr(Simulator, "mes_next", failing)
    run = simulate(tv, good_scenario(), progress=False)
    _check(run.fault, "estimator failure", 1, T_F, "CV_TOO_MUCH_WORK", "MES tuning")
    assert run.iterations == 1 and run.mes_state.shape[0] == 2 and run.delta_hat.shape[0] == 1


def test_wall_time_bounds_a_long_run(tv):
    """max_wall_time stops a run of a million cycles; the bound is checked between cycles."""
    spec = dataclasses.replace(FAST, max_wall_time=0.3)
    run = simulate(tv, good_scenario(iterations=10 ** 6, integrator=spec), progress=False)
    assert run.fault is not None and run.fault.kind == "wall time" and "exceeded 0.3 s" in run.fault.message
    assert 0 < run.iterations == run.fault.iteration < 10 ** 6 and run.fault.time is None
    run_s = dict(run.timing)["run_s"]
    assert 0.3 <= run_s < 0.3 + 60.0  # stopped within a cycle of the bound: no hang


@pytest.mark.parametrize("method", ["cvodes", "rk45"])
def test_adaptive_methods_are_bounded_in_steps(tv, method):
    sim = Simulator(tv, good_scenario(integrator=IntegratorSpec(method=method, max_num_steps=123)))
    assert dict(sim.info.options)["max_num_steps"] == 123


@pytest.mark.slow
def test_faulted_scenarios_do_not_stop_the_others(tv):
    """Five scenarios, three faulting: all five are simulated, checked and written to the report."""
    scen = [good_scenario("good_a"), stiff_scenario(), diverging_scenario(), nan_scenario(), good_scenario("good_b")]
    vr = verify_design(tv, scenarios=scen, write=False, probes=False)  # the CLI test writes, with the probes
    got = {r.name: r for r in vr.scenarios}
    assert list(got) == [s.name for s in scen] and not vr.passed
    expected = {"stiff": ("integrator failure", 2), "diverging": ("divergence", 2),
                "nan_state": ("non-finite state", 2)}
    for name, (kind, k) in expected.items():
        f = got[name].simulation.fault
        assert not got[name].passed and (f.kind, f.iteration) == (kind, k) and f.time is not None and f.hint
    for name in ("good_a", "good_b"):
        assert got[name].simulation.fault is None and got[name].simulation.iterations == 4
        assert all(c.passed is not False for c in got[name].criteria) and got[name].passed
    record = json.loads(dumps_json(report_record(vr)))  # what report.json holds
    rows = {s["scenario"]["name"]: s for s in record["scenarios"]}
    for name, (kind, k) in expected.items():
        assert rows[name]["fault"]["kind"] == kind and rows[name]["fault"]["iteration"] == k
        assert rows[name]["iterations_completed"] == k and rows[name]["passed"] is False
        assert rows[name]["fault"]["hint"] and rows[name]["fault"]["time"] is not None
    assert rows["good_b"]["fault"] is None and rows["good_b"]["iterations_completed"] == 4
    md = report_markdown(vr, {r.name: [] for r in vr.scenarios})  # what report.md holds, without figures
    for name, (kind, k) in expected.items():
        assert f"iteration {k} at tau = " in md and kind in md
    for name in expected:
        assert f"  {name}: fault: iteration 2 at tau = " in summary_table(vr)


DINT = """import casadi as ca
import esiac_sym as es
x = ca.SX.sym('x', 2)
system = es.System(name='dint', x=x, f=ca.vertcat(x[1], 0), g=ca.vertcat(0, 1), h=x[0], domain=([-2, -2], [2, 2]))
t = ca.SX.sym('t')
fast = es.IntegratorSpec(method='rk4', step=0.01)
design = es.Design(reference=es.Reference.symbolic(t, ca.sin(t)), gains=es.ExplicitGains([[1, 2]]),
                   mes=es.DiscreteMESGen(alpha=[0.01], kappa=[0.01], omega=[9.9], t_f=2.0),
                   scenarios=[es.Scenario('steady', delta=(0.5,), iterations=4, integrator=fast),
                              es.Scenario('blowup', delta=(0.5,), iterations=4, integrator=fast,
                                          delta_f=lambda x, t: ca.if_else(t > 4, ca.vertcat(0, 30 * x[1]),
                                                                          ca.vertcat(0, 0)))])
"""


@pytest.mark.slow
def test_cli_verify_exits_3_and_names_the_fault(tmp_path):
    (tmp_path / "dint.py").write_text(DINT)
    r = subprocess.run(CMD + ["dint.py", "--verify"], capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert r.returncode == 3, (r.stdout, r.stderr)
    assert "verification of dint: FAILED" in r.stdout
    assert "  blowup: fault: iteration 2 at tau = " in r.stdout and "divergence" in r.stdout
    rows = [ln.split() for ln in r.stdout.splitlines() if ln.startswith(("steady ", "blowup "))]
    assert {row[0]: (row[2], row[-1]) for row in rows} == {"steady": ("4/4", "pass"), "blowup": ("2/4", "FAIL")}
    assert "verification FAILED" in r.stderr and "Traceback" not in r.stderr
    record = json.loads((tmp_path / "reports" / "dint" / "report.json").read_text())
    faults = {s["scenario"]["name"]: s["fault"] for s in record["scenarios"]}
    assert faults["steady"] is None and faults["blowup"]["kind"] == "divergence"
    assert faults["blowup"]["iteration"] == 2 and 0 <= faults["blowup"]["time"] < 2.0
    assert "**fault**: iteration 2 at tau = " in (tmp_path / "reports" / "dint" / "report.md").read_text()
