"""Load a model file: run it once and return its ``system`` and ``design``.

A model file is a Python file defining a module-level ``system`` (an
:class:`esiac_sym.System`) and, optionally, ``design`` (an
:class:`esiac_sym.Design`). This loader sits above the model and design stages
(it knows both types), so that neither of them knows about files.

The file runs in-process, as its own module (``__name__`` is not
``"__main__"``), with ``sys.argv == [path]``; whatever it raises, ``sys.exit``
included, is a :class:`~esiac_sym.errors.ModelError` naming the file and line,
and the process state it may disturb cheaply (argv, path, streams, working
directory, warning filters, NumPy error state, root logger, SIGINT/SIGTERM
handlers) is restored afterwards (see :func:`_contained`). What it does beyond
that (``os._exit``, threads, ``atexit``, monkeypatching) cannot be contained:
a model file runs with the user's rights (README, Trust).
"""

from __future__ import annotations

import contextlib
import importlib.util
import io
import logging
import os
import re
import signal
import sys
import threading
import warnings
from dataclasses import dataclass
from typing import Any, Optional, Tuple

from .errors import EsiacError, ModelError
from .model.expressions import model_folder
from .model.system import System
from .synthesis.pipeline import Design

__all__ = ["ModelFile", "load_model_file", "load_model"]

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ModelFile:
    """What a model file defines: its ``system`` and its ``design`` (or None).

    Returned by :func:`load_model_file`.

    Parameters
    ----------
    path : str
        The model file's path, as given.
    system : System
        Its module-level ``system``.
    design : Design, optional
        Its module-level ``design``; None when it defines none.
    """

    path: str
    system: System
    design: Any = None


class _HeldStderr(io.StringIO):
    """``sys.stderr`` while a model file runs: what it writes is held, then replayed or summarized.

    ``fileno()`` is the real stream's, so code that needs a descriptor (a
    subprocess, faulthandler) still gets one; writes to it are not held.
    """

    def __init__(self, real) -> None:
        super().__init__()
        self._real = real

    @property
    def encoding(self) -> str:
        return getattr(self._real, "encoding", None) or "utf-8"

    def fileno(self) -> int:
        return self._real.fileno()

    def isatty(self) -> bool:
        return False


_SIGNALS = tuple(getattr(signal, s) for s in ("SIGINT", "SIGTERM") if hasattr(signal, s))


@contextlib.contextmanager
def _contained(path: str):
    """Give the body (the model file's run) its own argv and stderr, and restore the process afterwards.

    While the body runs: ``sys.argv == [path]`` (a model's own argparse sees no
    option of esiac-design), the model's folder first on ``sys.path``, and
    ``sys.stderr`` held (see :class:`_HeldStderr`). Afterwards, whatever the
    outcome: ``sys.argv``, ``sys.path`` (the model's folder removed), the
    standard streams, the working directory, the ``warnings`` filters, NumPy's
    floating-point error state, the root logger and the SIGINT/SIGTERM handlers
    are as before. Yields the held stderr.
    """
    import numpy as np

    model_dir = os.path.dirname(os.path.abspath(path))
    argv, streams = sys.argv, (sys.stdin, sys.stdout, sys.stderr)
    np_err = np.geterr()
    root = logging.getLogger()
    log_state = (root.level, list(root.handlers), root.manager.disable)
    cwd = _getcwd()
    main_thread = threading.current_thread() is threading.main_thread()
    handlers = {s: signal.getsignal(s) for s in _SIGNALS} if main_thread else {}
    held = _HeldStderr(streams[2])
    sys.argv = [path]
    sys.path.insert(0, model_dir)
    sys.stderr = held
    try:
        with warnings.catch_warnings():
            yield held
    finally:
        sys.argv = argv
        sys.stdin, sys.stdout, sys.stderr = streams
        try:
            sys.path.remove(model_dir)
        except ValueError:
            pass
        np.seterr(**np_err)
        root.setLevel(log_state[0])
        root.handlers[:] = log_state[1]
        logging.disable(log_state[2])
        if cwd is not None and _getcwd() != cwd:
            try:
                os.chdir(cwd)
            except OSError:
                pass
        for sig, handler in handlers.items():
            if handler is not None and signal.getsignal(sig) is not handler:
                signal.signal(sig, handler)


def _getcwd() -> Optional[str]:
    try:
        return os.getcwd()
    except OSError:  # the model removed it
        return None


def _log_held(path: str, text: str) -> None:
    """What a model that failed wrote to stderr: shown with ``-v`` (the error itself stays one line)."""
    if text:
        _log.info("%s wrote to stderr before it failed:\n%s", path, text.rstrip())


def _model_line(exc: BaseException, path: str) -> Optional[int]:
    """The line of the model file in the deepest frame of ``exc``'s traceback that is in the file."""
    tb, line = exc.__traceback__, None
    while tb is not None:
        if tb.tb_frame.f_code.co_filename == path:
            line = tb.tb_lineno
        tb = tb.tb_next
    return line


