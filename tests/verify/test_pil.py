"""Processor in the loop: the float runtime on QEMU's Cortex-M4F model (mps2-an386) equals the host float build.

The runtime of each example is cross-compiled with arm-none-eabi-gcc (Cortex-M4F, hard float,
newlib nano), fed the states of a host sampled run (a cycle and a few samples, the MES update included) and
compared with the same driver built for the host: status equal, u, delta_hat and J within 1e-5 of each
output's scale. The measurements (sizes, stack, instructions) are checked for consistency; their values are in
BENCHMARKS.md. Skipped only outside CI when the toolchain is missing (CI, or ESIAC_REQUIRE_PIL=1: a failure).
"""

from __future__ import annotations

import dataclasses
import os

import pytest

from esiac_sym.verify.targets import replay as target
from esiac_sym.verify.targets.pil import measure as pil_measure

REQUIRED = bool(os.environ.get("CI") or os.environ.get("ESIAC_REQUIRE_PIL"))

#: cross-compilation and QEMU: the full suite only
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module", params=["time_varying", "state_dependent"])
def recorded(designs, request):
    if not pil_measure.pil_available():
        if REQUIRED:
            pytest.fail("CI: arm-none-eabi-gcc / qemu-system-arm missing (.ci/run installs them)")
        pytest.skip("processor in the loop needs gcc-arm-none-eabi, libnewlib-arm-none-eabi and qemu-system-arm "
                    "(not installed here; CI installs them)")
    res = designs[request.param]
    paper = [s for s in res.spec.scenarios if s.name == "paper"][0]
    # the example's law and runtime with a cycle of t_f / 10: the same code (the MES update included), a tenth of
    # the samples to emulate (QEMU's soft float: the state-dependent example's 40,000 samples took 20 s)
    short = dataclasses.replace(paper, variant={"mes": dataclasses.replace(res.spec.mes, t_f=res.spec.mes.t_f / 10)})
    des, ops, _ = target.recorded_ops(res, short)
    assert len(ops) == des.samples_per_cycle + 40 and des.cost.t_f == res.cost.t_f / 10
    return des, ops


def test_target_equals_host_float(recorded):
    des, ops = recorded
    rep = pil_measure.pil_report(des, ops, real_builds=("float",))
    f = rep["float"]
    assert f["versus_host"]["status_equal"] and f["versus_host"]["passed"], f["versus_host"]
    assert max(f["versus_host"][k] for k in ("u", "delta_hat", "J")) <= pil_measure.PIL_RTOL
    assert f["instructions_per_step_with_update"]["calls"] == 1
    assert f["instructions_per_step_with_update"]["median"] > f["instructions_per_step"]["median"]
    assert f["instructions_per_step"]["median"] > f["instructions_per_reference_and_controller_call"]["median"] \
        > f["instructions_per_controller_call"]["median"] > 0
    assert 0 < f["stack_bytes_painted"] <= f["stack_bytes_call_graph"]
    assert f["context_bytes"] == target.cruntime.runtime_layout(des).context_bytes("float")
    assert f["ram_bytes_runtime"] >= f["context_bytes"]
    assert 0 < f["flash_bytes_runtime_symbols"] < f["flash_bytes_program"]
    assert "sinf" in f["libm_and_libgcc_symbols"]


def test_the_comparison_can_fail(recorded):
    """Not vacuous: states 1e-4 off (relative) move u by more than the PIL tolerance."""
    import numpy as np

    from esiac_sym.verify.targets.sampled import config_array

    des, ops = recorded
    lay = target.cruntime.runtime_layout(des)
    cfg = config_array(lay, target.cruntime.default_config(lay), "float")
    short = ops[:200]
    off = [(op, t, np.asarray(x) * (1 + 1e-4), yd) for op, t, x, yd in short]
    a = target.run_host(des, target.encode_inputs(lay, cfg, short, "float"), "float")
    b = target.run_host(des, target.encode_inputs(lay, cfg, off, "float"), "float")
    assert pil_measure.compare(a, a)["u"] == 0.0
    assert pil_measure.compare(b, a)["u"] > pil_measure.PIL_RTOL
