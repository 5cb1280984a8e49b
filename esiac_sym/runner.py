"""One call for the command line: load a model file, design, write the outputs."""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from typing import Optional

from .artifacts import dumps_json, write_folder
from .design import DesignResult, design
from .model import load_model_file

__all__ = ["RunResult", "run_model_file", "default_output_dir"]

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RunResult:
    """What :func:`run_model_file` did."""

    result: DesignResult
    output_dir: Optional[str]


def default_output_dir(name: str) -> str:
    """``generated/<name>`` under the current working directory."""
    return os.path.join("generated", name)


def run_model_file(path: str, out: Optional[str] = None, write: bool = True,
                   allow_internal_dynamics: Optional[bool] = None, force: bool = False) -> RunResult:
    """Load ``path``, design, and write ``design.json`` into ``out`` (default ``generated/<name>``).

    The folder is replaced atomically; on any error nothing is written. A
    folder that holds foreign files or another model's output is not replaced
    unless ``force``.
    """
    mf = load_model_file(path)
    spec = mf.design
    if allow_internal_dynamics:
        from dataclasses import replace

        from .design import Design

        spec = replace(spec or Design(), allow_internal_dynamics=True)
    result = design(mf.system, spec)
    target = None
    if write:
        target = out or default_output_dir(mf.system.name)
        record = result.to_dict()
        record["model_file"] = os.path.basename(path)
        target = write_folder(target, {"design.json": dumps_json(record)}, model=mf.system.name, force=force)
        _log.info("wrote %s", target)
    return RunResult(result=result, output_dir=target)