def _exec_model_file(path: str) -> Tuple[dict, str]:
    """Run a model file; return its namespace and what it wrote to stderr. Every failure is a ModelError.

    Any exception the file raises, ``SystemExit`` (``sys.exit``, ``exit()``, a
    failed ``argparse``) and other ``BaseException`` included, becomes a
    ModelError naming the file and line; only ``KeyboardInterrupt`` passes.
    """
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
    failure: Optional[BaseException] = None
    with _contained(path) as held, model_folder(os.path.dirname(os.path.abspath(path))):
        try:
            exec(code, module.__dict__)  # noqa: S102 - a model file is Python by contract (README)
        except KeyboardInterrupt:
            raise
        except BaseException as exc:  # noqa: BLE001 - any failure of user code, sys.exit included, is a model error
            failure = exc
    text = held.getvalue()
    if failure is None:
        return module.__dict__, text
    _log_held(path, text)
    line = _model_line(failure, path)
    where = f"{path}:{line}" if line else path
    if isinstance(failure, EsiacError):
        raise type(failure)(f"{where}: {failure}") from failure
    if isinstance(failure, SystemExit):
        arg = "" if failure.code is None else repr(failure.code)
        last = next((ln.strip() for ln in reversed(text.splitlines()) if ln.strip()), "")
        said = f" (its last line on stderr: {last!r})" if last else ""
        raise ModelError(f"{where}: model file called sys.exit({arg}){said}; a model file must run to its end "
                         "and define 'system'") from None
    raise ModelError(f"{where}: model file raised {type(failure).__name__}: {failure}") from failure


def load_model_file(path: str) -> ModelFile:
    """Run a model file once and return its ``system`` and ``design``.

    Parameters
    ----------
    path : str
        Path of a Python file defining a module-level ``system`` (an
        :class:`System`) and optionally ``design`` (an :class:`esiac_sym.Design`).

    Returns
    -------
    ModelFile
        ``path``, ``system`` and ``design`` (None when the file defines none).

    Raises
    ------
    ModelError
        If the file is missing, unreadable, not Python, raises while running,
        defines no ``system`` or one of the wrong type, or a wrong ``design``.

    Examples
    --------
    A model file in a temporary folder (README, "A model file in five minutes"):

    >>> import os, shutil, tempfile
    >>> import esiac_sym as es
    >>> path = os.path.join(tempfile.mkdtemp(), "pendulum.py")
    >>> with open(path, "w") as f:
    ...     _ = f.write('''
    ... import casadi as ca
    ... import esiac_sym as es
    ... x = ca.SX.sym("x", 2)
    ... system = es.System(name="pendulum", x=x, f=ca.vertcat(x[1], -9.8 * ca.sin(x[0])),
    ...                    g=ca.vertcat(0, 1), h=x[0], domain=([-1.5, -5], [1.5, 5]))
    ... t = ca.SX.sym("t")
    ... design = es.Design(reference=es.Reference.symbolic(t, ca.sin(t)),
    ...                    scenarios=[es.Scenario("unknown_load", delta=[2.0], iterations=5)])
    ... ''')
    >>> mf = es.load_model_file(path)
    >>> mf.system.name, mf.system.n, [s.name for s in mf.design.scenarios]
    ('pendulum', 2, ['unknown_load'])
    >>> es.load_model_file(os.path.join(os.path.dirname(path), "missing.py"))
    Traceback (most recent call last):
    ...
    esiac_sym.errors.ModelError: ...missing.py: model file does not exist
    >>> shutil.rmtree(os.path.dirname(path))
    """
    path = os.fspath(path)
    ns, text = _exec_model_file(path)
    try:
        if "system" not in ns:
            raise ModelError(f"{path}: defines no module-level 'system' (an esiac_sym.System)")
        system = ns["system"]
        if not isinstance(system, System):
            raise ModelError(f"{path}: 'system' must be an esiac_sym.System, got {type(system).__name__}")
        design = ns.get("design")
        if design is not None:
            if not isinstance(design, Design):
                raise ModelError(f"{path}: 'design' must be an esiac_sym.Design, got {type(design).__name__}")
    except ModelError:
        _log_held(path, text)
        raise
    if text:
        sys.stderr.write(text)  # the model's own messages, now that it ran to its end and defined what it must
    return ModelFile(path=path, system=system, design=design)


def load_model(path: str) -> System:
    """Load a model file and return its :class:`System` (see :func:`load_model_file`).

    Parameters
    ----------
    path : str
        Path of a Python model file defining a module-level ``system``.

    Returns
    -------
    System
        The file's ``system`` (its ``design``, if any, is not returned).

    Raises
    ------
    ModelError
        As for :func:`load_model_file`.
    """
    return load_model_file(path).system
