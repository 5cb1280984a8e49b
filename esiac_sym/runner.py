"""The pipeline's stages run in order: model file -> design -> codegen -> verify -> report.

The only module that knows every stage: :func:`run_model_file` is the one call
of the command line, :func:`verify_design` verifies a design and writes its
report. Each stage alone knows only the stages before it (see the stage
folders' ``__init__`` docstrings).
"""

from __future__ import annotations

import dataclasses
import logging
import os
from dataclasses import dataclass
from typing import Any, Optional, Sequence

from .artifacts import dumps_json, write_folder
from .errors import DesignError
from .modelfile import load_model_file
from .report.write import write_report
from .synthesis.pipeline import Design, DesignResult, design
from .verify.run import VerificationResult, verify_scenarios

__all__ = ["RunResult", "run_model_file", "verify_design", "output_files", "default_output_dir"]

_log = logging.getLogger(__name__)


def verify_design(result: DesignResult, out_dir: Optional[str] = None, sil=None,
                  scenarios: Optional[Sequence[Any]] = None, progress: Optional[bool] = None, write: bool = True,
                  iterations: Optional[int] = None, probes: bool = True) -> VerificationResult:
    """Verify ``result`` on its scenarios and write the report.

    The verification stage (:func:`esiac_sym.verify.run.verify_scenarios`)
    returns data; the report stage (:func:`esiac_sym.report.write.write_report`)
    renders and writes it.

    Parameters
    ----------
    result : DesignResult
    out_dir : str, optional
        Report folder, default ``reports/<model name>`` (replaced atomically).
    sil : None, "auto", True or str
        Software in the loop with the compiled C controller and MES, on the
        faithful scenarios (the others differ only in data): None/False skips
        it; "auto" runs it when a C compiler is found and the code builds;
        True requires it; a str is a generated folder (``generated/<name>``)
        to build instead of generating afresh.
    scenarios : sequence of Scenario, optional
        Default ``result.spec.scenarios``.
    progress : bool, optional
        tqdm bar over the iterations; default only when stderr is a TTY.
    write : bool
        Write ``report.md``, ``report.json``, ``timing.json`` and the figures.
    iterations : int, optional
        Override every scenario's iteration count (short runs).
    probes : bool
        Run the cost-landscape and integration-accuracy probes.

    Returns
    -------
    VerificationResult
        ``.passed`` is False when a scenario failed a criterion, faulted, or
        its SIL deviated; ``.out_dir`` is the report folder when written.

    Raises
    ------
    DesignError
        No scenarios, or a scenario that does not fit the design.
    """
    vr = verify_scenarios(result, sil=sil, scenarios=scenarios, progress=progress, iterations=iterations,
                          probes=probes)
    if write:
        vr = dataclasses.replace(vr, out_dir=write_report(vr, out_dir or os.path.join("reports", result.name)))
    return vr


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
        from .codegen.generate import generate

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
    example, ``manifest.json`` and ``README.md`` (:func:`esiac_sym.codegen.generate.generate`,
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
        spec = dataclasses.replace(spec or Design(), allow_internal_dynamics=True)
    result = design(mf.system, spec)
    target = None
    if write:
        files = output_files(result, os.path.basename(path), real=real, codegen=codegen)
        target = out or default_output_dir(mf.system.name)
        target = write_folder(target, files, model=mf.system.name, force=force)
        _log.info("wrote %s", target)
    verification = None
    if verify:
        if not result.spec.scenarios:
            raise DesignError("--verify: the design declares no scenarios (Design(scenarios=[...]))")
        sil_arg = (target if (target and codegen and real == "double") else "auto") if sil else None
        verification = verify_design(result, out_dir=reports or os.path.join("reports", mf.system.name),
                                     sil=sil_arg, iterations=iterations, progress=progress)
    return RunResult(result=result, output_dir=target, verification=verification)
