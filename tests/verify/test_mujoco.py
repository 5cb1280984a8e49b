"""``Scenario(plant=es.MuJoCoPlant(...))``: the robot simulated by MuJoCo with the compiled runtime in the loop.

The design model here is the library arm (``two_link_manipulator(gravity="spong")``, hand-typed H, C, G), not
``from_urdf``: MuJoCo's import of ``examples/urdf/two_link_arm.urdf`` is checked against equations that do not
come from the URDF. Independent references: the design model's free fall integrated by an RK4 written out here;
the CasADi sampled run of the same scenario (another plant code, the same runtime); a URDF with joint damping,
whose effect the comparison must see and attribute.
"""

import dataclasses
import importlib.util
import json
import os
import shutil
import sys

import casadi as ca
import numpy as np
import pytest

import esiac_sym as es
from esiac_sym.errors import DesignError
from esiac_sym.verify.plants.mujoco import MuJoCoPlant, import_mujoco, load
from esiac_sym.verify.verification import verify_scenario, verify_scenarios

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
URDF = os.path.join(ROOT, "examples", "urdf", "two_link_arm.urdf")
_MISSING = importlib.util.find_spec("mujoco") is None or shutil.which("gcc") is None
# In CI the test extra installs mujoco and .ci/run gcc: missing there is a failure, not a skip
if os.environ.get("CI") and _MISSING:
    raise RuntimeError("CI needs the mujoco package (the test extra) and gcc (installed by .ci/run)")
needs_mujoco = pytest.mark.skipif(_MISSING, reason="needs the mujoco package (pip install 'esiac_sym[mujoco]') and gcc")


def _delta(t):
    return ca.vertcat(1 - 0.14 * ca.sin(0.01 * t), 1 - 0.12 * ca.cos(0.01 * t))  # eq. time-varying


@pytest.fixture(scope="module")
def arm():
    """The paper's Sec. 5.3-5.4 design on the library arm with Spong's gravity (the URDF's H, C, G)."""
    system = es.library.two_link_manipulator(name="arm_mj", gravity="spong").system
    t = ca.SX.sym("t")
    q_d = 1 / (1 + ca.exp(-t))
    spec = es.Design(reference=es.Reference.symbolic(t, ca.vertcat(q_d, q_d)), gains=es.ExplicitGains([[1, 1], [1, 1]]),
                     uncertainty=es.Case1(), cost=es.QuadraticCost(weights=(0.325, 0.325)),
                     mes=es.DiscreteMESGen(alpha=[0.01, 0.01], kappa=[0.01, 0.01], omega=[9.9, 9.8], t_f=4.0),
                     scenarios=[es.Scenario("s", delta=_delta, iterations=2)])
    return es.design(system, spec)


def _scenario(path=URDF, iterations=2, **kw):
    return es.Scenario("mujoco", delta=_delta, iterations=iterations, plant=MuJoCoPlant(str(path), **kw), add_delta=True,
                       integrator=es.IntegratorSpec(method="rk4", step=0.01))


def _urdf(tmp_path, name, edit):
    text = edit(open(URDF, encoding="utf-8").read())
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


@needs_mujoco
def test_free_fall_of_the_urdf_in_mujoco_is_the_design_models_rk4(arm):
    """Zero torque, no uncertainty, 0.5 s: MuJoCo's RK4 and an RK4 of the design model's f, the same step."""
    import mujoco

    h = 2.5e-4
    setup = load(MuJoCoPlant(URDF), arm, timestep=h)
    assert setup.gravity == (0.0, -9.8, 0.0) and setup.gravity_residual < 1e-12  # fitted to the design model
    assert setup.mapping == "by name" and setup.joints == ("q1", "q2")
    m = setup.model
    d = mujoco.MjData(m)
    x0 = np.array([0.3, -0.5, 0.2, 0.1])
    d.qpos[:], d.qvel[:] = x0[:2], x0[2:]
    f = ca.Function("f", [arm.system.x], [arm.system.f])
    x = x0.copy()
    for _ in range(int(round(0.5 / h))):
        mujoco.mj_step(m, d)
        k1 = np.array(f(x)).ravel()
        k2 = np.array(f(x + h / 2 * k1)).ravel()
        k3 = np.array(f(x + h / 2 * k2)).ravel()
        k4 = np.array(f(x + h * k3)).ravel()
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    assert np.max(np.abs(x - x0)) > 0.5  # it did fall
    assert np.max(np.abs(np.concatenate([d.qpos, d.qvel]) - x)) < 1e-8
    # MuJoCo's own gravity for a URDF (0, 0, -9.81) is along the joint axes: the arm then does not fall
    assert load(MuJoCoPlant(URDF, gravity="file"), arm).acceleration_difference > 0.1


