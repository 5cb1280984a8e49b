"""Building and calling a generated C folder: compilers as argument lists, ctypes for the results.

Separate from :mod:`esiac_sym.codegen.generate` (generate, then build, then verify):
tests and software-in-the-loop simulation compile ``generated/<name>/`` with
:func:`build_shared` and call its functions through :func:`load_library`,
driven by ``manifest.json`` alone, exactly as an outside program would.

Every compiler call is an argument list (never a shell string) and its
output goes to a folder the caller names or a fresh temporary one, never the
current directory or the generated folder.
"""

from __future__ import annotations

import ctypes
import json
import logging
import os
import shutil
import subprocess
import tempfile
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from ..errors import CodegenError

__all__ = ["STRICT_FLAGS", "HOST_COMPILERS", "compiler_flags", "find_compiler", "host_compiler", "read_manifest",
           "compile_sources", "build_shared", "build_example", "CFunction", "CLibrary", "load_library"]

_log = logging.getLogger(__name__)

#: The warning flags every generated folder must pass with gcc and clang.
STRICT_FLAGS = ("-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror")
_CTYPES_REAL = {"double": ctypes.c_double, "float": ctypes.c_float}
_NUMPY_REAL = {"double": np.float64, "float": np.float32}
_CTYPES_INT = {"long long int": ctypes.c_longlong, "long int": ctypes.c_long, "int": ctypes.c_int}


#: The host C compilers tried, in this order, when none is named.
HOST_COMPILERS = ("gcc", "cc", "clang")


def compiler_flags(real: str = "double", opt: str = "-O2", strict: bool = True, pedantic: bool = True) -> List[str]:
    """The one flag set: C99 and ``STRICT_FLAGS`` (+ ``-Wdouble-promotion`` for float), then ``opt``.

    Parameters
    ----------
    real : {"double", "float"}
        The build's type; a float build is also checked for implicit promotions to double.
    opt : str
        The optimization flag (``""``: none).
    strict : bool
        The warnings as errors (else ``-std=c99`` only).
    pedantic : bool
        ``-Wpedantic``: for the generated code and its drivers; off for C that includes a third-party header
        (MuJoCo's, FMI's) or start-up code (the Cortex-M4F's).

    Returns
    -------
    list of str
    """
    if real not in _CTYPES_REAL:
        raise CodegenError(f"real must be double or float, got {real!r}")
    flags = [f for f in STRICT_FLAGS if pedantic or f != "-Wpedantic"] if strict else ["-std=c99"]
    if strict and real == "float":
        flags.append("-Wdouble-promotion")
    return flags + ([opt] if opt else [])


def find_compiler(cc: str) -> str:
    """Absolute path of compiler (or tool) ``cc`` on PATH, or CodegenError."""
    path = shutil.which(cc)
    if path is None:
        raise CodegenError(f"C compiler {cc!r} not found on PATH")
    return path


def host_compiler(cc: Optional[str] = None, needed_for: Optional[str] = None) -> Optional[str]:
    """The host C compiler to use: ``cc`` when given, else the first of :data:`HOST_COMPILERS` on PATH.

    Returns the name as given (it appears in reports and cache keys). With ``needed_for``, a missing compiler
    is a :class:`CodegenError` naming what needs it; without, None.
    """
    for c in ([cc] if cc else HOST_COMPILERS):
        if shutil.which(c):
            return c
    if needed_for is None:
        return None
    raise CodegenError(f"no C compiler ({', '.join([cc] if cc else HOST_COMPILERS)}) on PATH: {needed_for} needs one")


def read_manifest(folder: str) -> dict:
    """``manifest.json`` of a generated folder."""
    path = os.path.join(folder, "manifest.json")
    try:
        with open(path, encoding="utf-8") as fh:
            return json.load(fh)
    except OSError as exc:
        raise CodegenError(f"{path}: cannot read the manifest: {exc.strerror}") from None
    except ValueError as exc:
        raise CodegenError(f"{path}: not valid JSON: {exc}") from None


def _run(argv: Sequence[str], what: str, cwd: Optional[str] = None) -> str:
    _log.info("%s: %s", what, " ".join(argv))
    proc = subprocess.run(list(argv), cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                          check=False)
    if proc.returncode != 0:
        raise CodegenError(f"{what} failed (exit {proc.returncode}):\n{proc.stdout.strip()}")
    return proc.stdout


