"""Verification stage: the runtime replayed on recorded inputs, on the host and on a Cortex-M4F (PIL).

A generated driver (``esiac_replay.c``, per model) reads a binary file of
operations -- a configuration, then ``step(t, x, yd)``, ``reset``, ``hold`` --
calls the generated runtime (:mod:`esiac_sym.codegen.runtime`) and writes,
per step, the status, ``u``, ``delta_hat``, the last ``J`` and the cycle
count. The same source builds on the host (any C99 compiler; the tests also
build it with ASan/UBSan) and for the Cortex-M4F (:mod:`esiac_sym.verify.pil`,
float: the FPU is single precision; double is soft-float there), where it
reads and writes the files through semihosting and reports the painted stack
of the step. :func:`pil_report` runs a design's runtime on the target with the
states of a host sampled run (:mod:`esiac_sym.verify.sampled`) and compares
target and host float outputs (within 1e-5 of each output's scale), and
measures flash, RAM, stack and instructions per step.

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
from typing import Dict, Optional, Sequence, Tuple

import numpy as np

from ..codegen import runtime as cruntime
from ..codegen.build import compiler_flags
from ..codegen.generate import generate
from ..errors import CodegenError

__all__ = ["OP_STEP", "OP_STEP_YD", "OP_RESET", "OP_HOLD", "OP_LEARN", "Replay", "driver_source", "encode_inputs",
           "decode_outputs", "run_host", "recorded_ops", "pil_available", "pil_report", "PIL_RTOL"]

OP_STEP, OP_STEP_YD, OP_RESET, OP_HOLD, OP_LEARN = 0, 1, 2, 3, 4
#: Target against host (float builds): relative to each output's scale.
PIL_RTOL = 1e-5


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
    return f"""/* esiac_replay.c: the runtime of {name} replayed on recorded inputs (esiac_sym's verification;
 * generated, do not edit). Host: any C99 compiler. Cortex-M (ESIAC_PIL): files through semihosting, the
 * painted stack of {p}step reported as PIL_STACK_step_BYTES. */
#include <stdint.h>
#include <stdio.h>
#include <string.h>
#include "{name}_esiac.h"
#ifdef ESIAC_PIL
#include "pil.h"
#endif

typedef struct {{
  int32_t op;
  {rt} t, x[{N}NX], yd[{N}NYD];
}} record;

static int get(void* dst, size_t size, FILE* f) {{ return fread(dst, 1, size, f) == size; }}

