"""Checks of the user's expressions and names, shared by the model and the design steps.

Every check raises :class:`~esiac_sym.errors.ModelError` in the user's words:
``as_sx`` converts input to CasADi SX (refusing MX and non-numeric values),
``check_expression`` refuses symbols other than the state and non-finite
constants, ``check_c_identifier`` refuses names that cannot prefix a C symbol,
``check_names`` validates signal names.
"""

from __future__ import annotations

import math
import re
from typing import Any, Optional, Sequence, Tuple

import casadi as ca
import numpy as np

from ..errors import ModelError

__all__ = ["C_KEYWORDS", "MAX_NAME_LENGTH", "check_c_identifier", "as_sx", "non_finite_constants", "check_expression",
           "check_names", "check_units"]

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
        raise ModelError(f"{what} {name!r} is not a valid C identifier (letters, digits and '_', not starting with a digit)")
    if name in C_KEYWORDS or name.lower().startswith("casadi"):
        raise ModelError(f"{what} {name!r} is a C keyword or a name reserved by the generated code")
    if name.startswith("_"):  # C reserves _X and __ names; a leading _ prefixes nothing well
        raise ModelError(f"{what} {name!r} starts with '_', which C reserves for the implementation")
    if len(name) > MAX_NAME_LENGTH:
        raise ModelError(f"{what} {name!r} is longer than {MAX_NAME_LENGTH} characters")
    return name


def as_sx(value: Any, quantity: str) -> ca.SX:
    """Convert ``value`` to SX, refusing MX and non-numeric input with a clear message."""
    if isinstance(value, ca.MX):
        raise ModelError(
            f"{quantity} is a casadi.MX expression; esiac_sym needs SX (build the model from ca.SX.sym)"
        )
    if isinstance(value, ca.SX):
        return value
    if isinstance(value, (list, tuple)) and any(isinstance(v, (ca.SX, ca.MX, list, tuple)) for v in value):
        rows = [ca.horzcat(*[as_sx(e, quantity) for e in v]) if isinstance(v, (list, tuple)) else as_sx(v, quantity)
                for v in value]
        return ca.vertcat(*rows)
    try:
        if isinstance(value, ca.DM):
            return ca.SX(value)
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ModelError(f"{quantity} must be a casadi.SX expression, got {type(value).__name__}") from None
    if arr.ndim > 2:
        raise ModelError(f"{quantity} must be a matrix, got an array with {arr.ndim} dimensions")
    return ca.SX(ca.DM(np.atleast_1d(arr) if arr.ndim < 2 else arr))


def non_finite_constants(fn: ca.Function) -> list:
    """Non-finite constants appearing in the algorithm of an SX function."""
    bad = []
    for k in range(fn.n_instructions()):
        if fn.instruction_id(k) == ca.OP_CONST:
            c = fn.instruction_constant(k)
            if not math.isfinite(c):
                bad.append(c)
    return bad


def check_expression(expr: ca.SX, x: ca.SX, quantity: str) -> None:
    """Check that ``expr`` depends on no symbol but ``x`` and holds no NaN/Inf constant."""
    fn = ca.Function("check", [x], [expr], {"allow_free": True})
    if fn.has_free():
        names = sorted({s.name() for s in fn.free_sx()})
        raise ModelError(
            f"{quantity} uses symbol(s) {', '.join(names)} that are not elements of the state x"
        )
    bad = non_finite_constants(fn)
    if bad:
        raise ModelError(f"{quantity} contains a non-finite constant ({bad[0]!r})")


def check_names(value: Optional[Sequence[str]], count: int, what: str, default_prefix: str) -> Tuple[str, ...]:
    """``value`` as a tuple of ``count`` distinct non-empty names, or ``<prefix>1, <prefix>2, ...`` when None."""
    if value is None:
        return tuple(f"{default_prefix}{i + 1}" for i in range(count))
    if isinstance(value, str):
        raise ModelError(f"{what} must be a list of strings, got a single string")
    names = tuple(value)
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
    units = tuple(value)
    if len(units) != count:
        raise ModelError(f"{what} has {len(units)} entries but there are {count}")
    for s in units:
        if not isinstance(s, str) or "\n" in s or "*/" in s or "/*" in s:
            raise ModelError(f"{what} must hold one-line strings (no comment delimiters), got {s!r}")
    return units
