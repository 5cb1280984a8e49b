"""Verification stage: the runtime replayed on recorded inputs, on the host and on a Cortex-M4F (PIL).

A generated driver (``esiac_replay.c``, per model) reads a binary file of
operations -- a configuration, then ``step(t, x, yd)``, ``reset``, ``hold`` --
calls the generated runtime (:mod:`esiac_sym.codegen.runtime`) and writes,
per step, the status, ``u``, ``delta_hat``, the last ``J`` and the cycle
count. The same source builds on the host (any C99 compiler; the tests also
build it with ASan/UBSan) and for the Cortex-M4F (:mod:`esiac_sym.verify.targets.pil.qemu`,
float: the FPU is single precision; double is soft-float there), where it
reads and writes the files through semihosting and reports the painted stack
of the step. :func:`recorded_ops` takes the states of a host sampled run
(:mod:`esiac_sym.verify.targets.sampled`) as the inputs;
:func:`esiac_sym.verify.targets.pil.measure.pil_report` runs them on the target.

File formats (little-endian; ``real`` is the build's type):

* input: ``b"ESRT"``, ``int32 count``, ``int32 config_bytes``, the
  ``<name>_esiac_config`` bytes, then ``count`` records ``int32 op`` (0: step
  with ``yd = NULL``, 1: step with ``yd``, 2: reset, 3: hold on, 4: hold off),
  ``real t``, ``real x[NX]``, ``real yd[NYD]``;
* output, one record per step: ``int32 status``, ``real u[NU]``,
  ``real delta_hat[NDELTA]``, ``real J``, ``uint32 cycles``; a failed init
  writes ``int32 status`` alone.
"""

from __future__ import annotations

import os
import shutil
import struct
import subprocess
import tempfile
from dataclasses import dataclass
from typing import Optional, Sequence, Tuple

import numpy as np

from ...codegen import runtime as cruntime
from ...codegen.render import render
from ...codegen.build import compile_sources, compiler_flags
from ...codegen.generate import generate
from ...errors import CodegenError

__all__ = ["OP_STEP", "OP_STEP_YD", "OP_RESET", "OP_HOLD", "OP_LEARN", "Replay", "driver_source", "encode_inputs",
           "decode_outputs", "run_host", "recorded_ops", "runtime_sources"]

OP_STEP, OP_STEP_YD, OP_RESET, OP_HOLD, OP_LEARN = 0, 1, 2, 3, 4


@dataclass(frozen=True)
class Replay:
    """A driver run's outputs, one row per step."""

    status: np.ndarray
    u: np.ndarray
    delta_hat: np.ndarray
    J: np.ndarray
    cycles: np.ndarray
    stdout: str = ""


def driver_source(name: str, lay: cruntime.RuntimeLayout) -> str:
    """``esiac_replay.c`` for the model ``name`` (see the module docstring)."""
    p, N = f"{name}_esiac_", name.upper() + "_ESIAC_"
    rt = f"{name}_real"
    return render("replay_driver.c", name=name, p=p, rt=rt, N=N)


def encode_inputs(lay: cruntime.RuntimeLayout, config: bytes, ops: Sequence[Tuple[int, float, Sequence[float],
                                                                                   Optional[Sequence[float]]]],
                  real: str) -> bytes:
    """The driver's input file: ``ops`` of ``(op, t, x, yd or None)``."""
    ft = np.float32 if real == "float" else np.float64
    parts = [b"ESRT", struct.pack("<ii", len(ops), len(config)), config]
    zeros = np.zeros(lay.nyd)
    for op, t, x, yd in ops:
        parts.append(struct.pack("<i", int(op)))
        rec = np.concatenate([[t], np.asarray(x, dtype=float), zeros if yd is None else np.asarray(yd, dtype=float)])
        parts.append(rec.astype(ft).astype("<f4" if real == "float" else "<f8").tobytes())
    return b"".join(parts)