int main(void) {{  /* in.bin and out.bin of the working folder (the start-up code passes no arguments) */
  static {p}config cfg;
  static {p}ctx ctx;
  FILE* in = fopen("in.bin", "rb");
  FILE* out = fopen("out.bin", "wb");
  char magic[4];
  int32_t count, cbytes, i, st;
  record r;
#ifdef ESIAC_PIL
  uint32_t stack = 0;
#endif
  if (!in || !out) return 2;
  if (!get(magic, 4, in) || memcmp(magic, "ESRT", 4) != 0 || !get(&count, 4, in) || !get(&cbytes, 4, in) ||
      cbytes != (int32_t)sizeof cfg || !get(&cfg, sizeof cfg, in)) return 3;
  st = {p}init(&ctx, &cfg);
  if (st != {N}OK) {{
    fwrite(&st, 4, 1, out);
    fclose(out);
    return 0;
  }}
  for (i = 0; i < count; ++i) {{
    {rt} u[{N}NU], J;
    uint32_t cycles;
    if (!get(&r.op, 4, in) || !get(&r.t, sizeof r.t, in) || !get(r.x, sizeof r.x, in) ||
        !get(r.yd, sizeof r.yd, in)) return 4;
    if (r.op == 2) {{ {p}reset(&ctx); continue; }}
    if (r.op == 3 || r.op == 4) {{ {p}hold(&ctx, r.op == 3); continue; }}
#ifdef ESIAC_PIL
    {{
      uint32_t mark = pil_stack_mark();
      st = {p}step(&ctx, r.t, r.x, r.op == 1 ? r.yd : NULL, u);
      mark = pil_stack_used_since(mark);
      if (mark > stack) stack = mark;
    }}
#else
    st = {p}step(&ctx, r.t, r.x, r.op == 1 ? r.yd : NULL, u);
#endif
    J = {p}last_cost(&ctx);
    cycles = {p}cycles(&ctx);
    fwrite(&st, 4, 1, out);
    fwrite(u, sizeof u, 1, out);
    fwrite({p}delta_hat(&ctx), sizeof({rt}) * {N}NDELTA, 1, out);
    fwrite(&J, sizeof J, 1, out);
    fwrite(&cycles, 4, 1, out);
  }}
  fclose(out);
  fclose(in);
#ifdef ESIAC_PIL
  printf("PIL_STACK_step_BYTES=%lu\\n", (unsigned long)stack);
#endif
  return 0;
}}
"""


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


def _sources(result, real: str, folder: str) -> Tuple[str, cruntime.RuntimeLayout]:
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
        name, lay = _sources(result, real, tmp)
        exe = os.path.join(tmp, "esiac_replay")
        cs = [f"{name}.c", f"{name}_esiac.c", "esiac_replay.c"]
        argv = [cc, *compiler_flags(real, "-O2"), "-Werror", *extra_flags, "-I", tmp, "-o", exe,
                *[os.path.join(tmp, c) for c in cs], "-lm"]
        proc = subprocess.run(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, check=False)
        if proc.returncode != 0 or proc.stdout.strip():
            raise CodegenError(f"{cc} esiac_replay: {proc.stdout.strip()}")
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
    (:func:`esiac_sym.verify.sampled.run_sampled`); the ops are the states of the first cycle and of the first
    ``extra`` samples of the second, so that one MES update runs.

    Raises
    ------
    DesignError
        The sampled run stopped before two cycles.
    """
    import dataclasses

    from ..errors import DesignError
    from .run import scenario_design
    from .sampled import run_sampled
    from .simulate import Simulator

    sc = dataclasses.replace(scenario, iterations=2)
    des = scenario_design(result, sc)
    sm = run_sampled(des, sc, Simulator(des, sc).run(2, False), keep_samples=True)
    if sm is None or sm.iterations < 2:
        raise DesignError(f"scenario {sc.name}: no two cycles of a sampled run to replay "
                          f"({'no runtime' if sm is None else sm.fault})")
    ops = [(OP_STEP, j * sm.T_s, x, None) for j, x in enumerate(sm.X[0])]
    ops += [(OP_STEP, j * sm.T_s, x, None) for j, x in enumerate(sm.X[1][:extra])]
    return des, ops, sm.T_s


def pil_available() -> bool:
    """The cross compiler, binutils and QEMU are on PATH."""
    from . import pil

    return pil.find_toolchain() is not None


def _scale_dev(a: np.ndarray, b: np.ndarray) -> float:
    """Largest ``|a - b|`` relative to each output's scale (``max(1e-30, max |b|)`` per column)."""
    if a.size == 0:
        return 0.0
    a2, b2 = a.reshape(a.shape[0], -1), b.reshape(b.shape[0], -1)
    ok = np.isfinite(b2)
    scale = np.maximum(np.max(np.abs(np.where(ok, b2, 0.0)), axis=0), 1e-30)
    d = np.where(ok & np.isfinite(a2), np.abs(a2 - b2), np.where(np.isnan(a2) & np.isnan(b2), 0.0, np.inf))
    return float(np.max(d / scale))


def _compare(target: Replay, host: Replay) -> Dict[str, float]:
    if not np.array_equal(target.status, host.status):
        return {"status_equal": False, "u": np.inf, "delta_hat": np.inf, "J": np.inf}
    return {"status_equal": True, "u": _scale_dev(target.u, host.u), "delta_hat": _scale_dev(target.delta_hat,
                                                                                            host.delta_hat),
            "J": _scale_dev(target.J[:, None], host.J[:, None])}