@needs_mujoco
def test_a_urdf_design_models_gravity_is_used_not_fitted_so_a_heavier_plant_stays_heavier():
    """MuJoCoPlant(gravity=None) fitted gravity to the design model's accelerations at rest, which absorbs a mass
    the plant has and the model has not (issue 28: (-0.063, 0.163, -9.643) for a Panda with a 2 kg payload). A model
    from from_urdf states its gravity; the plant runs with it, and the heavier arm's gravity accelerations then
    differ from the design model's, as they should. A System that states none is still fitted, and says so."""
    design = es.library.from_urdf(URDF, gravity=(0, -9.8, 0), name="arm_g")
    assert design.form.gravity == (0.0, -9.8, 0.0)
    res = es.design(design, es.Design(uncertainty=es.Case1()))
    heavy = os.path.join(ROOT, "examples", "urdf", "two_link_arm_m2_6kg.urdf")
    setup = load(MuJoCoPlant(heavy), res)
    assert setup.gravity == (0.0, -9.8, 0.0) and setup.gravity_source.startswith("the design model's")
    assert setup.acceleration_difference > 0.01  # the 6 kg link is not the design's 5 kg one
    lib = es.library.two_link_manipulator(name="arm_lib", gravity="spong").system
    assert lib.form.gravity is None
    fitted = load(MuJoCoPlant(heavy), es.design(lib, es.Design(uncertainty=es.Case1())))
    assert "absorbs any mass" in fitted.gravity_source and fitted.gravity != (0.0, -9.8, 0.0)


@pytest.mark.slow
@needs_mujoco
def test_mujoco_reproduces_the_casadi_sampled_runs_cost_per_iteration(arm):
    K = 5
    rep = verify_scenario(arm, _scenario(iterations=K), probes=False, iterations=K)
    mj = rep.mujoco
    assert mj.iterations == K and mj.fault is None and rep.passed
    assert mj.substeps == rep.sampled.substeps and mj.setup.timestep == rep.sampled.T_s / rep.sampled.substeps
    np.testing.assert_allclose(mj.J_casadi, rep.sampled.J[:K], rtol=0, atol=0)
    rel = mj.J_relative_difference
    assert np.all(rel < 1e-3) and mj.agrees
    assert np.all(rel < 1e-10)  # aligned: the same scheme, step and dynamics; round-off
    assert np.max(np.abs(mj.delta_hat_mujoco - mj.delta_hat_casadi)) < 1e-10
    assert np.max(mj.state_difference) < 1e-10
    # the uncertainty held over each step instead of evaluated at every stage: measurable, far below 1e-3
    other = mj.injection_other
    assert other["injection"] == "step" and 1e-8 < other["J_difference_max"] < 1e-3
    assert mj.measurements == () and mj.causes == ()


