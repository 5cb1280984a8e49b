"""Checks of the user's expressions and names, shared by the model and the design steps.

Every check raises :class:`~esiac_sym.errors.ModelError` (or the error class a
caller of another stage passes) in the user's words:
``as_sx`` converts input to CasADi SX (lists, NumPy arrays, object arrays of SX;
refusing MX and non-numeric values), ``check_expression`` refuses symbols other
than the state and non-finite constants, ``check_c_identifier`` refuses names
that cannot prefix a C symbol, ``check_names`` validates signal names;
``check_number``, ``check_count`` and ``check_numbers`` validate the numbers of
the user's option objects when they are built (with the error class of the
caller's stage).
"""

from __future__ import annotations

import contextlib
import contextvars
import math
import numbers
import re
from typing import Any, Optional, Sequence, Tuple

import casadi as ca
import numpy as np

from ..errors import ModelError

__all__ = ["C_KEYWORDS", "MAX_NAME_LENGTH", "check_c_identifier", "as_sx", "non_finite_constants", "check_expression",
           "model_parameters", "parameter_symbols", "model_folder", "resolve_path",
           "check_names", "check_units", "check_number", "check_count", "check_numbers"]

#: Keywords of C89 to C23 and names the generated code reserves for itself.
C_KEYWORDS = frozenset(
    """auto break case char const continue default do double else enum extern float for goto if
    inline int long register restrict return short signed sizeof static struct switch typedef union
    unsigned void volatile while _Bool _Complex _Imaginary _Alignas _Alignof _Atomic _Generic
    _Noreturn _Static_assert _Thread_local bool true false nullptr constexpr typeof typeof_unqual
    alignas alignof static_assert thread_local _BitInt _Decimal32 _Decimal64 _Decimal128
    main casadi NULL""".split()
)
_C_IDENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
#: Longest model name: generated symbols add up to 28 characters to it and C99
#: guarantees 63 significant characters in identifiers.
MAX_NAME_LENGTH = 35


def check_c_identifier(name: Any, what: str = "name") -> str:
    """Return ``name`` if it can prefix every generated C symbol, else raise ModelError."""
    if not isinstance(name, str):
        raise ModelError(f"{what} must be a string, got {type(name).__name__}")
    if not _C_IDENT.match(name):
        raise ModelError(f"{what} {name!r} is not a valid C identifier (letters, digits and '_', not starting with a "
                         "digit)")
    if name in C_KEYWORDS or name.lower().startswith("casadi"):
        raise ModelError(f"{what} {name!r} is a C keyword or a name reserved by the generated code")
    if name.startswith("_"):  # C reserves _X and __ names; a leading _ prefixes nothing well
        raise ModelError(f"{what} {name!r} starts with '_', which C reserves for the implementation")
    if len(name) > MAX_NAME_LENGTH:
        raise ModelError(f"{what} {name!r} is longer than {MAX_NAME_LENGTH} characters")
    return name


def as_sx(value: Any, quantity: str, error: type = ModelError) -> ca.SX:
    """``value`` as a casadi.SX matrix, or ``error`` (default ModelError) saying why not.

    Accepted: SX; DM; a real number; a NumPy array of real numbers (0-, 1- or
    2-D; 1-D is a column); a NumPy object array of SX and numbers (as made by
    ``np.array([x[1], -x[0]])``: 1-D a column, 2-D a matrix); a list or tuple
    of any of these, stacked as a column, whose entries that are themselves
    lists, tuples or 1-D arrays are rows (``[[a, b], [c, d]]`` is 2 x 2).
    Refused by name: MX, None, strings, complex numbers and other types.
    """
    if isinstance(value, ca.MX):
        raise error(f"{quantity} is a casadi.MX expression; esiac_sym needs SX (build the model from ca.SX.sym)")
    if isinstance(value, ca.SX):
        return value
    if isinstance(value, ca.DM):
        return ca.SX(value)
    if _is_real(value):
        return ca.SX(float(value))
    if isinstance(value, (list, tuple)):
        return _from_sequence(value, quantity, error)
    if isinstance(value, np.ndarray) and value.dtype == object:
        return _from_object_array(value, quantity, error)
    if not (isinstance(value, np.ndarray) or hasattr(value, "__array__")):  # None, str, complex, dict, ...
        raise error(f"{quantity} must be a casadi.SX expression or numbers, got {_type_name(value)}")
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError):
        raise error(f"{quantity} must be a casadi.SX expression or numbers, got {_type_name(value)}") from None
    if arr.dtype == object:
        return _from_object_array(arr, quantity, error)
    return _from_numbers(arr, quantity, error)


