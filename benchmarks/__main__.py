"""``python -m benchmarks``: run every section and rewrite BENCHMARKS.md.

Options: ``--quick`` (fewer repetitions and scenarios: a smoke run, printed
unless ``--out`` is given), ``--sections 1,3`` (a subset), ``--out PATH``.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import subprocess
import sys
import time

from . import SECTIONS
from ._common import ROOT, Section, Table, machine

__all__ = ["main", "render"]

_COMMAND = "python -m benchmarks"


def _git_state() -> str:
    try:
        head = subprocess.run(["git", "-C", ROOT, "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", ROOT, "status", "--porcelain", "--untracked-files=no", "--", ".",
                                ":(exclude)BENCHMARKS.md"], capture_output=True, text=True, check=True).stdout.strip()
        return head + (" with uncommitted changes in the work tree" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown (not a git checkout)"


def render(sections, mach: dict, total_s: float, command: str, commit: str, loads=None) -> str:
    """The text of BENCHMARKS.md."""
    out = ["# Benchmarks", "",
           f"Every figure below comes from one run of `{command}` (repository root; {total_s / 60:.1f} minutes in "
           f"all), at commit {commit}. Rerun it to refresh this file; `--quick` is a smoke run with fewer "
           "repetitions. Timings live here, never in the test suite (tests check correctness only).", "",
           "Medians over repeated runs; ratios are measured side by side in the same run. This 2-core virtual "
           "machine is shared and noisy" + (f" (1-minute load average {loads[0]:.2f} at the start of the run, "
                                            f"{loads[1]:.2f} at its end)" if loads else "")
           + ": read single figures to about 10-20 %, ratios measured in one process to better than that.", ""]
    mt = Table("Machine", ["", ""], [[k, v] for k, v in mach.items()])
    out += [mt.markdown(), ""]
    summary = Table("Targets (issues 5, 13, 14, 15 and 16)", ["section", "figure and verdict"])
    for s in sections:
        for v in s.verdicts:
            summary.rows.append([f"{s.number}. {s.title.split(':')[0]}", v])
    out += [summary.markdown(), ""]
    memory = []
    for s in sorted(sections, key=lambda s: s.number):
        memory += s.memory
        out += [f"## {s.number}. {s.title}", "", f"*How:* {s.method}", "", f"*Compared with:* {s.reference}", ""]
        for t in s.tables:
            out += [t.markdown(), ""]
        if s.verdicts:
            out += ["Verdicts:", ""] + [f"- {v}" for v in s.verdicts] + [""]
        if s.notes:
            out += ["Notes:", ""] + [f"- {n}" for n in s.notes] + [""]
        out += [f"*Section time: {s.seconds:.0f} s.*", ""]
    if memory:
        out += ["## 5. Peak memory", "",
                "*How:* the design processes' peak RSS from `wait4`/`getrusage` (CasADi's C++ heap included); "
                "the simulations' Python and NumPy allocations from `tracemalloc` (CasADi's heap is not traced by "
                "it); the generated code's work arrays from its manifest and its stack from `gcc -O2 "
                "-fstack-usage` (the static CasADi function and its public wrapper).", "",
                "*Compared with:* the hand-written C of section 3; no target is set.", "",
                Table("Peak memory", ["what", "measure", "value"], memory).markdown(), ""]
    return "\n".join(out).rstrip() + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog=_COMMAND, description="Run the benchmarks of issue 5 and write BENCHMARKS.md.")
    p.add_argument("--quick", action="store_true", help="fewer repetitions (smoke run); prints unless --out")
    p.add_argument("--sections", default="", help="comma-separated section numbers (default all: 1,2,3,4,6)")
    p.add_argument("--out", default=None, help="where to write (default BENCHMARKS.md in the repository root)")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    wanted = [int(v) for v in args.sections.split(",") if v.strip()] or list(SECTIONS)
    unknown = [w for w in wanted if w not in SECTIONS]
    if unknown:
        p.error(f"unknown sections {unknown}; choose from {sorted(SECTIONS)} (5 is assembled from the others)")
    t0 = time.perf_counter()
    load0 = os.getloadavg()[0]
    sections = []
    for number in wanted:
        mod = importlib.import_module(f"benchmarks.{SECTIONS[number]}")
        print(f"section {number}: {mod.__name__} ...", file=sys.stderr, flush=True)
        sec: Section = mod.run(quick=args.quick)
        print(f"section {number}: {sec.seconds:.0f} s; " + "; ".join(sec.verdicts), file=sys.stderr, flush=True)
        sections.append(sec)
    total = time.perf_counter() - t0
    command = _COMMAND + (" --quick" if args.quick else "") + (f" --sections {args.sections}" if args.sections else "")
    text = render(sections, machine(), total, command, _git_state(), (load0, os.getloadavg()[0]))
    out = args.out or (None if args.quick else os.path.join(ROOT, "BENCHMARKS.md"))
    if out is None:
        sys.stdout.write(text)
    else:
        tmp = out + ".tmp"
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.replace(tmp, out)
        print(f"wrote {out} ({total:.0f} s)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
