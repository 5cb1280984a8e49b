"""Design stage, step 2c: the reference ``y_d(t)`` and its derivatives (Assumption 3, eq. ``feedback``).

The controller always reads the reference as one stacked vector ``yd``: for
each output i, ``[y_id, y_id', ..., y_id^(r_i)]`` (length ``sum(r_i + 1)``).
A model either gives ``y_d(t)`` symbolically, and the derivatives come from
CasADi differentiation, or leaves it to run time (the caller passes ``yd``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional, Sequence, Tuple

import casadi as ca

from ..errors import DesignError
from ..model.expressions import non_finite_constants

__all__ = ["Reference", "ReferenceModel", "build_reference", "reference_layout"]


@dataclass(frozen=True)
class Reference:
    """The desired output trajectory.

    Use :meth:`symbolic` for a closed-form ``y_d(t)`` or :meth:`runtime` when
    the stacked ``yd`` vector is supplied at run time.
    """

    t: Optional[ca.SX] = None
    yd: Optional[ca.SX] = None

    @staticmethod
    def symbolic(t: ca.SX, yd) -> "Reference":
        """``y_d(t)``: ``t`` a scalar ``ca.SX.sym``, ``yd`` an m x 1 SX expression of ``t`` only."""
        return Reference(t=t, yd=yd)

    @staticmethod
    def runtime() -> "Reference":
        """The stacked ``yd`` is an input of the controller, supplied by the caller."""
        return Reference()


def reference_layout(relative_degree: Sequence[int], output_names: Sequence[str]) -> Tuple[str, ...]:
    """Names of the entries of the stacked ``yd`` vector, e.g. ``("q1", "q1'", "q1''", ...)``."""
    return tuple(name + "'" * k for name, r in zip(output_names, relative_degree) for k in range(r + 1))


@dataclass(frozen=True)
class ReferenceModel:
    """The reference as the controller consumes it."""

    kind: str
    layout: Tuple[str, ...]
    generator: Optional[ca.Function] = field(default=None, repr=False)
    expression: Optional[str] = None

    @property
    def size(self) -> int:
        return len(self.layout)

    def to_dict(self) -> dict:
        return {"kind": self.kind, "size": self.size, "layout": list(self.layout), "expression": self.expression}


def build_reference(ref: Optional[Reference], relative_degree: Sequence[int],
                    output_names: Sequence[str]) -> ReferenceModel:
    """Differentiate a symbolic reference up to ``r_i`` (or describe the run-time input).

    Raises
    ------
    DesignError
        If ``t`` is not a scalar SX symbol, ``yd`` has the wrong size or depends
        on symbols other than ``t``.
    """
    layout = reference_layout(relative_degree, output_names)
    if ref is None or ref.yd is None:
        if ref is not None and ref.t is not None:
            raise DesignError("reference: t given without yd")
        return ReferenceModel(kind="runtime", layout=layout)
    t, yd = ref.t, ref.yd
    if isinstance(t, ca.MX) or isinstance(yd, ca.MX):
        raise DesignError("reference: t and yd must be casadi.SX, not MX")
    if not isinstance(t, ca.SX) or t.numel() != 1 or not t.is_valid_input():
        raise DesignError("reference: t must be a scalar symbol made by ca.SX.sym")
    if not isinstance(yd, ca.SX):
        try:
            yd = ca.SX(ca.DM(yd))
        except (TypeError, NotImplementedError, RuntimeError):
            raise DesignError(f"reference: yd must be an SX expression of t, got {type(yd).__name__}") from None
    m = len(relative_degree)
    if yd.shape == (1, m) and m > 1:
        yd = yd.T
    if yd.shape != (m, 1):
        raise DesignError(f"reference: yd must be m x 1 = {m} x 1, got {yd.size1()} x {yd.size2()}")
    fn = ca.Function("yd_check", [t], [yd], {"allow_free": True})
    if fn.has_free():
        names = sorted({s.name() for s in fn.free_sx()})
        raise DesignError(f"reference: yd uses symbol(s) {', '.join(names)} other than t")
    if non_finite_constants(fn):
        raise DesignError("reference: yd contains a non-finite constant")
    entries = []
    for i, r in enumerate(relative_degree):
        e = yd[i]
        for _ in range(r + 1):
            entries.append(e)
            e = ca.jacobian(e, t)
    gen = ca.Function("reference", [t], [ca.vertcat(*entries)], ["t"], ["yd"])
    return ReferenceModel(kind="symbolic", layout=layout, generator=gen, expression=str(yd))
