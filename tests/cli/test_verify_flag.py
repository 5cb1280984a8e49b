"""`esiac-design --verify` end to end (short runs), in a subprocess."""

import json
import os
import subprocess
import sys

import pytest

BIN = os.path.join(os.path.dirname(sys.executable), "esiac-design")
CMD = [BIN] if os.path.exists(BIN) else [sys.executable, "-m", "esiac_cli.main"]
ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def run(*args, cwd):
    return subprocess.run(CMD + list(args), capture_output=True, text=True, cwd=cwd, timeout=600)


@pytest.mark.slow
def test_verify_writes_report_and_prints_tables(tmp_path):
    model = os.path.join(ROOT, "examples", "manipulator_time_varying.py")
    r = run(model, "--verify", "--iterations", "3", cwd=tmp_path)
    # 3 iterations cannot satisfy the examples' 10-iteration cost-decrease criteria: FAILED, exit 3
    assert r.returncode == 3, r.stderr
    assert "verification of manipulator_time_varying: FAILED" in r.stdout
    assert "paper claims vs. measured" in r.stdout
    rep = tmp_path / "reports" / "manipulator_time_varying"
    assert (rep / "report.md").exists() and (rep / "paper_cost.png").exists()
    record = json.loads((rep / "report.json").read_text())
    import esiac_sym as es

    declared = es.load_model_file(model).design.scenarios
    assert [s["scenario"]["name"] for s in record["scenarios"]] == [s.name for s in declared]
    assert (tmp_path / "generated" / "manipulator_time_varying" / "manifest.json").exists()


MODEL = """import casadi as ca
import esiac_sym as es
x = ca.SX.sym('x', 2)
system = es.System(name='dint', x=x, f=ca.vertcat(x[1], 0), g=ca.vertcat(0, 1), h=x[0], domain=([-2, -2], [2, 2]))
t = ca.SX.sym('t')
design = es.Design(reference=es.Reference.symbolic(t, ca.sin(t)), gains=es.ExplicitGains([[1, 2]]),
                   mes=es.DiscreteMESGen(alpha=[0.01], kappa=[0.01], omega=[9.9], t_f=2.0),
                   scenarios=[es.Scenario('strict', delta=(0.5,), x0=(1.0, 0.0), iterations=3,
                                          criteria=[{criteria}])]{extra})
"""


@pytest.mark.slow
def test_passed_scenario_exits_0(tmp_path):
    (tmp_path / "m.py").write_text(MODEL.format(extra="", criteria="es.ISSMargin()"))
    r = run("m.py", "--verify", cwd=tmp_path)
    assert r.returncode == 0, (r.stdout, r.stderr)
    assert "verification of dint: PASSED" in r.stdout


@pytest.mark.slow
def test_failed_scenario_exits_3(tmp_path):
    (tmp_path / "m.py").write_text(MODEL.format(extra="", criteria="es.CostBelow(1e-12, within=3)"))
    r = run("m.py", "--verify", "--no-sil", cwd=tmp_path)
    assert r.returncode == 3, (r.stdout, r.stderr)
    assert "verification of dint: FAILED" in r.stdout
    assert "verification FAILED" in r.stderr


def test_verify_needs_scenarios(tmp_path):
    (tmp_path / "m.py").write_text(MODEL.format(extra="", criteria="es.ISSMargin()")
                                   .replace("scenarios=[", "scenarios=[] and ["))
    r = run("m.py", "--verify", cwd=tmp_path)
    assert r.returncode == 1 and "declares no scenarios" in r.stderr


def test_usage_errors(tmp_path):
    model = os.path.join(ROOT, "examples", "manipulator_time_varying.py")
    assert run(model, model, "--out", "x", cwd=tmp_path).returncode == 2
    assert run(model, "--verify", "--iterations", "0", cwd=tmp_path).returncode == 2
    assert run(model, "--verify", "--no-write", cwd=tmp_path).returncode == 2
