"""The runtime as an FMI 2.0 co-simulation FMU (``--fmu``), checked with fmpy (the optional extra ``fmu``).

fmpy validates the FMU; then fmpy's FMU2Slave drives it at h = T_s against the plant in Python (the sampled
run's own RK4 plant step, every cycle from x0, the FMU's u held over the sample) for two cycles and a few
samples of each example, and u at every sample, J and the estimates equal the sampled run of the
compiled runtime (:mod:`esiac_sym.verify.targets.sampled`, the SIL of the runtime).
"""

from __future__ import annotations

import dataclasses
import shutil

import numpy as np
import pytest

fmpy = pytest.importorskip("fmpy", reason="the FMU tests need fmpy: pip install -e '.[fmu]'")

from esiac_sym.codegen import runtime as cr  # noqa: E402
from esiac_sym.codegen.fmu import design_fmu  # noqa: E402
from esiac_sym.verify.closed_loop import scenario_design# noqa: E402
from esiac_sym.verify.targets.sampled import _plant_step, run_sampled  # noqa: E402
from esiac_sym.verify.simulate import Simulator  # noqa: E402

#: an FMU built and co-simulated: the full suite only
pytestmark = [pytest.mark.skipif(shutil.which("gcc") is None, reason="the FMU binary is built with gcc"),
              pytest.mark.slow]


@pytest.fixture(scope="module", params=["time_varying", "state_dependent"])
def built(designs, tmp_path_factory, request):
    res = designs[request.param]
    sc = dataclasses.replace([s for s in res.spec.scenarios if s.name == "paper"][0], iterations=2)
    des = scenario_design(res, sc)
    sim = Simulator(des, sc).run(2, False)
    sm = run_sampled(des, sc, sim, keep_samples=True)
    path = design_fmu(des, tmp_path_factory.mktemp("fmu") / f"{request.param}.fmu")
    return des, sc, sim, sm, path


def test_fmu_validates_and_names_the_model(built):
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    des, _, _, _, path = built
    assert validate_fmu(str(path)) == []
    md = read_model_description(str(path))
    names = {v.name: v for v in md.modelVariables}
    for s in des.system.state_names:
        assert names[s].causality == "input"
    for u in des.system.input_names:
        assert names[u].causality == "output"
    assert names["J"].causality == "output" and names["T_s"].causality == "parameter"
    assert float(names["T_s"].start) == des.sample_period
    assert md.coSimulation.modelIdentifier == des.system.name


def test_fmu_cosimulation_equals_the_sampled_run(built):
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    des, sc, sim, sm, path = built
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unz = extract(str(path))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unz, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName="esiac")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    lay = cr.runtime_layout(des)
    N, T_s = lay.samples, lay.T_s
    plant = _plant_step(sim.closed_loop, T_s, sm.substeps)
    xs = [vr[s] for s in des.system.state_names]
    us = [vr[u] for u in des.system.input_names]
    ds = [vr[f"delta_hat.d{i + 1}"] for i in range(lay.ndelta)]
    x0 = np.asarray(sim.closed_loop.x0, dtype=float)
    err_u, J, dh = 0.0, [], []
    t = 0.0
    for k in range(2):
        x = x0.copy()
        for j in range(N):
            fmu.setReal(xs, list(x))
            fmu.doStep(currentCommunicationPoint=t, communicationStepSize=T_s)
            t += T_s
            u = np.array(fmu.getReal(us))
            err_u = max(err_u, float(np.max(np.abs(u - sm.U[k, j]) / max(1.0, np.max(np.abs(sm.U[k, j]))))))
            x = np.array(plant(x, u, j * T_s, k * lay.t_f)).ravel()
        J.append(fmu.getReal([vr["J"]])[0])
        dh.append(fmu.getReal(ds))
        assert fmu.getInteger([vr["cycles"]])[0] == k + 1
    fmu.terminate()
    fmu.freeInstance()
    assert err_u < 1e-9
    assert np.allclose(J, sm.J[:2], rtol=1e-9, atol=0)
    assert np.allclose(dh, sm.delta_hat[1:3], rtol=1e-9, atol=1e-12)
    assert J[1] != J[0]