def compile_sources(sources: Sequence[str], out: str, cc: str = "gcc", flags: Sequence[str] = (),
                    include_dirs: Sequence[str] = (), shared: bool = False, libs: Sequence[str] = ("-lm",),
                    compile_only: bool = False) -> str:
    """Compile (and link) ``sources`` into ``out``; any compiler output is an error.

    Parameters
    ----------
    sources : sequence of str
    out : str
        Object, executable or shared library to write.
    cc : str
        Compiler name or path (gcc, clang, ...).
    flags : sequence of str
        E.g. :func:`compiler_flags`.
    include_dirs : sequence of str
    shared : bool
        Build a shared library (``-shared -fPIC``).
    libs : sequence of str
        Link arguments (ignored with ``compile_only``).
    compile_only : bool
        ``-c``: one source to one object.

    Returns
    -------
    str
        ``out``.

    Raises
    ------
    CodegenError
        Compiler missing, failing, or printing anything (a warning, a note).
    """
    argv = [find_compiler(cc), *flags, *[f"-I{d}" for d in include_dirs]]
    if shared:
        argv += ["-shared", "-fPIC"]
    if compile_only:
        if len(sources) != 1:
            raise CodegenError("compile_only takes exactly one source")
        argv += ["-c", sources[0], "-o", out]
    else:
        argv += [*sources, "-o", out, *libs]
    text = _run(argv, f"{cc} {os.path.basename(out)}")
    if text.strip():
        raise CodegenError(f"{cc} printed diagnostics for {os.path.basename(out)}:\n{text.strip()}")
    return out


def _out_dir(out_dir: Optional[str]) -> str:
    if out_dir is None:
        return tempfile.mkdtemp(prefix="esiac_build_")
    os.makedirs(out_dir, exist_ok=True)
    return out_dir


def build_shared(folder: str, cc: str = "gcc", out_dir: Optional[str] = None, opt: str = "-O2",
                 extra_flags: Sequence[str] = ()) -> str:
    """Compile a generated folder into a shared library with the strict flags of its precision.

    Parameters
    ----------
    folder : str
        ``generated/<name>`` (holds ``manifest.json`` and the sources it lists).
    cc : str
        ``"gcc"``, ``"clang"`` or any compatible driver.
    out_dir : str, optional
        Where to put ``lib<name>.<cc>.so``; default a new temporary folder
        (the caller removes it).
    opt : str
        Optimization flag.
    extra_flags : sequence of str

    Returns
    -------
    str
        Path of the shared library.
    """
    folder = os.path.abspath(folder)
    man = read_manifest(folder)
    out = os.path.join(_out_dir(out_dir), f"lib{man['model']}.{os.path.basename(cc)}.so")
    sources = [os.path.join(folder, s) for s in man["sources"]]
    flags = compiler_flags(man["real"], opt) + list(extra_flags)
    return compile_sources(sources, out, cc, flags, [folder], shared=True)


def build_example(folder: str, cc: str = "gcc", out_dir: Optional[str] = None, opt: str = "-O2") -> str:
    """Compile ``example_<name>`` of a generated folder with the strict flags; returns the executable."""
    folder = os.path.abspath(folder)
    man = read_manifest(folder)
    name = man["model"]
    out = os.path.join(_out_dir(out_dir), f"example_{name}.{os.path.basename(cc)}")
    sources = [os.path.join(folder, f"example_{name}.c")] + [os.path.join(folder, s) for s in man["sources"]]
    return compile_sources(sources, out, cc, compiler_flags(man["real"], opt), [folder])