def _type_name(value: Any) -> str:
    return "None" if value is None else type(value).__name__


def _is_real(value: Any) -> bool:
    """A real number (Python or NumPy scalar, bool included), not an array."""
    return isinstance(value, (numbers.Real, np.bool_)) and not isinstance(value, np.ndarray)


def _from_numbers(arr: np.ndarray, quantity: str, error: type) -> ca.SX:
    if arr.dtype.kind == "c":
        raise error(f"{quantity} holds complex numbers; it must be real")
    if arr.dtype.kind not in "biuf":
        what = "strings" if arr.dtype.kind in "US" else "dates or times" if arr.dtype.kind in "mM" else str(arr.dtype)
        raise error(f"{quantity} must be a casadi.SX expression or numbers, got an array of {what}")
    if arr.ndim > 2:
        raise error(f"{quantity} must be a matrix, got an array with {arr.ndim} dimensions")
    arr = arr.astype(float)
    return ca.SX(ca.DM(np.atleast_1d(arr) if arr.ndim < 2 else arr))


def _is_casadi(value: Any) -> bool:
    """True when ``value`` holds a CasADi object somewhere (so it is stacked by CasADi, not NumPy)."""
    if isinstance(value, (ca.SX, ca.MX, ca.DM)):
        return True
    if isinstance(value, (list, tuple)):
        return any(_is_casadi(v) for v in value)
    if isinstance(value, np.ndarray) and value.dtype == object:
        return any(_is_casadi(v) for v in value.ravel())
    return False


def _entry(value: Any, quantity: str, where: str, error: type) -> ca.SX:
    """One entry of a list or object array: SX, MX (refused), DM, a number, or a nested sequence."""
    if isinstance(value, (ca.SX, ca.MX, ca.DM, list, tuple, np.ndarray)) or _is_real(value):
        return as_sx(value, quantity, error)
    raise error(f"{quantity}{where} must be a number or a casadi.SX expression, got {_type_name(value)}")


def _stack(rows, quantity: str, error: type) -> ca.SX:
    try:
        return ca.vertcat(*rows)
    except RuntimeError:
        shapes = ", ".join(f"{r.size1()} x {r.size2()}" for r in rows)
        raise error(f"{quantity}: its rows have different widths ({shapes}) and cannot be stacked") from None


def _row(items, quantity: str, where: str, error: type) -> ca.SX:
    parts = [_entry(v, quantity, f"{where}[{j}]", error) for j, v in enumerate(items)]
    try:
        return ca.horzcat(*parts)
    except RuntimeError:
        shapes = ", ".join(f"{r.size1()} x {r.size2()}" for r in parts)
        raise error(f"{quantity}{where}: its entries have different heights ({shapes}) and cannot be put side by "
                    "side") from None


def _from_sequence(seq, quantity: str, error: type) -> ca.SX:
    if not _is_casadi(seq):  # numbers only: NumPy's rules (nested lists are rows)
        try:
            arr = np.asarray(seq)
        except (TypeError, ValueError):  # ragged nesting
            raise error(f"{quantity}: its rows have different lengths") from None
        if arr.dtype == object:
            return _from_object_array(arr, quantity, error)
        return _from_numbers(arr, quantity, error)
    rows = []
    for i, v in enumerate(seq):
        if isinstance(v, (list, tuple)) or isinstance(v, np.ndarray) and v.ndim == 1:
            rows.append(_row(v, quantity, f"[{i}]", error))
        else:
            rows.append(_entry(v, quantity, f"[{i}]", error))
    return _stack(rows, quantity, error)


