"""Section 1: the design pipeline, process start to artifacts written, per manipulator example.

``esiac-design examples/<name>.py --out TMP --force`` as a child process
(wall clock from spawn to exit, peak RSS from ``wait4``), alone and followed
by ``make CC=gcc`` in the output folder (the generated Makefile and its
default flags; the static library and the example program). The breakdown runs the same CLI
``main`` in a fresh interpreter with the design's stages wrapped in timers
(``benchmarks/_driver.py``).
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import tempfile
import time
from typing import Dict

from ._common import EXAMPLES, ROOT, Section, Table, design_once, median, run_child, verdict

__all__ = ["run", "TARGET_S", "TARGET_DESIGN_S"]

TARGET_S = 3.0
#: Issue 13: process start to C written, per example.
TARGET_DESIGN_S = 0.5
_STAGES = ("interpreter start", "imports", "model file", "linearization", "gains + Lyapunov",
           "controller, MES, cost", "code generation", "write files", "other (summary, record, exit)")


def _make_once(out: str):
    make = shutil.which("make")
    if make is None:
        return None
    run_child([make, "-s", "-C", out, "clean"])  # esiac-design rewrote the sources; make from scratch regardless
    child = run_child([make, "-s", "-C", out, "CC=gcc"])
    if child.returncode != 0:
        raise RuntimeError(f"make in {out} failed: {child.stderr.strip()[-500:]}")
    return child


def _breakdown(model: str, out: str) -> Dict[str, float]:
    driver = os.path.join(os.path.dirname(os.path.abspath(__file__)), "_driver.py")
    t_spawn = time.time()
    child = run_child([sys.executable, driver, "pipeline", model, out])
    if child.returncode != 0:
        raise RuntimeError(f"driver failed: {child.stderr.strip()[-500:]}")
    rec = json.loads(child.stdout.strip().splitlines()[-1])
    st = rec["stages"]
    inner = sum(v for k, v in st.items() if k not in ("imports", "cli total"))
    row = {k: st.get(k, 0.0) for k in _STAGES[1:-1]}
    row["interpreter start"] = max(0.0, rec["t_start_epoch"] - t_spawn)
    row["other (summary, record, exit)"] = max(0.0, child.wall - row["interpreter start"] - st["imports"] - inner)
    row["total (wall)"] = child.wall
    row["peak RSS"] = child.maxrss_kib
    row["heavy"] = rec.get("heavy_modules", [])
    return row


def _import_cost(module: str) -> float:
    driver = os.path.join(os.path.dirname(os.path.abspath(__file__)), "_driver.py")
    child = run_child([sys.executable, driver, "imports", module])
    if child.returncode != 0:
        return float("nan")
    return float(json.loads(child.stdout.strip().splitlines()[-1])["seconds"])


def run(quick: bool = False) -> Section:
    t0 = time.perf_counter()
    reps = 3 if quick else 7
    sec = Section(1, "Design pipeline: `esiac-design` from process start to artifacts written",
                  method=(f"`esiac-design examples/<name>.py --out TMP --force` as a child process, {reps} runs, "
                          "median wall time from spawn to exit (min and max beside it); then `make CC=gcc` in the "
                          "output folder (the generated Makefile's default flags, `-std=c99 -O2 -fno-math-errno` and "
                          "warnings; static library and example program). "
                          "The breakdown comes from the same CLI `main` run in a fresh interpreter "
                          "(`benchmarks/_driver.py`) with the design's stages wrapped in timers, medians of "
                          f"{reps} runs."),
                  reference=f"Target: at most {TARGET_S:g} s wall in all, design plus compile.")
    walls = Table("Wall time per example (s)", ["example", "design (codegen, no compile)", "compile (make)",
                                                "design + compile", "min .. max of design + compile",
                                                "peak RSS of esiac-design", "verdict"])
    breakdown = Table("Breakdown (median s)", ["stage", *EXAMPLES])
    cols = {}
    work = tempfile.mkdtemp(prefix="esiac_bench_pipe_")
    try:
        for name in EXAMPLES:
            model = os.path.join(ROOT, "examples", name + ".py")
            out = os.path.join(work, name)
            d, c, rss = [], [], []
            for _ in range(reps):
                child = design_once(model, out)
                d.append(child.wall)
                rss.append(child.maxrss_kib)
                mk = _make_once(out)
                c.append(mk.wall if mk else float("nan"))
            total = [a + b for a, b in zip(d, c)]
            ok = median(total) <= TARGET_S
            walls.rows.append([name, f"{median(d):.2f}", f"{median(c):.2f}", f"{median(total):.2f}",
                               f"{min(total):.2f} .. {max(total):.2f}", f"{max(rss) / 1024:.0f} MiB", verdict(ok)])
            sec.verdicts.append(f"{name}: design + compile {median(total):.2f} s (design {median(d):.2f} s, "
                                f"compile {median(c):.2f} s); target <= {TARGET_S:g} s: {verdict(ok)}")
            sec.verdicts.append(f"{name}: design, process start to C written, {median(d):.2f} s (min "
                                f"{min(d):.2f}); issue 13 target <= {TARGET_DESIGN_S:g} s: "
                                f"{verdict(median(d) <= TARGET_DESIGN_S)}")
            sec.memory.append([f"`esiac-design` {name}", "peak RSS of the process (wait4)", f"{max(rss) / 1024:.0f} MiB"])
            rows = [_breakdown(model, os.path.join(work, name + "_bd")) for _ in range(reps)]
            cols[name] = {k: median([r[k] for r in rows]) for k in rows[0] if k != "heavy"}
            sec.data[name] = {"design": d, "compile": c, "rss_kib": rss, "breakdown": cols[name],
                              "heavy": rows[0]["heavy"]}
        for stage in (*_STAGES, "total (wall)"):
            breakdown.rows.append([stage, *[f"{cols[n][stage]:.3f}" for n in EXAMPLES]])
        breakdown.rows.append(["compile (make, from the table above)",
                               *[f"{median(sec.data[n]['compile']):.3f}" for n in EXAMPLES]])
    finally:
        shutil.rmtree(work, ignore_errors=True)
    heavy = Table("Import cost of the heavy modules, each after `import esiac_sym` in a fresh interpreter "
                  "(median s), and whether `esiac-design` loads it",
                  ["module", "import time", "loaded by esiac-design (time-varying example)"])
    loaded = set(sec.data[EXAMPLES[0]].get("heavy", ()))
    imp = {}
    for mod in ("control", "scipy.optimize", "scipy.signal", "matplotlib.pyplot", "tqdm"):
        imp[mod] = median([_import_cost(mod) for _ in range(max(2, reps // 2))])
        heavy.rows.append([f"`{mod}`", f"{imp[mod]:.3f}", "yes" if mod in loaded else "no"])
    sec.tables += [walls, breakdown, heavy]
    sec.data["imports"] = imp
    lin = max(cols[n]["linearization"] for n in EXAMPLES)
    if "scipy.optimize" in loaded and imp["scipy.optimize"] > 0.2:
        sec.notes.append(f"Hot spot (core, reported to the lead): linearization takes {lin:.2f} s and loads "
                         f"`scipy.optimize` (import {imp['scipy.optimize']:.2f} s alone in a fresh interpreter) for "
                         "the L-BFGS-B local search of the domain checks.")
    lyap = max(cols[n]["gains + Lyapunov"] for n in EXAMPLES)
    if "control" in loaded:
        sec.notes.append(f"Hot spot (core, reported to the lead): `gains + Lyapunov` takes {lyap:.2f} s, and "
                         f"`import control` alone {imp['control']:.2f} s: `lyapunov_certificate` imports python-control "
                         "(which imports scipy.signal and matplotlib) for `control.lyap`; "
                         "`scipy.linalg.solve_continuous_lyapunov` solves the same equation with scipy.linalg, "
                         "already imported.")
    sec.seconds = time.perf_counter() - t0
    return sec
