"""Verification stage: what a campaign needs (memory, disk) against what the machine has, checked before it runs.

A campaign keeps every sample's record in memory (the statistics and the report need them all) and writes each
twice at the end (the work folder's ``results.jsonl`` and the report's); a ``Grid`` of 1e12 points, or
``--samples 1000000000000``, would end in a ``MemoryError`` after minutes. :func:`check_budget` refuses it first,
in one line naming the sample count, what it needs and what there is.

The estimate per sample (measured on examples/manipulator_time_varying.py's campaign, 9 varied quantities,
4000 samples against 500, one process: 12.2 KB of resident memory per sample at 100 iterations, 12.0 KB at 20;
7.5 KB on disk at 100 iterations, 2.8 KB at 20, plus the work folder's copy while the report is written), with
about a third of margin:

* memory ``8 KiB + 512 B per varied quantity + 32 B per iteration``;
* disk ``2 x (1.6 KiB + 128 B per varied quantity + 64 B per iteration)``.

A campaign is refused when its memory is above :data:`MEMORY_SHARE` of the memory available now (Linux:
``MemAvailable`` of ``/proc/meminfo``, lowered to the control group's ``memory.max`` where one is set), or its
disk above :data:`DISK_SHARE` of the free space where the report goes. Where the machine does not say (no
``/proc``), only the disk is checked. Time is not refused: a long campaign is resumable (``--resume``).
"""

from __future__ import annotations

import os
import shutil
from typing import Optional, Tuple

from ...errors import DesignError

__all__ = ["sample_bytes", "available_memory", "free_disk", "check_budget", "MEMORY_SHARE", "DISK_SHARE"]

#: Share of the available memory, and of the free disk, a campaign may plan to use.
MEMORY_SHARE = 0.8
DISK_SHARE = 0.9


def sample_bytes(iterations: int, quantities: int) -> Tuple[int, int]:
    """``(memory, disk)`` bytes one sample's record takes (the module docstring's estimate)."""
    memory = 8192 + 512 * quantities + 32 * iterations
    disk = 2 * (1638 + 128 * quantities + 64 * iterations)
    return memory, disk


def _cgroup_limit() -> Optional[int]:
    """The memory this process's control group may still use (cgroup v2 ``memory.max - memory.current``)."""
    try:
        with open("/proc/self/cgroup", encoding="utf-8") as fh:
            rel = next((ln.strip().split("::", 1)[1] for ln in fh if ln.startswith("0::")), None)
    except OSError:
        return None
    if rel is None:
        return None
    base = os.path.join("/sys/fs/cgroup", rel.lstrip("/"))
    try:
        with open(os.path.join(base, "memory.max"), encoding="utf-8") as fh:
            limit = fh.read().strip()
        with open(os.path.join(base, "memory.current"), encoding="utf-8") as fh:
            used = int(fh.read().strip())
    except (OSError, ValueError):
        return None
    return None if limit == "max" or not limit.isdigit() else max(0, int(limit) - used)


def available_memory() -> Optional[int]:
    """Bytes of memory available to this process now (None where the machine does not say)."""
    try:
        with open("/proc/meminfo", encoding="utf-8") as fh:
            info = dict(ln.split(":", 1) for ln in fh if ":" in ln)
        avail = int(info["MemAvailable"].split()[0]) * 1024
    except (OSError, KeyError, ValueError):
        return None
    limit = _cgroup_limit()
    return avail if limit is None else min(avail, limit)


def free_disk(folder: str) -> Optional[int]:
    """Free bytes on the file system ``folder`` is (or will be) on: its nearest existing parent's."""
    path = os.path.abspath(folder)
    while not os.path.exists(path):
        parent = os.path.dirname(path)
        if parent == path:
            return None
        path = parent
    try:
        return shutil.disk_usage(path).free
    except OSError:
        return None


def _size(b: float) -> str:
    for unit, scale in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("KB", 1e3)):
        if b >= scale:
            return f"{b / scale:.3g} {unit}"
    return f"{b:.0f} B"


def check_budget(where: str, samples: int, iterations: int, quantities: int, folder: str,
                 memory: Optional[int] = None, disk: Optional[int] = None) -> Tuple[int, int]:
    """Raise :class:`DesignError` (one line) when ``samples`` records do not fit; return ``(memory, disk)`` needed.

    ``memory`` and ``disk`` (bytes available) default to what the machine says now.
    """
    mem_1, disk_1 = sample_bytes(iterations, quantities)
    need_mem, need_disk = samples * mem_1, samples * disk_1
    have_mem = available_memory() if memory is None else memory
    have_disk = free_disk(folder) if disk is None else disk
    what = f"{where}: {samples} samples of {iterations} iterations need about"
    if have_mem is not None and need_mem > MEMORY_SHARE * have_mem:
        fit = int(MEMORY_SHARE * have_mem // mem_1)
        raise DesignError(f"{what} {_size(need_mem)} of memory ({_size(mem_1)} a sample) and {_size(have_mem)} is "
                          f"available: at most {fit} samples fit (--samples N)")
    if have_disk is not None and need_disk > DISK_SHARE * have_disk:
        fit = int(DISK_SHARE * have_disk // disk_1)
        raise DesignError(f"{what} {_size(need_disk)} of disk ({_size(disk_1)} a sample) and {_size(have_disk)} is "
                          f"free under {folder}: at most {fit} samples fit (--samples N, or another --reports)")
    return need_mem, need_disk
