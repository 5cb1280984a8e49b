"""Load a model file: run it once and return its ``system`` and ``design``.

A model file is a Python file defining a module-level ``system`` (an
:class:`esiac_sym.System`) and, optionally, ``design`` (an
:class:`esiac_sym.Design`). This loader sits above the model and design stages
(it knows both types), so that neither of them knows about files.
"""

from __future__ import annotations

import importlib.util
import os
import re
import sys
from dataclasses import dataclass
from typing import Any

from .errors import EsiacError, ModelError
from .model.system import System
from .synthesis.pipeline import Design

__all__ = ["ModelFile", "load_model_file", "load_model"]


@dataclass(frozen=True)
class ModelFile:
    """What a model file defines: its ``system`` and its ``design`` (or None)."""

    path: str
    system: System
    design: Any = None


def _exec_model_file(path: str) -> dict:
    """Run a model file and return its namespace; every failure is a ModelError."""
    if not os.path.exists(path):
        raise ModelError(f"{path}: model file does not exist")
    if os.path.isdir(path):
        raise ModelError(f"{path}: is a directory, not a model file")
    try:
        with open(path, "rb") as fh:
            source = fh.read()
    except OSError as exc:
        raise ModelError(f"{path}: cannot read model file: {exc.strerror}") from None
    try:
        code = compile(source, path, "exec")
    except SyntaxError as exc:
        where = f"{path}:{exc.lineno}" if exc.lineno else path
        raise ModelError(f"{where}: not a valid Python model file: {exc.msg}") from None
    except ValueError as exc:  # e.g. null bytes
        raise ModelError(f"{path}: not a valid Python model file: {exc}") from None
    mod_name = "esiac_model_" + re.sub(r"\W", "_", os.path.splitext(os.path.basename(path))[0])
    spec = importlib.util.spec_from_loader(mod_name, loader=None, origin=path)
    module = importlib.util.module_from_spec(spec)
    module.__file__ = os.path.abspath(path)
    model_dir = os.path.dirname(os.path.abspath(path))
    sys.path.insert(0, model_dir)
    try:
        exec(code, module.__dict__)  # noqa: S102 - a model file is Python by contract (README)
    except Exception as exc:  # noqa: BLE001 - report any failure of user code as a model error
        tb = exc.__traceback__
        line = None
        while tb is not None:
            if tb.tb_frame.f_code.co_filename == path:
                line = tb.tb_lineno
            tb = tb.tb_next
        where = f"{path}:{line}" if line else path
        if isinstance(exc, EsiacError):
            raise type(exc)(f"{where}: {exc}") from exc
        raise ModelError(f"{where}: model file raised {type(exc).__name__}: {exc}") from exc
    finally:
        try:
            sys.path.remove(model_dir)
        except ValueError:
            pass
    return module.__dict__


def load_model_file(path: str) -> ModelFile:
    """Run a model file once and return its ``system`` and ``design``.

    Parameters
    ----------
    path : str
        Path of a Python file defining a module-level ``system`` (an
        :class:`System`) and optionally ``design`` (an :class:`esiac_sym.Design`).

    Raises
    ------
    ModelError
        If the file is missing, unreadable, not Python, raises while running,
        defines no ``system`` or one of the wrong type, or a wrong ``design``.
    """
    path = os.fspath(path)
    ns = _exec_model_file(path)
    if "system" not in ns:
        raise ModelError(f"{path}: defines no module-level 'system' (an esiac_sym.System)")
    system = ns["system"]
    if not isinstance(system, System):
        raise ModelError(f"{path}: 'system' must be an esiac_sym.System, got {type(system).__name__}")
    design = ns.get("design")
    if design is not None:
        if not isinstance(design, Design):
            raise ModelError(f"{path}: 'design' must be an esiac_sym.Design, got {type(design).__name__}")
    return ModelFile(path=path, system=system, design=design)


def load_model(path: str) -> System:
    """Load a model file and return its :class:`System` (see :func:`load_model_file`)."""
    return load_model_file(path).system
