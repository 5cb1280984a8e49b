"""Write a verification's report folder, ``reports/<name>/``, atomically.

``report.md`` (:mod:`~esiac_sym.report.markdown`), ``report.json`` and
``timing.json`` (:mod:`~esiac_sym.report.record`) and the figures
(:mod:`~esiac_sym.report.figures`), written into a temporary sibling and
swapped in only when complete (:func:`esiac_sym.artifacts.write_folder`).
"""

from __future__ import annotations

import logging
import os

from ..artifacts import dumps_json, write_folder
from .figures import write_figures
from .markdown import report_markdown
from .record import report_record, timing_record

__all__ = ["write_report"]

_log = logging.getLogger(__name__)


def write_report(vr, out_dir: str) -> str:
    """Write ``report.md``, ``report.json``, ``timing.json`` and the figures into ``out_dir`` (atomically)."""
    def fill(tmp: str) -> None:
        figs = {}
        for rep in vr.scenarios:
            try:
                figs[rep.name] = write_figures(rep, tmp)
            except ImportError:  # pragma: no cover - matplotlib is a dependency
                _log.warning("matplotlib is not installed: no figures")
                figs[rep.name] = []
        with open(os.path.join(tmp, "report.md"), "w", encoding="utf-8", newline="\n") as fh:
            fh.write(report_markdown(vr, figs))
        with open(os.path.join(tmp, "report.json"), "w", encoding="utf-8", newline="\n") as fh:
            fh.write(dumps_json(report_record(vr)))
        with open(os.path.join(tmp, "timing.json"), "w", encoding="utf-8", newline="\n") as fh:
            fh.write(dumps_json(timing_record(vr)))

    target = write_folder(out_dir, fill)
    _log.info("wrote %s", target)
    return target
