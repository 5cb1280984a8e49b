"""Section 9: the runtime (issue 14) on the host and on the Cortex-M4F, and the sampling limit of eq. case2.

* Host: ``<name>_esiac_step`` per call (gcc -O2, the generated flags) without the MES update (samples inside a
  cycle) and with it (the configuration's ``T_s = t_f``: every call ends a cycle), against the bare
  ``<name>_controller_eval`` and the reference plus the controller (what a program calls per sample without
  the runtime), all on the states of a host sampled run of the ``paper`` scenario, median of 7 runs of one
  C timing loop each (clock_gettime, the same process);
* Cortex-M4F (QEMU ``mps2-an386``, arm-none-eabi-gcc -O2, newlib nano): :func:`esiac_sym.verify.targets.pil.measure.pil_report`
  for both examples, float and double: flash, RAM, stack and exact instructions per step (instructions, not
  cycles);
* the sampled run of the state-dependent ``paper`` scenario (eq. case2 with the exact sign) at several T_s:
  where it diverges (the example's ``Design.sample_period`` comment cites this).
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
import tempfile
import time

import numpy as np

from ._common import EXAMPLES, Section, Table, median, verdict
from .ccode import design_example

__all__ = ["run", "TARGET_HOST_RATIO", "PERIODS"]

TARGET_HOST_RATIO = 1.5
PERIODS = (1e-3, 5e-4, 2.5e-4, 2e-4, 1.25e-4, 1e-4)


def _recorded(res, extra: int = 40):
    """States of a host sampled run of ``paper`` (a cycle and ``extra`` samples), as the runtime's inputs."""
    from esiac_sym.verify.targets import replay as target

    return target.recorded_ops(res, [s for s in res.spec.scenarios if s.name == "paper"][0], extra)[:2]


_TIMER = r"""#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <time.h>
#include "@N@_esiac.h"
static double now(void) { struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t); return t.tv_sec + 1e-9 * t.tv_nsec; }
int main(int argc, char** argv) {
  static double X[@M@][@NX@];
  static @N@_esiac_config cfg, every;
  static @N@_esiac_ctx ctx;
  double u[@NU@], yd[@NYD@], d[@ND@] = {0}, t[1], best, sink = 0;
  int i, r, m = @M@, reps = 7;
  FILE* f = fopen(argv[1], "rb");
  (void)argc;
  if (!f || fread(X, sizeof X, 1, f) != 1) return 2;
  @N@_esiac_config_default(&cfg);
  every = cfg;
  every.T_s = @TF@; /* every call ends a cycle: the MES update each time */
  for (r = 0; r < reps; ++r) {
    double t0;
    @N@_esiac_init(&ctx, &cfg);
    t0 = now();
    for (i = 0; i < m; ++i) { @N@_esiac_step(&ctx, i * cfg.T_s, X[i], NULL, u); sink += u[0]; }
    printf("step %.6g\n", (now() - t0) / m);
    @N@_esiac_init(&ctx, &every);
    t0 = now();
    for (i = 0; i < m; ++i) { @N@_esiac_step(&ctx, i * cfg.T_s, X[i], NULL, u); sink += u[0]; }
    printf("update %.6g\n", (now() - t0) / m);
    t0 = now();
    for (i = 0; i < m; ++i) { t[0] = i * cfg.T_s; @N@_reference_eval(t, yd); @N@_controller_eval(X[i], yd, d, u); sink += u[0]; }
    printf("refctrl %.6g\n", (now() - t0) / m);
    @N@_reference_eval(t, yd);
    t0 = now();
    for (i = 0; i < m; ++i) { @N@_controller_eval(X[i], yd, d, u); sink += u[0]; }
    printf("ctrl %.6g\n", (now() - t0) / m);
  }
  best = sink;
  return best == 12345.678 ? 1 : 0;
}
"""


