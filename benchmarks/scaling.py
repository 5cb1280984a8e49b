"""Section 2: scaling with the arm's size, planar n-link manipulators n = 2 .. 8.

Per n, in a fresh interpreter (``benchmarks/_driver.py scaling``): the arm
built by ``es.library.planar_manipulator`` (mechanical form, recursive
Newton-Euler inverse dynamics), linearized, designed (Case 1, K = 1), its C
generated; and, for contrast, the same ``f``, ``g`` as a plain ``System``
(``H^-1`` symbolic, the controller through ``A^-1``). Then both controllers
are compiled (gcc -O2) and timed in one harness (:mod:`benchmarks.charness`).
"""

from __future__ import annotations

import json
import math
import os
import shutil
import sys
import tempfile
import time
from typing import Dict

import numpy as np

from . import charness
from ._common import Section, Table, median, run_child, verdict

__all__ = ["run", "growth_exponent"]

TARGET_DESIGN_S = 10.0
TARGET_CALL_S = 2e-6


def growth_exponent(ns, values) -> float:
    """Least-squares slope of log(value) against log(n): cost ~ n^slope."""
    x, y = np.log(np.asarray(ns, float)), np.log(np.maximum(np.asarray(values, float), 1e-300))
    return float(np.polyfit(x, y, 1)[0])


def _inputs(n: int, points: int, rng) -> np.ndarray:
    x = np.hstack([rng.uniform(-math.pi, math.pi, (points, n)), rng.uniform(-10, 10, (points, n))])
    yd = rng.uniform(-1.0, 1.0, (points, 3 * n))
    dh = rng.uniform(-1.0, 1.0, (points, n))
    return np.hstack([x, yd, dh])


