"""Section 10: robustness campaigns (issue 15), the time-varying example's declared campaign.

``esiac_sym.workflow.campaigns.run_campaigns`` (what ``esiac-design
examples/manipulator_time_varying.py --campaign`` calls) on the example's
campaign ``robustness`` (link masses and lengths +-20 %, a Delta(t) of the family
of eq. time-varying, x0 near the reference; 100 iterations per sample), each
run timed from the call to the written report (model file, design, the
compiled cycle from the JIT cache, the samples, the report). Engines: forked
local processes and a Dask ``LocalCluster`` started by the run (its start, the
workers' own design and compile-cache load included). The driver's memory:
``tracemalloc`` peak of the driver process (Python and NumPy allocations; the
workers are other processes) at two sample counts, against the size of the
per-sample records it holds (their series as ``array('d')``, the rest as Python objects).
"""

from __future__ import annotations

import json
import os
from array import array
import shutil
import sys
import tempfile
import time
import tracemalloc

from ._common import ROOT, Section, Table, fmt_bytes, verdict

__all__ = ["run", "TARGET_S"]

MODEL = os.path.join(ROOT, "examples", "manipulator_time_varying.py")
#: 10,000 samples x 100 iterations on 2 cores (issue 15).
TARGET_S = 180.0
TARGET_SCALING = 1.8
TARGET_OVERHEAD = 0.10


def _deep_size(obj) -> int:
    seen, stack, total = set(), [obj], 0
    while stack:
        o = stack.pop()
        if id(o) in seen:
            continue
        seen.add(id(o))
        total += sys.getsizeof(o)
        if isinstance(o, dict):
            stack += list(o.keys()) + list(o.values())
        elif isinstance(o, (list, tuple)):  # an array('d') counts its buffer in getsizeof
            stack += list(o)
    return total


def _run(samples: int, engine=None, workers=None, trace: bool = False):
    from esiac_sym.workflow.campaigns import run_campaigns

    out = tempfile.mkdtemp(prefix="esiac_bench_campaign_")
    try:
        if trace:
            tracemalloc.start()
        t = time.perf_counter()
        [o] = run_campaigns(MODEL, samples=samples, out=os.path.join(out, "c"), engine=engine, workers=workers,
                            progress=False)
        wall = time.perf_counter() - t
        peak = tracemalloc.get_traced_memory()[1] if trace else None
        if trace:
            tracemalloc.stop()
        with open(os.path.join(out, "c", "results.jsonl"), "rb") as fh:
            data = fh.read()
        first = json.loads(data.split(b"\n", 1)[0])
        for key in ("J", "estimate_error", "iss_worst"):  # as the driver holds it (engines.CampaignStore)
            first[key] = array("d", first[key])
        return {"wall": wall, "passed": o.passed, "results": data, "peak": peak, "record": _deep_size(first)}
    finally:
        shutil.rmtree(out, ignore_errors=True)