def pil_report(result, ops, real_builds: Sequence[str] = ("float", "double"), opt: str = "-O2",
               count_calls: int = 40, work: Optional[str] = None) -> dict:
    """Run the runtime of ``result`` on the Cortex-M4F model with the recorded ``ops``; measure it.

    Parameters
    ----------
    ops : sequence of (op, t, x, yd)
        The recorded inputs (e.g. the states of a host sampled run).
    count_calls : int
        Steps whose instructions are counted exactly (the first ones, and every cycle-end step among all).

    Returns
    -------
    dict
        Per build (``float``, ``double``): the comparison with the host build of the same precision (status
        equal, largest deviation of ``u``, ``delta_hat``, ``J`` relative to each output's scale; passed within
        :data:`PIL_RTOL`), sizes, the worst stack of the step (call graph and painted), instructions per step
        without and with the MES update; the toolchain's versions.
    """
    from . import pil

    if not pil_available():
        raise CodegenError("processor in the loop needs arm-none-eabi-gcc, arm-none-eabi-binutils and "
                           "qemu-system-arm on PATH (Debian: gcc-arm-none-eabi libnewlib-arm-none-eabi "
                           "qemu-system-arm)")
    tmp = work or tempfile.mkdtemp(prefix="esiac_pil_")
    out: Dict[str, object] = {"toolchain": _versions(), "board": pil.MACHINE, "cpu_flags": list(pil.CPU_FLAGS),
                              "opt": opt, "steps": int(sum(1 for o in ops if o[0] in (OP_STEP, OP_STEP_YD)))}
    try:
        for real in real_builds:
            folder = os.path.join(tmp, real)
            os.makedirs(folder, exist_ok=True)
            name, lay = _sources(result, real, folder)
            from ..verify.sampled import config_array

            cfg = config_array(lay, cruntime.default_config(lay), real)
            data = encode_inputs(lay, cfg, list(ops), real)
            host = run_host(result, data, real)
            b = pil.build([os.path.join(folder, f) for f in (f"{name}.c", f"{name}_esiac.c", "esiac_replay.c")],
                          [folder], os.path.join(folder, "replay.elf"), defines=["ESIAC_PIL"], opt=opt)
            rc, stdout = pil.run(b["elf"], timeout=600, input_files={"in.bin": data}, cwd=os.path.join(folder, "run"))
            if rc != 0:
                raise CodegenError(f"the runtime on the Cortex-M4F model exited with {rc}: {stdout[-2000:]}")
            with open(os.path.join(folder, "run", "out.bin"), "rb") as fh:
                target = decode_outputs(lay, fh.read(), real, stdout)
            cmp_ = _compare(target, host)
            cmp_["passed"] = bool(cmp_["status_equal"] and max(cmp_["u"], cmp_["delta_hat"], cmp_["J"]) <= PIL_RTOL)
            sz = pil.sizes(b["elf"])
            own = {s: v[0] for s, v in sz["symbols"].items() if s.startswith(name + "_") and v[1] in "tT"}
            lib_names = ("sinf", "cosf", "sin", "cos", "sqrtf", "sqrt", "__kernel", "__ieee754", "floor", "scalbn",
                         "fabs", "__aeabi", "__adddf3", "__muldf3", "__divdf3", "__subdf3", "__fix", "__float",
                         "__eq", "__lt", "__gt", "__ge", "__le", "__unord", "__cmp", "__extendsf", "__truncdf")
            used = {s: v[0] for s, v in sz["symbols"].items() if v[1] in "tTwW" and s.startswith(lib_names)}
            stack = pil.stack_usage(b["build_dir"], f"{name}_esiac_step", elf=b["elf"])
            painted = pil.parse_stack_report(stdout).get("step")
            steps = [o for o in ops if o[0] in (OP_STEP, OP_STEP_YD)]
            counts = pil.count_instructions(b["elf"], f"{name}_esiac_step", input_files={"in.bin": data},
                                            cwd=os.path.join(folder, "count"))
            counts = np.asarray(counts[:len(steps)], dtype=float)
            upd = target.status[:counts.size] >= 1
            ctrl = _controller_count(pil, folder, name, lay, real, opt, ops)
            out[real] = {
                "versus_host": cmp_,
                "flash_bytes_program": sz["text"] + sz["data"], "ram_bytes_program": sz["data"] + sz["bss"],
                "flash_bytes_runtime_symbols": int(sum(own.values())), "flash_bytes_libm_and_libgcc": int(sum(
                    used.values())),
                "libm_and_libgcc_symbols": dict(sorted(used.items())),
                "context_bytes": lay.context_bytes(real),
                "stack_bytes_call_graph": int(stack["worst"]), "stack_path": [_frame_name(f) for f, _ in stack["path"]],
                "stack_bytes_painted": painted,
                "ram_bytes_runtime": lay.context_bytes(real) + int(max(stack["worst"], painted or 0)),
                "instructions_per_step": _summary(counts[~upd]),
                "instructions_per_step_with_update": _summary(counts[upd]),
                "instructions_per_controller_call": ctrl["controller"],
                "instructions_per_reference_and_controller_call": ctrl["reference_and_controller"],
                "step_over_reference_and_controller": None if not ctrl["reference_and_controller"] or not
                _summary(counts[~upd]) else _summary(counts[~upd])["median"] /
                ctrl["reference_and_controller"]["median"],
                "counted_steps": int(counts.size),
            }
    finally:
        if work is None:
            shutil.rmtree(tmp, ignore_errors=True)
    return out


