"""One call for the command line: load a model file, design, write the outputs."""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from typing import Any, Optional

from .artifacts import dumps_json, write_folder
from .design import DesignResult, design
from .model import load_model_file

__all__ = ["RunResult", "run_model_file", "output_files", "default_output_dir"]

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RunResult:
    """What :func:`run_model_file` did (``verification`` is None unless asked for)."""

    result: DesignResult
    output_dir: Optional[str]
    verification: Any = None


def default_output_dir(name: str) -> str:
    """``generated/<name>`` under the current working directory."""
    return os.path.join("generated", name)


def output_files(result: DesignResult, model_file: str, real: str = "double", codegen: bool = True) -> dict:
    """Every file of the output folder, name -> text: ``design.json`` and, with ``codegen``, the C code."""
    files = {}
    if codegen:
        from .codegen import generate

        files = generate(result, real)
        _log.info("generated %d files of C code and build support (%s)", len(files), real)
    record = result.to_dict()
    record["model_file"] = model_file
    files["design.json"] = dumps_json(record)
    return files


def run_model_file(path: str, out: Optional[str] = None, write: bool = True,
                   allow_internal_dynamics: Optional[bool] = None, force: bool = False,
                   real: str = "double", codegen: bool = True, verify: bool = False,
                   reports: Optional[str] = None, sil: bool = True, iterations: Optional[int] = None,
                   progress: Optional[bool] = None) -> RunResult:
    """Load ``path``, design, generate the C code and write the folder ``out``.

    ``out`` defaults to ``generated/<name>``; it receives ``design.json`` (the
    design record) and, with ``codegen``, the C sources, header, build files,
    example, ``manifest.json`` and ``README.md`` (:func:`esiac_sym.codegen.generate`,
    in ``real`` precision). The folder is replaced atomically; on any error
    nothing is written. A folder that holds foreign files or another model's
    output is not replaced unless ``force``.

    With ``verify``, the design's scenarios are simulated and reported into
    ``reports`` (default ``reports/<name>``) by :func:`esiac_sym.verify_design`,
    with the compiled C in the loop when ``sil`` (built from the folder just
    written when there is one); ``iterations`` overrides every scenario's count.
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
        files = output_files(result, os.path.basename(path), real=real, codegen=codegen)
        target = out or default_output_dir(mf.system.name)
        target = write_folder(target, files, model=mf.system.name, force=force)
        _log.info("wrote %s", target)
    verification = None
    if verify:
        from .verify import verify_design

        if not result.spec.scenarios:
            from .errors import DesignError

            raise DesignError("--verify: the design declares no scenarios (Design(scenarios=[...]))")
        sil_arg = (target if (target and codegen and real == "double") else "auto") if sil else None
        verification = verify_design(result, out_dir=reports or os.path.join("reports", mf.system.name),
                                     sil=sil_arg, iterations=iterations, progress=progress)
    return RunResult(result=result, output_dir=target, verification=verification)