@pytest.mark.slow
@needs_mujoco
def test_joint_damping_is_read_reported_and_measured_as_the_cause(arm, tmp_path):
    damped = _urdf(tmp_path, "damped.urdf", lambda s: s.replace(
        '<axis xyz="0 0 1"/>\n    <limit lower="-3.141592653589793" upper="3.141592653589793" velocity="10" '
        'effort="1000"/>\n  </joint>\n  <link name="link2">',
        '<axis xyz="0 0 1"/>\n    <limit lower="-3.141592653589793" upper="3.141592653589793" velocity="10" '
        'effort="1000"/>\n    <dynamics damping="0.8"/>\n  </joint>\n  <link name="link2">'))
    assert damped.read_text().count("<dynamics") == 1
    rep = verify_scenario(arm, _scenario(damped), probes=False, iterations=2)
    mj = rep.mujoco
    assert mj.setup.damping == (0.0, 0.8)
    assert not mj.agrees and np.min(mj.J_relative_difference) > 1e-3
    by = {m["change"]: m for m in mj.measurements}
    zeroed = by["joint damping, armature, friction loss and stiffness zeroed"]
    assert zeroed["explains"] and zeroed["J_difference_max"] < 1e-10
    assert not by["MuJoCo's step halved"]["explains"]
    assert [c["kind"] for c in mj.causes] == ["model", "change"]
    # zeroed in the plant itself: the runs agree again
    rep0 = verify_scenario(arm, _scenario(damped, passive=False), probes=False, iterations=2)
    assert rep0.mujoco.agrees and rep0.mujoco.setup.damping == (0.0, 0.8) and not rep0.mujoco.setup.passive


@needs_mujoco
def test_joints_map_by_index_absent_meshes_are_dropped_and_other_joints_locked(arm, tmp_path):
    renamed = _urdf(tmp_path, "renamed.urdf", lambda s: s.replace('name="q1"', 'name="shoulder"').replace(
        'name="q2"', 'name="elbow"').replace(
        '<link name="link2">', '<link name="link2">\n    <visual><geometry><mesh filename="package://arm/meshes/'
                               'link2.stl"/></geometry></visual>'))
    setup = load(MuJoCoPlant(str(renamed)), arm)
    assert setup.mapping.startswith("by index: the design's joint names (q1, q2) are not the model's "
                                    "(shoulder, elbow)")
    assert setup.dropped == ("link2 visual (link2.stl)",)
    assert setup.acceleration_difference < 1e-12  # the same robot
    extra = _urdf(tmp_path, "wrist.urdf", lambda s: s.replace("</robot>", """  <joint name="q3" type="revolute">
    <parent link="link2"/><child link="tool"/><origin xyz="1 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" velocity="1" effort="1"/>
  </joint>
  <link name="tool"><inertial><mass value="0.5"/><inertia ixx="1e-3" ixy="0" ixz="0" iyy="1e-3" iyz="0" izz="1e-3"/>
  </inertial></link>
</robot>"""))
    setup = load(MuJoCoPlant(str(extra)), arm)
    assert setup.locked == ("q3",) and setup.joints == ("q1", "q2")
    assert setup.acceleration_difference > 1e-3  # the tool's 0.5 kg is a payload the design model does not have
    with pytest.raises(DesignError, match=r"joints \['q1', 'wrist'\] must be 2 of the model's joints"):
        load(MuJoCoPlant(str(extra), joints=["q1", "wrist"]), arm)


@needs_mujoco
def test_a_timestep_that_does_not_divide_the_sample_period_is_refused(arm):
    with pytest.raises(DesignError, match=r"timestep 0.0003 does not divide the sample period T_s = 0.001"):
        verify_scenario(arm, _scenario(timestep=3e-4), probes=False, iterations=1)


@pytest.mark.parametrize("kw, match", [
    ({"gravity": "down"}, "gravity must be None"), ({"integrator": "RK45"}, "integrator must be one of"),
    ({"injection": "sometimes"}, "injection must be 'stage'"), ({"rtol": 0}, r"rtol must be a number in \(0, 1\)"),
    ({"timestep": -1.0}, "timestep must be a positive number"), ({"joints": "q1"}, "joints must be a list"),
])
def test_malformed_mujoco_plant_options_are_one_line_errors(kw, match):
    with pytest.raises(DesignError, match=match):
        MuJoCoPlant(URDF, **kw)
    with pytest.raises(DesignError, match=r"MuJoCoPlant: nowhere.urdf is not a file"):
        MuJoCoPlant("nowhere.urdf")


