"""Write a verification's report folder, ``reports/<name>/``, atomically.

``report.md`` (:mod:`~esiac_sym.report.markdown`), ``report.json`` and
``timing.json`` (:mod:`~esiac_sym.report.record`) and the figures
(:mod:`~esiac_sym.report.figures`), written into a temporary sibling and
swapped in only when complete (:func:`esiac_sym.artifacts.write_folder`).
``report.json`` is the folder's marker: it names the model and lists every
file of the folder (``"files"``), so a later run replaces only those.
"""

from __future__ import annotations

import importlib
import logging
import multiprocessing
import os
from typing import Dict, Iterable, List

from ..artifacts import available_cores, check_folder, dumps_json, write_folder
from .figures import write_figures
from .markdown import report_markdown
from .record import report_record, timing_record

__all__ = ["write_report", "check_report_folder", "REPORT_MARKER", "REPORT_FILES", "NESTED"]

_log = logging.getLogger(__name__)

#: The record of a report folder, which lists the folder's files.
REPORT_MARKER = "report.json"
#: The files of every report folder (the figures depend on the scenarios).
REPORT_FILES = ("report.json", "report.md", "timing.json")
#: Figures written per scenario (``<scenario>_<kind>.png``) before report.json listed the folder's files.
_LEGACY_FIGURES = ("tracking", "derivatives", "inputs", "cost", "estimates", "iss")


def _legacy_report(record: dict) -> Iterable[str]:
    """The files of a report folder from before report.json listed them: the records and each scenario's figures."""
    names = set(REPORT_FILES)
    for s in record.get("scenarios") or ():
        sc = s.get("scenario") if isinstance(s, dict) else None
        if isinstance(sc, dict) and isinstance(sc.get("name"), str):
            names.update(f"{sc['name']}_{kind}.png" for kind in _LEGACY_FIGURES)
    return names


#: Folders of the report folder written on their own (campaign reports, ``--campaign``): kept when it is rewritten.
NESTED = ("campaign_*",)


def check_report_folder(out_dir: str, model: str, force: bool = False) -> str:
    """Raise :class:`~esiac_sym.errors.CodegenError` now if :func:`write_report` would refuse ``out_dir``.

    (Before a verification that takes minutes.) Returns the absolute path.
    """
    return check_folder(out_dir, REPORT_FILES, model=model, force=force, marker=REPORT_MARKER,
                        legacy=_legacy_report, keep=NESTED)


_FIGURE_JOBS: tuple = ()


def _figure_job(i: int) -> List[str]:
    rep, folder = _FIGURE_JOBS[i]
    return write_figures(rep, folder)


def _all_figures(reps, folder: str) -> Dict[str, List[str]]:
    """Every scenario's figures, written into ``folder``: one scenario per process on the available cores.

    Rendering (matplotlib's text layout) is most of a report's time; the scenarios' figures are independent, so
    forked workers (POSIX; they inherit the reports, nothing is pickled but the file names) draw them side by side.
    The files are the same bytes either way.
    """
    global _FIGURE_JOBS
    try:
        importlib.import_module("matplotlib.figure")  # imported once here, not in every worker
    except ImportError:  # pragma: no cover - matplotlib is a dependency
        _log.warning("matplotlib is not installed: no figures")
        return {rep.name: [] for rep in reps}
    jobs = tuple((rep, folder) for rep in reps)
    workers = min(len(jobs), available_cores())
    if workers > 1 and "fork" in multiprocessing.get_all_start_methods():
        _FIGURE_JOBS = jobs
        try:
            with multiprocessing.get_context("fork").Pool(workers) as pool:
                names = pool.map(_figure_job, range(len(jobs)), chunksize=1)
        finally:
            _FIGURE_JOBS = ()
    else:
        names = [write_figures(rep, folder) for rep, folder in jobs]
    return {rep.name: n for rep, n in zip(reps, names)}


def write_report(vr, out_dir: str, force: bool = False) -> str:
    """Write ``report.md``, ``report.json``, ``timing.json`` and the figures into ``out_dir`` (atomically).

    ``out_dir`` is replaced only when it holds nothing but an earlier report's
    files (another model's only with ``force``); see
    :func:`esiac_sym.artifacts.write_folder`.
    """
    def fill(tmp: str) -> None:
        figs = _all_figures(vr.scenarios, tmp)
        record = report_record(vr)
        record["files"] = sorted({f for names in figs.values() for f in names} | set(REPORT_FILES))
        with open(os.path.join(tmp, "report.md"), "w", encoding="utf-8", newline="\n") as fh:
            fh.write(report_markdown(vr, figs))
        with open(os.path.join(tmp, REPORT_MARKER), "w", encoding="utf-8", newline="\n") as fh:
            fh.write(dumps_json(record))
        with open(os.path.join(tmp, "timing.json"), "w", encoding="utf-8", newline="\n") as fh:
            fh.write(dumps_json(timing_record(vr)))

    target = write_folder(out_dir, fill, model=vr.model, force=force, marker=REPORT_MARKER, legacy=_legacy_report,
                          keep=NESTED)
    _log.info("wrote %s", target)
    return target