def _from_object_array(arr: np.ndarray, quantity: str, error: type) -> ca.SX:
    if arr.ndim == 0:
        return _entry(arr.item(), quantity, "", error)
    if arr.ndim > 2:
        raise error(f"{quantity} must be a matrix, got an array with {arr.ndim} dimensions")
    if arr.ndim == 1:
        return _stack([_entry(v, quantity, f"[{i}]", error) for i, v in enumerate(arr)], quantity, error)
    return _stack([_row(r, quantity, f"[{i}]", error) for i, r in enumerate(arr)], quantity, error)


def check_number(value: Any, what: str, error: type = ModelError, above: Optional[float] = None,
                 at_least: Optional[float] = None) -> float:
    """``value`` as a finite float (not a bool), ``> above`` and ``>= at_least`` when given; else ``error``.

    NaN fails every test here (it is not finite), so it never slips through a ``v <= 0`` check.
    """
    if above is not None:
        kind = "a positive number" if above == 0 else f"a number > {above:g}"
    elif at_least is not None:
        kind = "a non-negative number" if at_least == 0 else f"a number >= {at_least:g}"
    else:
        kind = "a finite number"
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise error(f"{what} must be {kind}, got {value!r}")
    v = float(value)
    if not math.isfinite(v) or (above is not None and not v > above) or (at_least is not None and not v >= at_least):
        raise error(f"{what} must be {kind}, got {value!r}")
    return v


def check_count(value: Any, what: str, error: type = ModelError, at_least: int = 1) -> int:
    """``value`` as an int (not a bool) ``>= at_least``; else ``error``."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral) or value < at_least:
        kind = "a positive int" if at_least == 1 else f"an int >= {at_least}"
        raise error(f"{what} must be {kind}, got {value!r}")
    return int(value)


def check_numbers(values: Any, what: str, error: type = ModelError, allow_empty: bool = False) -> Tuple[float, ...]:
    """``values`` (a list, tuple or array; any shape, flattened) as a tuple of finite floats; else ``error``.

    Refused: a single number or string, None, booleans, complex numbers, other
    types, NaN and infinities, and (unless ``allow_empty``) an empty sequence.
    """
    if isinstance(values, ca.DM):
        values = np.array(values)
    if not isinstance(values, (list, tuple, np.ndarray, range)):
        raise error(f"{what} must be a list of numbers, got {_type_name(values)}")
    arr = values if isinstance(values, np.ndarray) else np.asarray(values, dtype=object)
    flat = arr.ravel()
    if arr.dtype.kind not in "iuf":  # check each entry: a list may mix in None, a string, a bool, a nested list
        for i, v in enumerate(flat):
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Real):
                raise error(f"{what} must hold real numbers, got {v!r} (entry {i + 1})")
    flat = flat.astype(float)
    if flat.size == 0 and not allow_empty:
        raise error(f"{what} is empty")
    if not np.all(np.isfinite(flat)):
        i = int(np.flatnonzero(~np.isfinite(flat))[0])
        raise error(f"{what} must be finite, got {float(flat[i])!r} (entry {i + 1})")
    return tuple(float(v) for v in flat)


def non_finite_constants(fn: ca.Function) -> list:
    """Non-finite constants appearing in the algorithm of an SX function."""
    bad = []
    for k in range(fn.n_instructions()):
        if fn.instruction_id(k) == ca.OP_CONST:
            c = fn.instruction_constant(k)
            if not math.isfinite(c):
                bad.append(c)
    return bad


#: Symbols a model may use besides its state while :func:`model_parameters` is active (a campaign's true plant).
_PARAMETERS: contextvars.ContextVar = contextvars.ContextVar("esiac_model_parameters", default=None)


@contextlib.contextmanager
def model_parameters(symbols: ca.SX):
    """While active, models may depend on ``symbols`` besides their state (a plant built with symbolic parameters).

    A robustness campaign calls the user's ``plant(**args)`` with the varied arguments as CasADi symbols inside
    this context, so ``System`` and the library's models accept them; such a ``System`` is a plant for
    simulation, never a design model.
    """
    token = _PARAMETERS.set(symbols)
    try:
        yield
    finally:
        _PARAMETERS.reset(token)


_MODEL_FOLDER: contextvars.ContextVar = contextvars.ContextVar("esiac_model_folder", default=None)


@contextlib.contextmanager
def model_folder(folder: str):
    """While a model file runs: the folder that relative file paths in it (a URDF, a MuJoCo model) start from."""
    token = _MODEL_FOLDER.set(folder)
    try:
        yield
    finally:
        _MODEL_FOLDER.reset(token)


def resolve_path(path) -> str:
    """``path`` as given when absolute or outside a model file; else joined to the model file's folder."""
    import os

    path = os.fspath(path)
    folder = _MODEL_FOLDER.get()
    if folder is None or os.path.isabs(path):
        return path
    return os.path.join(folder, path)