def decode_outputs(lay: cruntime.RuntimeLayout, data: bytes, real: str, stdout: str = "") -> Replay:
    """The driver's output file as arrays (an init failure: one status, empty arrays)."""
    rb = 4 if real == "float" else 8
    dt = np.dtype([("status", "<i4"), ("u", f"<f{rb}", (lay.nu,)), ("d", f"<f{rb}", (lay.ndelta,)),
                   ("J", f"<f{rb}"), ("cycles", "<u4")])
    if len(data) == 4:
        return Replay(np.array([struct.unpack("<i", data)[0]]), np.zeros((0, lay.nu)), np.zeros((0, lay.ndelta)),
                      np.zeros(0), np.zeros(0, dtype=np.uint32), stdout)
    if len(data) % dt.itemsize:
        raise CodegenError(f"the runtime driver wrote {len(data)} bytes, not a whole number of records")
    a = np.frombuffer(data, dtype=dt)
    return Replay(a["status"].astype(int), a["u"].astype(float), a["d"].astype(float), a["J"].astype(float),
                  a["cycles"].astype(int), stdout)


def runtime_sources(result, real: str, folder: str) -> Tuple[str, cruntime.RuntimeLayout]:
    """Generate the design's C and the driver into ``folder``; the model name and layout."""
    lay = cruntime.runtime_layout(result)
    if lay is None:
        raise CodegenError(f"{result.system.name}: the design has no discrete MES, so no runtime to replay")
    name = result.system.name
    files = generate(result, real)
    files["esiac_replay.c"] = driver_source(name, lay)
    for k, v in files.items():
        if k.endswith((".c", ".h")) and not k.startswith("example_"):
            with open(os.path.join(folder, k), "w", encoding="utf-8") as fh:
                fh.write(v)
    return name, lay


def run_host(result, inputs: bytes, real: str = "double", cc: str = "gcc", extra_flags: Sequence[str] = (),
             work: Optional[str] = None) -> Replay:
    """Build the driver with ``cc`` (strict flags and ``extra_flags``, e.g. sanitizers) and run it on ``inputs``."""
    tmp = work or tempfile.mkdtemp(prefix="esiac_replay_")
    try:
        name, lay = runtime_sources(result, real, tmp)
        exe = os.path.join(tmp, "esiac_replay")
        cs = [f"{name}.c", f"{name}_esiac.c", "esiac_replay.c"]
        compile_sources([os.path.join(tmp, c) for c in cs], exe, cc, [*compiler_flags(real, "-O2"), *extra_flags],
                        [tmp])
        with open(os.path.join(tmp, "in.bin"), "wb") as fh:
            fh.write(inputs)
        run = subprocess.run([exe], cwd=tmp, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             timeout=600, check=False)
        if run.returncode != 0 or run.stderr:
            raise CodegenError(f"esiac_replay exited with {run.returncode}: {run.stderr.strip()[:2000]}")
        with open(os.path.join(tmp, "out.bin"), "rb") as fh:
            return decode_outputs(lay, fh.read(), real, run.stdout)
    finally:
        if work is None:
            shutil.rmtree(tmp, ignore_errors=True)


def recorded_ops(result, scenario, extra: int = 40):
    """Replay inputs from a host sampled run of ``scenario``: ``(design, ops, T_s)``.

    The scenario's design (its variant applied) runs sampled for two cycles
    (:func:`esiac_sym.verify.targets.sampled.run_sampled`); the ops are the states of the first cycle and of the first
    ``extra`` samples of the second, so that one MES update runs.

    Raises
    ------
    DesignError
        The sampled run stopped before two cycles.
    """
    import dataclasses

    from ...errors import DesignError
    from ..closed_loop import scenario_design
    from .sampled import run_sampled
    from ..simulate import Simulator

    sc = dataclasses.replace(scenario, iterations=2)
    des = scenario_design(result, sc)
    sm = run_sampled(des, sc, Simulator(des, sc).run(2, False), keep_samples=True)
    if sm is None or sm.iterations < 2:
        raise DesignError(f"scenario {sc.name}: no two cycles of a sampled run to replay "
                          f"({'no runtime' if sm is None else sm.fault})")
    ops = [(OP_STEP, j * sm.T_s, x, None) for j, x in enumerate(sm.X[0])]
    ops += [(OP_STEP, j * sm.T_s, x, None) for j, x in enumerate(sm.X[1][:extra])]
    return des, ops, sm.T_s