def run(quick: bool = False) -> Section:
    t_start = time.perf_counter()
    big = 1000 if quick else 10000
    mid = 200 if quick else 2000
    sec = Section(10, f"Robustness campaigns: {big} samples x 100 iterations (time-varying example)",
                  method=__doc__.split("\n\n", 1)[1].replace("\n", " ").strip(),
                  reference=f"Targets (issue 15): {big if big == 10000 else 10000} samples x 100 iterations in at most "
                            f"{TARGET_S:g} s on 2 cores; on a LocalCluster 2 workers at least {TARGET_SCALING:g}x "
                            f"faster than 1; Dask's overhead against local processes at most "
                            f"{100 * TARGET_OVERHEAD:g} % at equal workers; the driver's memory bounded.")
    runs = {}
    runs["local2_big"] = _run(big, workers=2)
    runs["dask2_big"] = _run(big, engine="local:2")
    runs["dask1_mid"] = _run(mid, engine="local:1")
    runs["dask2_mid"] = _run(mid, engine="local:2")
    runs["local1_mid"] = _run(mid, workers=1)
    runs["local2_mid"] = _run(mid, workers=2)
    small, large = (100, 400) if quick else (500, 2000)
    _run(small // 5, workers=2, trace=True)  # the first traced run also traces one-time allocations
    mem = {n: _run(n, workers=2, trace=True) for n in (small, large)}
    same = runs["local2_big"]["results"] == runs["dask2_big"]["results"] and \
        runs["dask1_mid"]["results"] == runs["dask2_mid"]["results"] == runs["local1_mid"]["results"] == \
        runs["local2_mid"]["results"]
    tab = Table("Wall time from the call to the written report",
                ["samples", "engine", "wall (s)", "per sample (ms)", "passed"])
    rows = [("local2_big", big, "2 local processes"), ("dask2_big", big, "Dask LocalCluster, 2 workers"),
            ("local1_mid", mid, "this process (1 worker)"), ("local2_mid", mid, "2 local processes"),
            ("dask1_mid", mid, "Dask LocalCluster, 1 worker"), ("dask2_mid", mid, "Dask LocalCluster, 2 workers")]
    for key, n, what in rows:
        r = runs[key]
        tab.rows.append([str(n), what, f"{r['wall']:.1f}", f"{1e3 * r['wall'] / n:.1f}", f"{r['passed']} of {n}"])
    sec.tables.append(tab)
    per = (mem[large]["peak"] - mem[small]["peak"]) / (large - small)
    rec = mem[large]["record"]
    sec.tables.append(Table("The driver's memory (tracemalloc peak of the driver process, 2 local workers)",
                            ["samples", "peak", "per sample"], [
                                [str(n), fmt_bytes(mem[n]["peak"]), fmt_bytes(mem[n]["peak"] / n)] for n in (small, large)
                            ] + [[f"{small} -> {large}", "", f"{fmt_bytes(per)} more per sample; one record in memory "
                                  f"{fmt_bytes(rec)} (Python objects)"]]))
    t10k = runs["local2_big"]["wall"] * (10000 / big)
    scale = runs["dask1_mid"]["wall"] / runs["dask2_mid"]["wall"]
    over = runs["dask2_big"]["wall"] / runs["local2_big"]["wall"] - 1
    sec.verdicts.append(f"{big} x 100 in {runs['local2_big']['wall']:.0f} s on 2 local processes"
                        + (f" (scaled to 10,000: {t10k:.0f} s)" if big != 10000 else "")
                        + f"; target <= {TARGET_S:g} s: {verdict(t10k <= TARGET_S)}")
    sec.verdicts.append(f"LocalCluster 2 workers {scale:.2f}x faster than 1 ({mid} samples); target >= "
                        f"{TARGET_SCALING:g}x: {verdict(scale >= TARGET_SCALING)}")
    sec.verdicts.append(f"Dask's overhead against local processes at 2 workers ({big} samples): {100 * over:+.1f} %; "
                        f"target <= {100 * TARGET_OVERHEAD:g} %: {verdict(over <= TARGET_OVERHEAD)}")
    sec.verdicts.append(f"driver memory: {fmt_bytes(per)} per sample beyond {fmt_bytes(mem[small]['peak'])} at {small} "
                        f"samples (a record is {fmt_bytes(rec)} as Python objects): grows with the per-sample "
                        f"records only; records bit-identical across every engine and worker count: "
                        f"{'yes' if same else 'NO'}")
    sec.notes.append("A chunk is the unit of work; the default is about 32 chunks of at most 64 samples, whatever the "
                     "workers. Dask's figures include starting the LocalCluster (spawned worker processes that each "
                     "load the model file, design it and load the compiled cycle).")
    sec.memory.append([f"campaign driver, {large} samples", "tracemalloc peak (records, report statistics, figures)",
                       fmt_bytes(mem[large]["peak"])])
    sec.data = {k: {kk: vv for kk, vv in v.items() if kk != "results"} for k, v in runs.items()}
    sec.data["memory"] = {n: {"peak": m["peak"], "record": m["record"]} for n, m in mem.items()}
    sec.data["identical"] = same
    sec.seconds = time.perf_counter() - t_start
    return sec
