"""Numbers as the tool writes them: one place for the digits of records, reports and summaries.

Records (:func:`round_sig`, :func:`round_to`, :func:`roundoff`): a value that results from floating-point
computation (a singular value from LAPACK, an eigenvalue, a cost integrated over a cycle) differs in its last
bits between CPUs, BLAS builds and thread counts, so files carry it rounded: to
:data:`DIAGNOSTIC_DIGITS` significant digits, to the absolute accuracy its computation fixes, or, at
round-off level, as ``"< 1e-12"`` or its decade. Text (:func:`fmt`, :func:`fmt_vector`): ``%g`` with a
given number of significant digits, ``"n/a"`` for None, never ``"-0"``.
"""

from __future__ import annotations

import math
from typing import Optional

import numpy as np

__all__ = ["DIAGNOSTIC_DIGITS", "ROUNDOFF_FLOOR", "ROUNDOFF_CEILING", "EXACT_DIGITS", "PCT_FLOOR", "TEXT_DIGITS",
           "round_sig", "round_to", "roundoff", "decade", "fmt", "fmt_vector", "fmt_roundoff", "fmt_equals",
           "fmt_zero", "fmt_percent"]

#: Significant digits of every floating-point diagnostic written to a file.
DIAGNOSTIC_DIGITS = 6
#: Values below this (in absolute value) are round-off and written as ``"< 1e-12"``.
ROUNDOFF_FLOOR = 1e-12
#: Digits to which a full-precision number (a gain, an entry of ``P``, a C literal) must agree.
EXACT_DIGITS = 12
#: Round-off-level values (deviations of two evaluations of one formula) between the floor and this are written
#: as the decade above them (``"< 1e-11"``): their digits are another machine's rounding.
ROUNDOFF_CEILING = 1e-9
#: A relative change below this (in %) is round-off: ``ROUNDOFF_FLOOR`` relative.
PCT_FLOOR = 100 * ROUNDOFF_FLOOR
#: Significant digits of the numbers in report tables and text (``report.json`` keeps 6).
TEXT_DIGITS = 4


def round_sig(value, digits: int = DIAGNOSTIC_DIGITS):
    """``value`` with every float rounded to ``digits`` significant digits (lists, tuples, dicts recursively).

    Integers, bools, strings, None and non-finite floats are kept as they are.
    """
    if isinstance(value, bool) or value is None or isinstance(value, (int, str)):
        return value
    if isinstance(value, float) or hasattr(value, "dtype") and getattr(value, "ndim", 1) == 0:
        v = float(value)
        if not math.isfinite(v) or v == 0.0:
            return v
        return float(f"{v:.{digits - 1}e}")
    if isinstance(value, dict):
        return {k: round_sig(v, digits) for k, v in value.items()}
    if isinstance(value, (list, tuple)) or hasattr(value, "tolist"):
        seq = value.tolist() if hasattr(value, "tolist") else value
        if not isinstance(seq, list):
            return round_sig(seq, digits)
        return [round_sig(v, digits) for v in seq]
    return value


def decade(quantum: float) -> float:
    """The power of ten at or below ``quantum`` > 0: the place a number of that accuracy is written to (its last
    digit is then uncertain by at most the accuracy)."""
    e = math.floor(math.log10(quantum))
    return 10.0 ** (e + 1) if 10.0 ** (e + 1) <= quantum else 10.0 ** e


def round_to(value, quantum: float, digits: int = DIAGNOSTIC_DIGITS):
    """``value`` written to its absolute accuracy ``quantum``: rounded to :func:`decade` ``(quantum)``.

    For a number whose computation fixes it only to within ``quantum`` (a Hessian entry of an integrated
    cost, an eigenvector of close eigenvalues): the digits below that place are another machine's rounding,
    so they are not written (an entry below half that place is written as 0). Never more than
    ``digits`` significant digits. Lists, tuples and dicts recursively; ``None``, integers, strings and
    non-finite floats unchanged.
    """
    if isinstance(value, dict):
        return {k: round_to(v, quantum, digits) for k, v in value.items()}
    if isinstance(value, (list, tuple)) or hasattr(value, "tolist") and getattr(value, "ndim", 0) > 0:
        return [round_to(v, quantum, digits) for v in (value.tolist() if hasattr(value, "tolist") else value)]
    if isinstance(value, bool) or value is None or isinstance(value, (int, str)):
        return value
    v = float(value)
    if not math.isfinite(v):
        return v
    if not (math.isfinite(quantum) and quantum > 0):
        return round_sig(v, digits)
    q = decade(quantum)
    places = -int(round(math.log10(q)))
    r = float(f"{v:.{places}f}") if places > 0 else float(round(v / q) * q)
    return round_sig(r, digits) + 0.0  # + 0.0: no "-0.0"


def roundoff(value: float, floor: float = ROUNDOFF_FLOOR, digits: int = 2, ceiling: Optional[float] = None):
    """A round-off-level quantity for a file: ``"< floor"`` below ``floor``; below ``ceiling`` the decade above
    it (``"< 1e-11"`` for 1.9e-12: only its order is fixed); else rounded to ``digits``."""
    v = float(value)
    if math.isfinite(v) and abs(v) < floor:
        return f"< {floor:g}"
    if ceiling is not None and math.isfinite(v) and abs(v) < ceiling:
        return f"< {10.0 ** (math.floor(math.log10(abs(v))) + 1):g}"
    return round_sig(v, digits)


def fmt(value, digits: int = TEXT_DIGITS, none: str = "n/a") -> str:
    """``value`` as text with ``digits`` significant digits (``%g``): ``none`` for None, never ``"-0"``, and a
    value that is not a number as its ``str``."""
    if value is None:
        return none
    try:
        x = float(value)
    except (TypeError, ValueError):
        return str(value)
    return format(x + 0.0 if x == 0 else x, f".{digits}g")


def fmt_vector(values, digits: int = TEXT_DIGITS, brackets: str = "()") -> str:
    """Every entry of ``values`` by :func:`fmt`, comma-separated, in ``brackets``."""
    return brackets[0] + ", ".join(fmt(v, digits) for v in np.asarray(values, dtype=float).ravel()) + brackets[1]


def fmt_roundoff(value) -> str:
    """A round-off-level quantity (a deviation, a residual) as the record writes it (:func:`roundoff`)."""
    if value is None:
        return "n/a"
    r = roundoff(float(value), ROUNDOFF_FLOOR, 2, ROUNDOFF_CEILING)
    return r if isinstance(r, str) else format(r, ".2g")


def fmt_equals(value) -> str:
    """``"= 3e-06"`` or ``"< 1e-12"``: a round-off-level quantity after its name."""
    t = fmt_roundoff(value)
    return t if t.startswith("<") else "= " + t


def fmt_zero(value) -> str:
    """A value whose zero is round-off (an ISS margin, J on the reference): ``"< 1e-12"`` there, else
    :data:`TEXT_DIGITS` digits. Below the floor the digits (and the sign) are noise that differs between CPUs."""
    if value is None:
        return "n/a"
    x = float(value)
    if math.isfinite(x) and abs(x) < ROUNDOFF_FLOOR:
        return f"< {ROUNDOFF_FLOOR:g}"
    return fmt(x)


def fmt_percent(value: Optional[float]) -> str:
    """A signed percentage, ``"-27.23 %"``; ``"< 1e-10 %"`` at round-off level; "n/a" for None."""
    if value is None or not math.isfinite(value):
        return "n/a"
    if abs(value) < PCT_FLOOR:
        return f"< {PCT_FLOOR:g} %"
    return format(float(value), f"+.{TEXT_DIGITS}g") + " %"
