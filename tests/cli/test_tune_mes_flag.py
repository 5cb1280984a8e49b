"""``esiac-design --tune-mes``: the diagnosis, the proposal and its closed-loop check, recorded as an alternative."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import pytest

import esiac_sym as es

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def run(*args, cwd):
    return subprocess.run([sys.executable, "-m", "esiac_cli.main", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=600)


@pytest.mark.slow
def test_tune_mes_switches_law_when_not_identifiable_and_records_the_proposal(tmp_path):
    shutil.copy(os.path.join(ROOT, "examples", "manipulator_state_dependent.py"), tmp_path)
    # 40 closed-loop runs (the 8 predictions, 24 refinements, 8 of the search) instead of the default 192: every
    # phase runs, at a fifth of the time
    r = run("manipulator_state_dependent.py", "--tune-mes", "--tune-form", "filtered_es", "--tune-runs", "40",
            cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    out = r.stdout
    assert "not identifiable" in out and "cost assumption fails" in out
    assert "switched to the certainty-equivalence law" in out
    assert "proposal: es.FilteredMES(" in out
    rec = json.loads((tmp_path / "generated" / "manipulator_state_dependent" / "design.json").read_text())
    tun = rec["mes_tuning"]
    assert tun["label"].startswith("tuned by esiac_sym") and tun["spec"]["class"] == "FilteredMES"
    assert tun["analysis_under_the_design_law"]["identifiable"] is False
    assert 8 < len(tun["attempts"]) <= 40  # every closed-loop run tried, within --tune-runs
    assert tun["analysis"]["identifiable"] is True
    # the design itself keeps the paper's MES
    assert rec["mes"]["variant"] == "esa"
    # the proposal's numbers run as a scenario reproduce the simulated errors the tuner recorded
    spec = es.FilteredMES(**{k: v for k, v in tun["spec"].items() if k != "class" and v is not None})
    mf = es.load_model_file(os.path.join(ROOT, "examples", "manipulator_state_dependent.py"))
    res = es.design(mf.system, mf.design)
    import dataclasses

    unc = dataclasses.replace(mf.design.uncertainty, law="certainty_equivalence")
    d = es.design(mf.system, dataclasses.replace(mf.design, scenarios=(), uncertainty=unc, mes=spec))
    sim = es.simulate(d, dataclasses.replace(mf.design.scenarios[0], iterations=10), progress=False)
    import numpy as np

    err = np.linalg.norm(sim.delta_hat - np.array([-1.0, -3.0]), axis=1)
    assert np.allclose(err, tun["simulated_error"][:10], rtol=1e-4)
    assert res.mes.variant == "esa"


def test_tune_options_need_tune_mes(tmp_path):
    shutil.copy(os.path.join(ROOT, "examples", "manipulator_time_varying.py"), tmp_path)
    r = run("manipulator_time_varying.py", "--tune-form", "filtered_es", cwd=tmp_path)
    assert r.returncode == 2 and "go with --tune-mes" in r.stderr
    r = run("manipulator_time_varying.py", "--tune-mes", "--tune-target", "1.5", cwd=tmp_path)
    assert r.returncode == 2 and "--tune-target" in r.stderr
    r = run("manipulator_time_varying.py", "--tune-runs", "5", cwd=tmp_path)
    assert r.returncode == 2 and "go with --tune-mes" in r.stderr
    r = run("manipulator_time_varying.py", "--tune-mes", "--tune-runs", "0", cwd=tmp_path)
    assert r.returncode == 2 and "--tune-runs must be a positive integer" in r.stderr


def test_tune_mes_rejects_bad_arguments():
    mf = es.load_model_file(os.path.join(ROOT, "examples", "manipulator_time_varying.py"))
    res = es.design(mf.system, mf.design)
    with pytest.raises(es.DesignError, match="form must be one of"):
        es.tune_mes(res, mf.design.scenarios[0], form="gradient")
    with pytest.raises(es.DesignError, match="iterations must be a positive int"):
        es.tune_mes(res, mf.design.scenarios[0], iterations=0)
    with pytest.raises(es.DesignError, match="target must be a fraction"):
        es.tune_mes(res, mf.design.scenarios[0], target=2.0)


PAYLOAD_MODEL = '''
import casadi as ca
import esiac_sym as es

system = es.library.from_urdf("two_link_arm.urdf", gravity=(0, -9.8, 0), name="arm_box",
                              payload=es.library.Payload("link2", mass=(0.0, 2.0), offset=(1.0, 0.0, 0.0)))
t = ca.SX.sym("t")
q_d = 1 / (1 + ca.exp(-t))
design = es.Design(reference=es.Reference.symbolic(t, ca.vertcat(q_d, q_d)), gains=es.PoleGains([[-4, -4]] * 2),
                   uncertainty=es.PhysicalParameters(),
                   mes=es.FilteredMES(a=[0.05], gamma=[1.0], omega=[9.9], t_f=4.0, l=0.5),
                   scenarios=[es.Scenario("box", delta=[1.3], iterations=3,
                                          integrator=es.IntegratorSpec(method="rk4", step=0.02))])
'''


def test_tune_mes_on_a_payload_tunes_over_the_prior_not_at_the_scenarios_mass(tmp_path):
    """A PhysicalParameters design: --tune-mes judges its proposal on plants drawn from the 0-2 kg prior (0.2, 0.6,
    1.0, 1.4, 1.8 kg), not at the scenario's 1.3 kg, and records them in design.json."""
    shutil.copy(os.path.join(ROOT, "examples", "urdf", "two_link_arm.urdf"), tmp_path)
    (tmp_path / "arm_box.py").write_text(PAYLOAD_MODEL)
    r = run("arm_box.py", "--tune-mes", "--tune-iterations", "6", "--tune-runs", "12", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "MES tuning over the prior (filtered_es" in r.stdout and "plant [0.2]:" in r.stdout
    tun = json.loads((tmp_path / "generated" / "arm_box" / "design.json").read_text())["mes_tuning"]
    assert tun["plants"] == [[0.2], [0.6], [1.0], [1.4], [1.8]] and tun["runs"] <= 12
    assert tun["spec"]["bounds"] == [[0.0], [2.0]] and tun["spec"]["decay"] < 1
    assert tun["label"] == "tuned by esiac_sym over the prior, not the paper's numbers"


def test_tune_mujoco_needs_a_tuning_over_a_prior(tmp_path):
    shutil.copy(os.path.join(ROOT, "examples", "manipulator_time_varying.py"), tmp_path)
    r = run("manipulator_time_varying.py", "--tune-mujoco", "--no-write", cwd=tmp_path)
    assert r.returncode == 2 and "go with --tune-mes" in r.stderr
    r = run("manipulator_time_varying.py", "--tune-mes", "--tune-mujoco", "--no-write", cwd=tmp_path)
    assert r.returncode != 0 and "--tune-mujoco checks a tuning over the prior in MuJoCo" in r.stderr