def _host(res, ops, work: str) -> dict:
    from esiac_sym.codegen import runtime as cruntime
    from esiac_sym.codegen.build import compiler_flags
    from esiac_sym.codegen.generate import generate

    name = res.system.name
    lay = cruntime.runtime_layout(res)
    m = min(len(ops), lay.samples - 1, 4000)  # inside one cycle: no update in the first timing
    X = np.array([o[2] for o in ops[:m]], dtype=np.float64)
    for k, v in generate(res, "double").items():
        if k.endswith((".c", ".h")) and not k.startswith("example_"):
            with open(os.path.join(work, k), "w", encoding="utf-8") as fh:
                fh.write(v)
    src = _TIMER
    for k, v in {"@N@": name, "@M@": str(m), "@NX@": str(lay.nx), "@NU@": str(lay.nu), "@NYD@": str(lay.nyd),
                 "@ND@": str(lay.ndelta), "@TF@": repr(lay.t_f)}.items():
        src = src.replace(k, v)
    with open(os.path.join(work, "timer.c"), "w", encoding="utf-8") as fh:
        fh.write(src)
    X.tofile(os.path.join(work, "X.bin"))
    exe = os.path.join(work, "timer")
    subprocess.run(["gcc", *compiler_flags("double", "-O2"), "-I", work, "-o", exe, os.path.join(work, "timer.c"),
                    os.path.join(work, f"{name}.c"), os.path.join(work, f"{name}_esiac.c"), "-lm"], check=True)
    out = subprocess.run([exe, os.path.join(work, "X.bin")], stdout=subprocess.PIPE, text=True, check=True).stdout
    runs: dict = {}
    for line in out.split("\n"):
        if line:
            k, v = line.split()
            runs.setdefault(k, []).append(float(v))
    return {k: median(v) for k, v in runs.items()}


def _periods(res) -> list:
    from esiac_sym.verify.closed_loop import scenario_design
    from esiac_sym.verify.targets.sampled import run_sampled
    from esiac_sym.verify.simulate import Simulator

    sc0 = [s for s in res.spec.scenarios if s.name == "paper"][0]
    des = scenario_design(res, sc0)
    sim = Simulator(des, sc0).run(2, False)
    rows = []
    for T_s in PERIODS:
        sm = run_sampled(des, dataclasses.replace(sc0, sample_period=T_s), sim, iterations=2)
        rows.append((T_s, sm, sim))
    return rows