def test_without_the_mujoco_package_the_error_says_how_to_install_it(arm, monkeypatch):
    monkeypatch.setitem(sys.modules, "mujoco", None)  # import mujoco raises ImportError
    plant = MuJoCoPlant(URDF)  # a model file with a MuJoCo plant loads without the package
    with pytest.raises(DesignError, match=r"^a MuJoCo plant needs the mujoco package: pip install "
                                          r"'esiac_sym\[mujoco\]'$"):
        import_mujoco()
    sc = es.Scenario("mujoco", delta=_delta, iterations=1, plant=plant, add_delta=True)
    with pytest.raises(DesignError, match=r"^scenario mujoco: a MuJoCo plant needs the mujoco package: pip install "
                                          r"'esiac_sym\[mujoco\]'$"):
        verify_scenarios(arm, scenarios=[sc], probes=False)  # before anything is simulated
    vr = verify_scenarios(arm, scenarios=[sc], probes=False, mujoco=False)  # --no-sil: the scenario runs without it
    assert vr.scenarios[0].mujoco is None and vr.scenarios[0].plant.kind == "mujoco"


def test_a_relative_path_is_the_model_files_folders(tmp_path):
    folder = tmp_path / "model"
    (folder / "urdf").mkdir(parents=True)
    shutil.copy(URDF, folder / "urdf" / "arm.urdf")
    (folder / "m.py").write_text("import esiac_sym as es\nfrom esiac_sym.verify.plants.mujoco import MuJoCoPlant\n"
                                 "system = es.library.two_link_manipulator().system\n"
                                 "PLANT = MuJoCoPlant('urdf/arm.urdf')\n")
    ns = es.load_model_file(str(folder / "m.py"))
    assert ns.system is not None
    from esiac_sym.modelfile import _exec_model_file

    plant = _exec_model_file(str(folder / "m.py"))[0]["PLANT"]
    assert plant.path == "urdf/arm.urdf" and plant.file == str(folder / "urdf" / "arm.urdf")
    assert plant.to_dict()["path"] == "urdf/arm.urdf" and "base" not in plant.to_dict()
    assert dataclasses.replace(plant, passive=False).file == plant.file


@pytest.mark.slow
@needs_mujoco
def test_the_report_compares_the_runs_and_says_whether_j_agrees(arm, tmp_path):
    vr = es.verify_design(arm, out_dir=str(tmp_path / "rep"), scenarios=[_scenario(iterations=2)], probes=False,
                          analysis=False, iterations=2)
    md = (tmp_path / "rep" / "report.md").read_text()
    assert "MuJoCo run (plant `" in md and "the 0.001 relative agreement on J **holds**" in md
    assert "MuJoCo dJ" in md and "- plant: MuJoCo model" in md
    assert (tmp_path / "rep" / "mujoco_mujoco.png").exists()
    rec = json.loads((tmp_path / "rep" / "report.json").read_text())["scenarios"][0]["mujoco"]
    assert rec["agrees"] is True and rec["J_difference_max"] == "< 1e-12"
    assert rec["settings"]["damping"] == [0.0, 0.0] and rec["settings"]["gravity"] == [0.0, -9.8, 0.0]
    assert "base" not in json.dumps(rec["settings"]) and vr.passed


def test_the_committed_two_link_urdf_report_has_mujoco_agreeing_over_20_iterations():
    """examples/two_link_urdf.py: 20 iterations on MuJoCo within 1e-3 of the CasADi run, as committed (the README's
    main job remakes the committed files byte for byte: tests/e2e/test_readme.py)."""
    assert es.MuJoCoPlant is MuJoCoPlant
    with open(os.path.join(ROOT, "reports", "two_link_urdf", "report.json"), encoding="utf-8") as fh:
        rec = json.load(fh)
    mj = next(s for s in rec["scenarios"] if s["scenario"]["name"] == "mujoco")["mujoco"]
    assert mj["iterations_compared"] == 20 and mj["agrees"] is True and mj["rtol"] == 1e-3
    assert "mujoco" in rec["provenance"]["packages"] and "mujoco_version" not in mj["settings"]