class CFunction:
    """One generated function called through CasADi's C convention (``SYMBOL``, ``SYMBOL_work``).

    Calling it with one array per input returns a tuple with one array per
    output. The object owns its work arrays: share it between threads only
    with a lock (the C function itself is re-entrant).
    """

    def __init__(self, lib: ctypes.CDLL, symbol: str, entry: dict, real: str, int_type: str):
        self.symbol = symbol
        self.role = entry["role"]
        self.inputs: List[Tuple[str, int]] = [(a["name"], int(a["size"])) for a in entry["inputs"]]
        self.outputs: List[Tuple[str, int]] = [(a["name"], int(a["size"])) for a in entry["outputs"]]
        self._dtype = _NUMPY_REAL[real]
        creal, cint = _CTYPES_REAL[real], _CTYPES_INT[int_type]
        preal = ctypes.POINTER(creal)
        self._fn = getattr(lib, symbol)
        self._fn.restype = ctypes.c_int
        self._fn.argtypes = [ctypes.POINTER(preal), ctypes.POINTER(preal), ctypes.POINTER(cint),
                             ctypes.POINTER(creal), ctypes.c_int]
        work = getattr(lib, symbol + "_work")
        work.restype = ctypes.c_int
        work.argtypes = [ctypes.POINTER(cint)] * 4
        sz = [cint(-1) for _ in range(4)]
        if work(*[ctypes.byref(s) for s in sz]) != 0:
            raise CodegenError(f"{symbol}_work returned an error")
        self.work = {k: int(s.value) for k, s in zip(("sz_arg", "sz_res", "sz_iw", "sz_w"), sz)}
        n_in, n_out = getattr(lib, symbol + "_n_in"), getattr(lib, symbol + "_n_out")
        n_in.restype = n_out.restype = cint
        if (n_in(), n_out()) != (len(self.inputs), len(self.outputs)):
            raise CodegenError(f"{symbol}: the library has {n_in()} inputs and {n_out()} outputs, the manifest "
                               f"{len(self.inputs)} and {len(self.outputs)}")
        self._arg = (preal * max(self.work["sz_arg"], 1))()
        self._res = (preal * max(self.work["sz_res"], 1))()
        self._iw = (cint * max(self.work["sz_iw"], 1))()
        self._w = (creal * max(self.work["sz_w"], 1))()
        self._in = [np.zeros(max(s, 1), dtype=self._dtype) for _, s in self.inputs]
        self._out = [np.zeros(max(s, 1), dtype=self._dtype) for _, s in self.outputs]
        for i, a in enumerate(self._in):
            self._arg[i] = a.ctypes.data_as(preal)
        for i, a in enumerate(self._out):
            self._res[i] = a.ctypes.data_as(preal)

    def __call__(self, *inputs) -> Tuple[np.ndarray, ...]:
        if len(inputs) != len(self.inputs):
            raise TypeError(f"{self.symbol} takes {len(self.inputs)} inputs "
                            f"({', '.join(n for n, _ in self.inputs)}), got {len(inputs)}")
        for (name, size), buf, value in zip(self.inputs, self._in, inputs):
            v = np.asarray(value, dtype=float).reshape(-1)
            if v.size != size:
                raise ValueError(f"{self.symbol}: input {name} needs {size} entries, got {v.size}")
            buf[:size] = v
        status = self._fn(self._arg, self._res, self._iw, self._w, 0)
        if status != 0:
            raise CodegenError(f"{self.symbol} returned {status}")
        return tuple(buf[:size].astype(float) for (_, size), buf in zip(self.outputs, self._out))

    def batch(self, *inputs) -> Tuple[np.ndarray, ...]:
        """Evaluate at N points: each input an (N, size) array; returns (N, size) arrays."""
        arrays = [np.asarray(v, dtype=float).reshape(len(v), -1) for v in inputs]
        n = arrays[0].shape[0] if arrays else 1
        outs = [np.empty((n, s)) for _, s in self.outputs]
        for k in range(n):
            for o, r in zip(outs, self(*[a[k] for a in arrays])):
                o[k] = r
        return tuple(outs)


class CLibrary:
    """A compiled generated folder: ``functions[symbol]`` and ``role(role)`` give :class:`CFunction`."""

    def __init__(self, path: str, manifest: dict):
        self.path = path
        self.manifest = manifest
        self.real = manifest["real"]
        self._lib = ctypes.CDLL(os.path.abspath(path))
        self.functions: Dict[str, CFunction] = {
            sym: CFunction(self._lib, sym, entry, self.real, manifest["int"])
            for sym, entry in sorted(manifest["functions"].items())
        }

    def role(self, role: str) -> Optional[CFunction]:
        """The function with ``role`` (controller, mes_step, ...), or None."""
        for f in self.functions.values():
            if f.role == role:
                return f
        return None


def load_library(path: str, folder: str) -> CLibrary:
    """Load the shared library ``path`` built from the generated ``folder`` (its manifest drives the calls)."""
    return CLibrary(path, read_manifest(folder))