def run(quick: bool = False) -> Section:
    from esiac_sym.verify.targets.pil import measure as pil_measure

    t0 = time.perf_counter()
    sec = Section(9, "The runtime on the host and on a Cortex-M4F (issue 14)",
                  "host: `<name>_esiac_step` per call, gcc -O2, on the recorded states of a host sampled run of "
                  "`paper` (median of 7 runs of one timing loop); Cortex-M4F: the float and double runtime "
                  "cross-compiled (arm-none-eabi-gcc -O2, newlib nano) and run on QEMU's mps2-an386 board on a "
                  "cycle of those states and 40 samples more, instructions counted exactly per call by a QEMU "
                  "plugin (instructions, not cycles); the state-dependent law sampled at several T_s.",
                  "the bare generated controller (and the reference plus the controller) in the same process; "
                  f"targets: host step without update <= {TARGET_HOST_RATIO:g}x the controller; Cortex-M4F float "
                  "controller <= 300 instructions, step <= 1.2x the controller, flash < 16 KiB, RAM < 1 KiB.")
    host = Table("Host, ns per call (gcc -O2, x86-64)", ["model", "controller", "reference + controller",
                                                         "step, no update", "step, with update",
                                                         "step / controller", "step / (ref. + ctrl.)"])
    pil = Table("Cortex-M4F (QEMU mps2-an386): instructions per call (median, min-max) and memory",
                ["model", "build", "controller", "ref. + ctrl.", "step, no update", "step, update",
                 "step / ctrl.", "flash B (runtime + libm/libgcc)", "RAM B (context + worst stack)",
                 "stack B (call graph / painted)", "target = host"])
    ratios = []
    have_pil = pil_measure.pil_available()
    for name in EXAMPLES:
        res = design_example(name)
        des, ops = _recorded(res)
        with tempfile.TemporaryDirectory(prefix="esiac_bench_rt_") as work:
            h = _host(des, ops, work)
        ratios.append(h["step"] / h["ctrl"])
        host.rows.append([name, f"{h['ctrl'] * 1e9:.0f}", f"{h['refctrl'] * 1e9:.0f}", f"{h['step'] * 1e9:.0f}",
                          f"{h['update'] * 1e9:.0f}", f"{h['step'] / h['ctrl']:.2f}", f"{h['step'] / h['refctrl']:.2f}"])
        if not have_pil:
            continue
        rep = pil_measure.pil_report(des, ops)
        for real in ("float", "double"):
            r = rep[real]

            def ins(d):
                return f"{d['median']:.0f} ({d['min']:.0f}-{d['max']:.0f})" if d else "n/a"
            c = r["instructions_per_controller_call"]["median"]
            pil.rows.append([name, real, ins(r["instructions_per_controller_call"]),
                             ins(r["instructions_per_reference_and_controller_call"]),
                             ins(r["instructions_per_step"]), ins(r["instructions_per_step_with_update"]),
                             f"{r['instructions_per_step']['median'] / c:.2f}",
                             f"{r['flash_bytes_runtime_symbols'] + r['flash_bytes_libm_and_libgcc']} "
                             f"({r['flash_bytes_runtime_symbols']} + {r['flash_bytes_libm_and_libgcc']})",
                             f"{r['ram_bytes_runtime']} ({r['context_bytes']} + "
                             f"{max(r['stack_bytes_call_graph'], r['stack_bytes_painted'] or 0)})",
                             f"{r['stack_bytes_call_graph']} / {r['stack_bytes_painted']}",
                             f"{max(r['versus_host'][k] for k in ('u', 'delta_hat', 'J')):.2g} "
                             f"({'pass' if r['versus_host']['passed'] else 'FAIL'})"])
            if real == "float":
                flash = r["flash_bytes_runtime_symbols"] + r["flash_bytes_libm_and_libgcc"]
                step_ratio = r["instructions_per_step"]["median"] / c
                sec.verdicts += [
                    f"{name}, float controller on the Cortex-M4F: {c:.0f} instructions per call (goal <= 300): "
                    f"{verdict(c <= 300)}",
                    f"{name}, float step without update: {step_ratio:.2f}x the controller, "
                    f"{r['step_over_reference_and_controller']:.2f}x the reference plus the controller (goal <= 1.2x "
                    f"the controller): {verdict(step_ratio <= 1.2)}",
                    f"{name}, float runtime: {flash} B flash, {r['ram_bytes_runtime']} B RAM (goals < 16384, < 1024): "
                    f"{verdict(flash < 16384 and r['ram_bytes_runtime'] < 1024)}"]
        sec.data.setdefault("pil", {})[name] = rep
    sec.tables += [host] + ([pil] if have_pil else [])
    sec.verdicts.insert(0, f"host step without the MES update: {', '.join(f'{v:.2f}x' for v in ratios)} the "
                           f"controller (target <= {TARGET_HOST_RATIO:g}x): {verdict(max(ratios) <= TARGET_HOST_RATIO)}")
    if not have_pil:
        sec.notes.append("arm-none-eabi-gcc / qemu-system-arm not installed: the Cortex-M4F table was not measured")
    per = Table("The state-dependent `paper` scenario (eq. case2, exact sign) sampled: J of the first two cycles",
                ["T_s", "J_0 sampled", "J_1 sampled", "J_0 continuous", "outcome"])
    for T_s, sm, sim in _periods(design_example("manipulator_state_dependent")):
        out = "diverged in cycle 0" if sm.fault else ("tracks" if abs(sm.J[0] / sim.J[0] - 1) < 0.01 else
                                                      "bounded, J far above the continuous run's")
        per.rows.append([f"{T_s:g}", *(f"{sm.J[i]:.4g}" if i < sm.iterations else "-" for i in range(2)),
                         f"{sim.J[0]:.4g}", out])
    sec.tables.append(per)
    sec.notes.append("eq. case2's robust term with L = G is a gain of about |G|^2 = 2.2e4 1/s on the switching "
                     "function: a sampled implementation needs a short T_s (the state-dependent example's "
                     "Design.sample_period is 1e-4 because of this table; `at_rest` needs 5e-5)")
    sec.seconds = time.perf_counter() - t0
    return sec