def run(quick: bool = False) -> Section:
    t0 = time.perf_counter()
    ns = list(range(2, 7 if quick else 9))
    points, calls, runs = 500, (50_000 if quick else 200_000), (3 if quick else 5)
    driver = os.path.join(os.path.dirname(os.path.abspath(__file__)), "_driver.py")
    sec = Section(2, "Scaling with the model's size: planar n-link arms",
                  method=("Per n a fresh interpreter builds `es.library.planar_manipulator(n)` (uniform 1 kg, 1 m "
                          "links; mechanical form with recursive Newton-Euler inverse dynamics), linearizes it, "
                          "designs Case 1 with K = 1 and generates the C (wall time from spawn, by stage). For "
                          "contrast the same f, g as a plain `System` (no mechanical form: H^-1 symbolic in f and g, "
                          "the controller through A^-1). Both controllers compiled with gcc -O2 and timed in one "
                          f"harness: {calls:.0e} calls per run, {runs} runs, inputs cycling through {points} random "
                          "points; medians."),
                  reference=(f"Target: a 6-link arm designed in at most {TARGET_DESIGN_S:g} s, its controller at most "
                             f"{TARGET_CALL_S * 1e6:g} us per call."))
    tab = Table("Per n (mechanical form; plain System with symbolic H^-1 in the last columns)",
                ["n", "design process (s)", "linearization (s)", "design (s)", "codegen (s)", "C size (KiB)",
                 "C lines", "controller ops", "sin/cos angles", "compile -O2 (s)", "controller ns/call",
                 "stack (B)", "peak RSS (MiB)", "plain: ops", "plain: design (s)", "plain: ns/call"])
    data: Dict[int, dict] = {}
    work = tempfile.mkdtemp(prefix="esiac_bench_scale_")
    rng = np.random.default_rng(5)
    try:
        for n in ns:
            out, sym = os.path.join(work, f"arm{n}"), os.path.join(work, f"sym{n}")
            child = run_child([sys.executable, driver, "scaling", str(n), out, sym])
            if child.returncode != 0:
                raise RuntimeError(f"scaling driver n={n} failed: {child.stderr.strip()[-800:]}")
            rec = json.loads(child.stdout.strip().splitlines()[-1])
            rec["wall"] = child.wall
            # the design process without the contrast design (which runs after it in the same child)
            sym_s = rec["symbolic_inverse"]["design_s"] + rec["symbolic_inverse"]["codegen_s"]
            rec["design_process_s"] = child.wall - sym_s
            srcs = [os.path.join(out, f"arm{n}.c"), os.path.join(sym, f"sym{n}.c")]
            t = time.perf_counter()
            from esiac_sym.codegen import build as cbuild

            cbuild.compile_sources([srcs[0]], os.path.join(work, f"arm{n}.o"), "gcc", ["-O2"], [out],
                                   compile_only=True)
            rec["compile_s"] = time.perf_counter() - t
            nin = 2 * n + 3 * n + n
            variants = [charness.copy_variant("controller", nin),
                        charness.generated_variant("mechanical", "controller", f"arm{n}_controller", f"arm{n}.h",
                                                   (2 * n, 3 * n, n), (n,)),
                        charness.generated_variant("symbolic", "controller", f"sym{n}_controller", f"sym{n}.h",
                                                   (2 * n, 3 * n, n), (n,))]
            times, outs = charness.run_harness(os.path.join(work, f"h{n}"), variants,
                                               {"controller": _inputs(n, points, rng)}, srcs, [out, sym], "gcc",
                                               ["-O2"], points, calls, runs)
            rec["ns"] = {k: median(v) for k, v in times.items()}
            rec["agree"] = float((np.abs(outs["mechanical"] - outs["symbolic"])
                                  / np.maximum(1.0, np.abs(outs["symbolic"]))).max())
            su = charness.stack_usage(srcs[0], os.path.join(work, f"su{n}"), "gcc", ["-O2"], [out])
            rec["stack"] = sum(v for k, v in su.items() if "casadi_f0" in k) + su.get(f"arm{n}_controller", 0)
            data[n] = rec
            st = rec["stages"]
            tab.rows.append([str(n), f"{rec['design_process_s']:.2f}", f"{st['linearization']:.3f}",
                             f"{st['design (incl. its linearization)']:.3f}", f"{st['code generation']:.3f}",
                             f"{rec['c_bytes'] / 1024:.0f}", str(rec["c_lines"]), str(rec["ops_generated"]),
                             str(rec["angles"]), f"{rec['compile_s']:.2f}", f"{rec['ns']['mechanical']:.0f}",
                             str(rec["stack"]), f"{rec['maxrss_kib'] / 1024:.0f}",
                             str(rec["symbolic_inverse"]["ops_generated"]),
                             f"{rec['symbolic_inverse']['design_s']:.2f}", f"{rec['ns']['symbolic']:.0f}"])
            sec.memory.append([f"arm{n}: design process", "peak RSS (getrusage in the child; includes the contrast "
                               "design)", f"{rec['maxrss_kib'] / 1024:.0f} MiB"])
            sec.memory.append([f"arm{n}: generated controller", "stack, gcc -O2 -fstack-usage; work arrays",
                               f"{rec['stack']} B; sz_w {rec['sz_w']} scalars (none allocated: CasADi uses locals)"])
    finally:
        shutil.rmtree(work, ignore_errors=True)
    sec.tables.append(tab)
    grow = Table("Growth with n: least-squares exponent p of cost ~ n^p over the n above", ["cost", "p", "why"])
    ks = sorted(data)
    g_ops = growth_exponent(ks, [data[k]["ops_generated"] for k in ks])
    g_ns = growth_exponent(ks, [data[k]["ns"]["mechanical"] for k in ks])
    g_sym = growth_exponent(ks, [data[k]["symbolic_inverse"]["ops_generated"] for k in ks])
    g_sym_ns = growth_exponent(ks, [data[k]["ns"]["symbolic"] for k in ks])
    g_lin = growth_exponent(ks, [data[k]["stages"]["linearization"] for k in ks])
    g_f = growth_exponent(ks, [data[k]["f_ops"] for k in ks])
    g_c = growth_exponent(ks, [data[k]["c_bytes"] for k in ks])
    steps = sorted({data[b]["ops_generated"] - data[a]["ops_generated"] for a, b in zip(ks, ks[1:])})
    step_text = (f"exactly {steps[0]} more per link: O(n)" if len(steps) == 1 else
                 f"{steps[0]} to {steps[-1]} more per link")
    grow.rows += [
        ["controller ops (mechanical)", f"{g_ops:.2f}", f"recursive Newton-Euler, one sin/cos pair per joint; "
         f"{step_text} (the fitted p exceeds 1 only through the constant part)"],
        ["controller ns/call (mechanical)", f"{g_ns:.2f}", "follows the operations plus n sincos calls"],
        ["C size (mechanical)", f"{g_c:.2f}", "the controller plus the rest of the file (per-function boilerplate)"],
        ["f (forward dynamics, H^-1 symbolic) ops", f"{g_f:.2f}", "CasADi's symbolic solve of H (dense n x n "
         "elimination: ~n^3 operations, each entry of H itself a sum over links)"],
        ["linearization time", f"{g_lin:.2f}", "Lie derivatives of the mechanical form and sampled checks; "
         "dominated by fixed costs at these sizes"],
        ["controller ops (plain System, symbolic H^-1)", f"{g_sym:.2f}", "A = H^-1 and b = -H^-1 (C q' + G) are "
         "symbolic eliminations, and u = A^-1 (v - b - rho) solves with that A symbolically again"],
        ["controller ns/call (plain System)", f"{g_sym_ns:.2f}", "follows its operations"],
    ]
    sec.tables.append(grow)
    if 6 in data:
        d6 = data[6]
        ok_d = d6["design_process_s"] <= TARGET_DESIGN_S
        ok_c = d6["ns"]["mechanical"] * 1e-9 <= TARGET_CALL_S
        sec.verdicts.append(f"6-link arm designed (process start to C written) in {d6['design_process_s']:.2f} s; "
                            f"target <= {TARGET_DESIGN_S:g} s: {verdict(ok_d)}")
        sec.verdicts.append(f"6-link controller {d6['ns']['mechanical']:.0f} ns per call (gcc -O2); target <= "
                            f"{TARGET_CALL_S * 1e9:.0f} ns: {verdict(ok_c)} (plain System with symbolic H^-1: "
                            f"{d6['ns']['symbolic']:.0f} ns, {d6['symbolic_inverse']['ops_generated']} ops against "
                            f"{d6['ops_generated']})")
    worst = max(data[k]["agree"] for k in ks)
    sec.notes.append(f"The two controllers agree at every timed point to {worst:.1e} (max |a - b| / max(1, |b|)).")
    sec.data = {str(k): v for k, v in data.items()}
    sec.seconds = time.perf_counter() - t0
    return sec
