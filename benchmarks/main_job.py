"""Section 8: the main job, `esiac-design examples/manipulator_*.py --verify`, wall time (issue 13, target 1).

The README's main job run as a user runs it (a child process, both example files, every scenario, the
software-in-the-loop twin, the analyses, reports and figures), in a scratch copy of the examples so that the
repository's `generated/` and `reports/` are not touched: with an empty compile cache (a first run, every
closed loop compiled) and with the cache that run left (a second run of the unchanged designs). The outputs of
the two runs are compared byte for byte, and the warm run must add nothing to the cache.
"""

from __future__ import annotations

import filecmp
import os
import shutil
import subprocess
import sys
import tempfile
import time

from ._common import ROOT, Section, Table, median, verdict

__all__ = ["run", "TARGET_S"]

TARGET_S = 10.0


def _tree(folder: str) -> list:
    out = []
    for base, _, files in os.walk(folder):
        out += [os.path.relpath(os.path.join(base, f), folder) for f in files]
    return sorted(out)


def _job(work: str, cache: str) -> float:
    env = dict(os.environ, ESIAC_CACHE_DIR=cache)
    exe = os.path.join(os.path.dirname(sys.executable), "esiac-design")
    cmd = [exe] if os.path.exists(exe) else [sys.executable, "-m", "cli.main"]
    t = time.perf_counter()
    proc = subprocess.run(cmd + ["examples/manipulator_state_dependent.py", "examples/manipulator_time_varying.py",
                                 "--verify"], cwd=work, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                          text=True, check=False)
    wall = time.perf_counter() - t
    if proc.returncode != 0:
        raise RuntimeError(f"main job failed (exit {proc.returncode}): {proc.stderr[-500:]}")
    return wall


def run(quick: bool = False) -> Section:
    t0 = time.perf_counter()
    reps = 1 if quick else 3
    sec = Section(8, "The main job: `esiac-design examples/manipulator_*.py --verify`, wall time (issue 13)",
                  f"the README's main job as a child process in a scratch copy of `examples/`, {reps} runs each with "
                  "an empty compile cache (`ESIAC_CACHE_DIR` a new folder: every closed loop and the software-in-"
                  "the-loop libraries compiled) and with the cache of the previous run; median wall time from spawn "
                  "to exit. The outputs of a cold and a warm run are compared file by file.",
                  f"Target: at most {TARGET_S:g} s wall on 2 cores for both examples designed, generated and "
                  "verified (every scenario, SIL included), every reported figure unchanged.")
    scratch = tempfile.mkdtemp(prefix="esiac_bench_job_")
    try:
        cold, warm, added = [], [], []
        work = {}
        for kind in ("cold", "warm"):
            work[kind] = os.path.join(scratch, kind)
            shutil.copytree(os.path.join(ROOT, "examples"), os.path.join(work[kind], "examples"))
        for i in range(reps):
            cache = os.path.join(scratch, f"cache{i}")
            cold.append(_job(work["cold"], cache))
            before = set(os.listdir(cache))
            warm.append(_job(work["warm"], cache))
            added.append(len(set(os.listdir(cache)) - before))
        same, differ = [], []
        for sub in ("generated", "reports"):
            a, b = os.path.join(work["cold"], sub), os.path.join(work["warm"], sub)
            for rel in _tree(a):
                if rel.endswith("timing.json"):  # wall times by definition
                    continue
                (same if os.path.exists(os.path.join(b, rel)) and
                 filecmp.cmp(os.path.join(a, rel), os.path.join(b, rel), shallow=False) else differ).append(rel)
        tab = Table("Main job wall time (s)", ["compile cache", "median", "min .. max", "libraries compiled"])
        tab.rows.append(["empty (first run)", f"{median(cold):.2f}", f"{min(cold):.2f} .. {max(cold):.2f}",
                         "all"])
        tab.rows.append(["from the previous run", f"{median(warm):.2f}", f"{min(warm):.2f} .. {max(warm):.2f}",
                         f"{max(added)}"])
        sec.tables.append(tab)
        sec.verdicts.append(f"main job {median(cold):.2f} s with an empty compile cache, {median(warm):.2f} s with "
                            f"the previous run's (it compiled {max(added)} libraries); target <= {TARGET_S:g} s: "
                            f"{verdict(median(cold) <= TARGET_S)} (first run), "
                            f"{verdict(median(warm) <= TARGET_S)} (second run)")
        sec.notes.append(f"{len(same)} output files of the cold and the warm run are byte-identical"
                         + (f"; differing: {', '.join(differ)}" if differ else " (timing.json left out)") + ".")
        sec.data = {"cold": cold, "warm": warm, "added": added, "differ": differ}
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    sec.seconds = time.perf_counter() - t0
    return sec