def _frame_name(f: str) -> str:
    """A call-graph node without the build folder (gcc names static functions ``path/file.c:name``)."""
    path, sep, fn = f.rpartition(":")
    return f"{os.path.basename(path)}:{fn}" if sep else f


def _summary(v: np.ndarray) -> Optional[dict]:
    if v.size == 0:
        return None
    return {"median": float(np.median(v)), "min": float(v.min()), "max": float(v.max()), "calls": int(v.size)}


def _controller_count(pil, folder: str, name: str, lay, real: str, opt: str, ops) -> Dict[str, Optional[dict]]:
    """Instructions per call of the bare controller at the replay's states (estimate zero): ``controller``
    (``<name>_controller_eval`` alone) and ``reference_and_controller`` (with the reference evaluated first, what
    a program without the runtime calls per sample)."""
    rt = f"{name}_real"
    N = name.upper() + "_ESIAC_"
    ref = (f"{name}_reference_eval(t, yd);" if lay.symbolic_reference else "(void)t;")
    src = f"""#include <stdio.h>
#include "{name}_esiac.h"
/* the bare controller at the replay's states, the estimate zero */
__attribute__((noinline)) int esiac_bare(const {rt}* t, const {rt}* x, {rt}* yd, const {rt}* d, {rt}* u) {{
  volatile int st;  /* not a tail call: the controller's own calls are counted too */
  {ref}
  st = {name}_controller_eval(x, yd, d, u);
  return st;
}}

int main(void) {{
  FILE* in = fopen("in.bin", "rb");
  char head[12];
  static {name}_esiac_config cfg;
  {rt} t[1], x[{N}NX], yd[{N}NYD], d[{N}NDELTA] = {{0}}, u[{N}NU];
  int32_t op, count, i, st = 0;
  if (!in || fread(head, 1, 12, in) != 12 || fread(&cfg, sizeof cfg, 1, in) != 1) return 3;
  count = *(int32_t*)(void*)(head + 4);
  for (i = 0; i < count; ++i) {{
    if (fread(&op, 4, 1, in) != 1 || fread(t, sizeof t, 1, in) != 1 || fread(x, sizeof x, 1, in) != 1 ||
        fread(yd, sizeof yd, 1, in) != 1) return 4;
    st |= esiac_bare(t, x, yd, d, u);
  }}
  return st ? 1 : 0;
}}
"""
    path = os.path.join(folder, "controller_only.c")
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(src)
    b = pil.build([os.path.join(folder, f"{name}.c"), os.path.join(folder, f"{name}_esiac.c"), path], [folder],
                  os.path.join(folder, "controller.elf"), opt=opt)
    with open(os.path.join(folder, "run", "in.bin"), "rb") as fh:
        data = fh.read()
    out = {}
    for key, fn in (("controller", f"{name}_controller_eval"), ("reference_and_controller", "esiac_bare")):
        counts = pil.count_instructions(b["elf"], fn, input_files={"in.bin": data},
                                        cwd=os.path.join(folder, "count_" + key))
        out[key] = _summary(np.asarray(counts, dtype=float))
    return out


def _versions() -> dict:
    from . import pil

    tc = pil.find_toolchain() or {}
    out = {}
    for key in ("gcc", "qemu"):
        try:
            text = subprocess.run([tc[key], "--version"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                  text=True, check=False).stdout
            out[key] = text.splitlines()[0].strip() if text else ""
        except (OSError, KeyError):
            out[key] = ""
    return out
