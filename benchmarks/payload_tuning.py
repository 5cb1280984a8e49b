"""Section 12: tuning over the prior on the Panda payload (issue 28): ``esiac-design examples/panda_payload.py
--tune-mes --no-write`` in a child process, wall clock from spawn to exit, and what the tuner printed (its own time,
its closed-loop runs, its proposal's score over the plants drawn from the prior).
"""

from __future__ import annotations

import os
import re
import sys
import time

from ._common import ROOT, Section, Table, median, run_child, verdict

__all__ = ["run", "TARGET_S"]

#: Issue 28: the tuner within 60 s for the Panda payload.
TARGET_S = 60.0


def run(quick: bool = False) -> Section:
    t0 = time.perf_counter()
    exe = os.path.join(os.path.dirname(sys.executable), "esiac-design")
    cli = [exe] if os.path.exists(exe) else [sys.executable, "-m", "esiac_cli.main"]
    reps = 1 if quick else 3
    rows, walls, tuner = [], [], []
    for i in range(reps):
        child = run_child([*cli, "panda_payload.py", "--tune-mes", "--no-write"], cwd=os.path.join(ROOT, "examples"))
        if child.returncode != 0:
            raise RuntimeError(f"--tune-mes failed: {child.stderr.strip()[-500:]}")
        m = re.search(r"(\d+) closed-loop runs in ([0-9.]+) s", child.stdout)
        score = re.search(r"score ([0-9.e+-]+): (meets|misses)", child.stdout)
        walls.append(child.wall)
        tuner.append(float(m.group(2)))
        rows.append([str(i + 1), f"{child.wall:.1f}", m.group(2), m.group(1),
                     f"{score.group(1)} ({score.group(2)})" if score else "n/a"])
    wall = median(walls)
    sec = Section(
        number=12, title="Tuning over the prior: the Panda payload (issue 28)",
        method="`esiac-design panda_payload.py --tune-mes --no-write` (in `examples/`) in a child process, wall clock "
               f"from spawn to exit, median of {reps}; the tuner's own time and closed-loop runs as it prints them "
               "(`es.tune_over_prior`: 5 plants drawn from the 0-5 kg prior, each from 3 starts, a grid of filtered "
               "ES stopped early on the hardest plant).",
        reference="Target (issue 28): the tuner within 60 s for the Panda payload.",
        tables=[Table("Runs", ["run", "process wall (s)", "tuner (s, as printed)", "closed-loop runs",
                               "score over the plants (<= 1 meets)"], rows)],
        verdicts=[f"Panda payload tuned over its prior in {wall:.1f} s (process; the tuner {median(tuner):.1f} s); "
                  f"target <= {TARGET_S:g} s: {verdict(wall <= TARGET_S)}"],
        notes=["The design model's CasADi runs (the MuJoCo plant's twin at each mass), not MuJoCo: a MuJoCo run of "
               "30 cycles costs about 5 s (`mujoco_run_wall_c` in reports/panda_payload/timing.json)."],
    )
    sec.seconds = time.perf_counter() - t0
    return sec
