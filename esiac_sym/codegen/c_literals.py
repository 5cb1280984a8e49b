"""The one C literal of a number: every generated file, the runtime, the FMU glue and the drivers use it.

A finite value is written with the shortest digits that round-trip in the build's type (``repr`` of
the double; for float, NumPy's shortest float32 digits and an ``f`` suffix). One rule for the values
C has no literal for: ``+-inf`` is ``(+-(T)HUGE_VAL)`` and NaN ``((T)NAN)`` (C99 ``<math.h>``), cast to
the type ``T`` the literal initializes (the build's real, or a named type such as the model's
``<name>_real`` or ``fmi2Real``).
"""

from __future__ import annotations

import math
from typing import Optional, Sequence

import numpy as np

__all__ = ["c_number", "c_array"]


def c_number(value, real: str = "double", ctype: Optional[str] = None) -> str:
    """``value`` as a C literal of the build's type ``real`` (``"double"`` or ``"float"``).

    Parameters
    ----------
    value : float
    real : {"double", "float"}
        The precision of the digits (and the ``f`` suffix).
    ctype : str, optional
        The C type of a non-finite value's cast (default ``real``).

    Returns
    -------
    str

    Examples
    --------
    >>> c_number(0.1), c_number(0.1, "float"), c_number(float("-inf"), "double", "m_real")
    ('0.1', '1.e-01f', '(-(m_real)HUGE_VAL)')
    """
    v = float(value)
    t = ctype or real
    if math.isnan(v):
        return f"(({t})NAN)"
    if math.isinf(v):
        return f"({'-' if v < 0 else ''}({t})HUGE_VAL)"
    if real == "float":
        return np.format_float_scientific(np.float32(v), unique=True, exp_digits=2) + "f"
    return repr(v)


def c_array(values: Sequence[float], real: str = "double", ctype: Optional[str] = None) -> str:
    """``{a, b, ...}``: an initializer of :func:`c_number` literals (``{0.0}`` for no values: C has no empty one)."""
    vals = [c_number(v, real, ctype) for v in values] or [c_number(0.0, real, ctype)]
    return "{" + ", ".join(vals) + "}"