def parameter_symbols() -> ca.SX:
    """The symbols :func:`model_parameters` allows (an empty column outside it)."""
    extra = _PARAMETERS.get()
    return ca.SX(0, 1) if extra is None else extra


def check_expression(expr: ca.SX, x: ca.SX, quantity: str) -> None:
    """Check that ``expr`` depends on no symbol but ``x`` and holds no NaN/Inf constant."""
    extra = _PARAMETERS.get()
    fn = ca.Function("check", [x] + ([extra] if extra is not None else []), [expr], {"allow_free": True})
    if fn.has_free():
        names = sorted({s.name() for s in fn.free_sx()})
        msg = f"{quantity} uses symbol(s) {', '.join(names)} that are not elements of the state x"
        state = {x[i].name(): i for i in range(x.numel())}
        twins = [s for s in names if s in state]
        if twins:  # e.g. f built from a second ca.SX.sym("x", n)
            msg += (f" ({twins[0]} is another symbol with the name of x[{state[twins[0]]}]: build {quantity} "
                    "from the very x given to System, not from a second ca.SX.sym)")
        raise ModelError(msg)
    bad = non_finite_constants(fn)
    if bad:
        raise ModelError(f"{quantity} contains a non-finite constant ({bad[0]!r})")


def check_names(value: Optional[Sequence[str]], count: int, what: str, default_prefix: str) -> Tuple[str, ...]:
    """``value`` as a tuple of ``count`` distinct non-empty names, or ``<prefix>1, <prefix>2, ...`` when None."""
    if value is None:
        return tuple(f"{default_prefix}{i + 1}" for i in range(count))
    if isinstance(value, str):
        raise ModelError(f"{what} must be a list of strings, got a single string")
    try:
        names = tuple(value)
    except TypeError:
        raise ModelError(f"{what} must be a list of {count} strings, got {_type_name(value)}") from None
    if len(names) != count:
        raise ModelError(f"{what} has {len(names)} entries but there are {count}")
    for s in names:
        if not isinstance(s, str) or not s:
            raise ModelError(f"{what} must hold non-empty strings, got {s!r}")
    if len(set(names)) != len(names):
        raise ModelError(f"{what} holds duplicate names")
    return names


def check_units(value: Optional[Sequence[str]], count: int, what: str) -> Tuple[str, ...]:
    """``value`` as a tuple of ``count`` one-line unit strings (``""`` for none), or all ``""`` when None."""
    if value is None:
        return ("",) * count
    if isinstance(value, str):
        raise ModelError(f"{what} must be a list of {count} strings (one unit per entry), got a single string")
    try:
        units = tuple(value)
    except TypeError:
        raise ModelError(f"{what} must be a list of {count} strings (one unit per entry), got {_type_name(value)}") \
            from None
    if len(units) != count:
        raise ModelError(f"{what} has {len(units)} entries but there are {count}")
    for s in units:
        if not isinstance(s, str) or "\n" in s or "*/" in s or "/*" in s:
            raise ModelError(f"{what} must hold one-line strings (no comment delimiters), got {s!r}")
    return units
