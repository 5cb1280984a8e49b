"""Processor in the loop, measured: the runtime on recorded inputs on the Cortex-M4F against the host build.

:func:`pil_report` builds the replay driver (:mod:`esiac_sym.verify.targets.replay`) with the design's runtime
for the target (:mod:`esiac_sym.verify.targets.pil.qemu`: float, the FPU is single precision; double is
soft-float there), runs it under QEMU on the recorded operations, and compares the target's outputs with the
host build of the same precision (status equal; ``u``, ``delta_hat``, ``J`` within :data:`PIL_RTOL` of each
output's scale); then it measures flash, RAM, the step's stack (call graph and painted) and the exact
instructions per step, with and without the MES update, and of the controller alone.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from typing import Dict, Optional, Sequence

import numpy as np

from ....codegen import runtime as cruntime
from ....codegen.render import render
from ....errors import CodegenError
from ..replay import OP_STEP, OP_STEP_YD, Replay, decode_outputs, encode_inputs, run_host, runtime_sources

__all__ = ["pil_available", "pil_report", "compare", "PIL_RTOL"]

#: Target against host (float builds): relative to each output's scale.
PIL_RTOL = 1e-5


def pil_available() -> bool:
    """The cross compiler, binutils and QEMU are on PATH."""
    from . import qemu as pil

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


def compare(target: Replay, host: Replay) -> Dict[str, float]:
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
    from . import qemu as pil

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
            name, lay = runtime_sources(result, real, folder)
            from ..sampled import config_array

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
            cmp_ = compare(target, host)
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
    src = render("pil_controller_only.c", name=name, rt=rt, ref=ref, N=N)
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
    from . import qemu as pil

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
