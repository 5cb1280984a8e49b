"""Shared pieces of the benchmark sections: timing, child processes, the machine, tables.

Nothing here imports :mod:`esiac_sym`: the pipeline section measures that
import in a fresh interpreter, and ``python -m benchmarks`` must not pay for
it before the first measurement.
"""

from __future__ import annotations

import os
import platform
import shutil
import statistics
import subprocess
import sys
import time
from dataclasses import dataclass, field
from typing import Callable, Dict, List, Optional, Sequence, Tuple

__all__ = ["ROOT", "EXAMPLES", "Table", "Section", "median", "timeit", "Child", "run_child", "machine",
           "fmt_time", "fmt_bytes", "verdict", "compiler_version", "design_once"]

#: The repository root (benchmarks/ lives in it).
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
#: The manipulator examples every section runs.
EXAMPLES = ("manipulator_time_varying", "manipulator_state_dependent")


@dataclass
class Table:
    """A markdown table: a caption line, a header and rows of cells (already formatted)."""

    caption: str
    header: Sequence[str]
    rows: List[Sequence[str]] = field(default_factory=list)

    def markdown(self) -> str:
        out = [f"**{self.caption}**", "", "| " + " | ".join(self.header) + " |",
               "|" + "|".join("---" for _ in self.header) + "|"]
        out += ["| " + " | ".join(str(c) for c in row) + " |" for row in self.rows]
        return "\n".join(out)


@dataclass
class Section:
    """The result of one benchmark section, as BENCHMARKS.md prints it."""

    number: int
    title: str
    method: str
    reference: str
    tables: List[Table] = field(default_factory=list)
    verdicts: List[str] = field(default_factory=list)
    notes: List[str] = field(default_factory=list)
    memory: List[Sequence[str]] = field(default_factory=list)  # rows for section 5: what, measure, value
    data: dict = field(default_factory=dict)
    seconds: float = 0.0


def median(values: Sequence[float]) -> float:
    return float(statistics.median(values))


def timeit(fn: Callable[[], object], number: int, repeat: int) -> Tuple[float, List[float]]:
    """Median seconds per call of ``fn`` over ``repeat`` runs of ``number`` calls, and every run's figure."""
    runs = []
    for _ in range(repeat):
        t = time.perf_counter()
        for _ in range(number):
            fn()
        runs.append((time.perf_counter() - t) / number)
    return median(runs), runs


@dataclass(frozen=True)
class Child:
    """A finished child process: wall seconds, peak resident memory (KiB), output."""

    wall: float
    maxrss_kib: int
    stdout: str
    stderr: str
    returncode: int


def run_child(argv: Sequence[str], cwd: Optional[str] = None) -> Child:
    """Run ``argv`` to completion: its own wall time and peak RSS (``os.wait4``, not a maximum over children)."""
    t = time.perf_counter()
    out_path = os.path.join(_tmp(), f"esiac_bench_{os.getpid()}_{time.monotonic_ns()}")
    with open(out_path + ".out", "w+") as fo, open(out_path + ".err", "w+") as fe:
        proc = subprocess.Popen(list(argv), cwd=cwd or ROOT, stdout=fo, stderr=fe, text=True)
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t
        proc.returncode = os.waitstatus_to_exitcode(status)
        fo.seek(0)
        fe.seek(0)
        out, err = fo.read(), fe.read()
    for ext in (".out", ".err"):
        os.unlink(out_path + ext)
    return Child(wall=wall, maxrss_kib=int(usage.ru_maxrss), stdout=out, stderr=err, returncode=proc.returncode)


def design_once(model: str, out: str) -> Child:
    """``esiac-design MODEL --out OUT --force`` as a child process (the installed script, else ``-m``), checked."""
    exe = os.path.join(os.path.dirname(sys.executable), "esiac-design")
    cli = [exe] if os.path.exists(exe) else [sys.executable, "-m", "esiac_cli.main"]
    child = run_child([*cli, model, "--out", out, "--force"])
    if child.returncode != 0:
        raise RuntimeError(f"esiac-design {model} failed: {child.stderr.strip()[-500:]}")
    return child


def _tmp() -> str:
    import tempfile

    return tempfile.gettempdir()


def compiler_version(cc: str) -> str:
    if not shutil.which(cc):
        return "not installed"
    out = subprocess.run([cc, "--version"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True).stdout
    return out.splitlines()[0].strip() if out else cc


def machine() -> Dict[str, str]:
    """CPU model, cores, memory, OS and the versions that matter for the figures."""
    cpu = platform.processor() or "unknown"
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    mem = ""
    try:
        with open("/proc/meminfo", encoding="utf-8") as fh:
            kib = int(fh.readline().split()[1])
            mem = f"{kib / 2 ** 20:.1f} GiB"
    except (OSError, ValueError, IndexError):
        pass
    import casadi
    import numpy
    import scipy

    return {
        "CPU": cpu,
        "cores": str(os.cpu_count()),
        "memory": mem,
        "OS": f"{platform.system()} {platform.release()}",
        "Python": platform.python_version(),
        "CasADi": casadi.__version__,
        "NumPy": numpy.__version__,
        "SciPy": scipy.__version__,
        "gcc": compiler_version("gcc"),
        "clang": compiler_version("clang"),
    }


def fmt_time(seconds: float) -> str:
    """Seconds in the unit that reads best (ns, us, ms, s), three significant digits."""
    if seconds != seconds:
        return "n/a"
    for unit, scale in (("s", 1.0), ("ms", 1e-3), ("us", 1e-6), ("ns", 1e-9)):
        if abs(seconds) >= scale or unit == "ns":
            return f"{seconds / scale:.3g} {unit}"
    return f"{seconds:.3g} s"  # pragma: no cover


def fmt_bytes(n: float) -> str:
    for unit, scale in (("GiB", 2 ** 30), ("MiB", 2 ** 20), ("KiB", 2 ** 10)):
        if n >= scale:
            return f"{n / scale:.1f} {unit}"
    return f"{int(n)} B"


def verdict(ok: bool) -> str:
    return "met" if ok else "**missed**"


def python() -> str:
    """The interpreter running the benchmarks (the children use the same one)."""
    return sys.executable
