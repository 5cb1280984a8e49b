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
from ..model.expressions import as_sx, non_finite_constants

__all__ = ["Reference", "ReferenceModel", "build_reference", "reference_layout"]


@dataclass(frozen=True)
class Reference:
    """The desired output trajectory.

    Use :meth:`symbolic` for a closed-form ``y_d(t)`` or :meth:`runtime` when
    the stacked ``yd`` vector is supplied at run time. ``t`` and ``yd`` are
    checked when the reference is built (``yd`` may be SX, numbers or a list);
    its size against the outputs when the design runs.

    Parameters
    ----------
    t : casadi.SX, optional
        The time, a scalar symbol made by ``ca.SX.sym``; None (with ``yd``
        None) for a run-time reference.
    yd : casadi.SX, optional
        ``y_d(t)``, m x 1, an expression of ``t`` only (SX, numbers or a list
        of them); None for a run-time reference.

    Raises
    ------
    DesignError
        ``t`` without ``yd``, MX instead of SX, ``t`` not a scalar symbol, an
        empty ``yd``, a ``yd`` that uses other symbols than ``t`` or holds a
        non-finite constant.

    Examples
    --------
    >>> import casadi as ca
    >>> import esiac_sym as es
    >>> t = ca.SX.sym("t")
    >>> ref = es.Reference.symbolic(t, ca.sin(t))
    >>> es.build_reference(ref, [2], ["theta"]).layout
    ('theta', "theta'", "theta''")
    >>> es.Reference.runtime().yd is None
    True
    """

    t: Optional[ca.SX] = None
    yd: Optional[ca.SX] = None

    def __post_init__(self) -> None:
        """Everything that needs no relative degree: ``t`` a scalar symbol, ``yd`` SX of ``t`` only, finite."""
        t, yd = self.t, self.yd
        if yd is None:
            if t is not None:
                raise DesignError("reference: t given without yd")
            return
        if isinstance(t, ca.MX) or isinstance(yd, ca.MX):
            raise DesignError("reference: t and yd must be casadi.SX, not MX")
        if not isinstance(t, ca.SX) or t.numel() != 1 or not t.is_valid_input():
            raise DesignError("reference: t must be a scalar symbol made by ca.SX.sym")
        yd = as_sx(yd, "reference: yd", DesignError)
        if yd.numel() == 0:
            raise DesignError("reference: yd is empty")
        fn = ca.Function("yd_check", [t], [yd], {"allow_free": True})
        if fn.has_free():
            names = sorted({s.name() for s in fn.free_sx()})
            twin = (f" ({t.name()} is another symbol of that name: build yd from the t given)" if t.name() in names
                    else "")
            raise DesignError(f"reference: yd uses symbol(s) {', '.join(names)} other than t{twin}")
        if non_finite_constants(fn):
            raise DesignError("reference: yd contains a non-finite constant")
        object.__setattr__(self, "yd", yd)

    @staticmethod
    def symbolic(t, yd=None) -> "Reference":
        """``y_d(t)``: ``t`` a scalar ``ca.SX.sym``, ``yd`` an m x 1 SX expression of ``t`` only.

        Or ``Reference.symbolic(lambda t: ...)``: a function of the time symbol (its result SX, numbers or a
        list of them), e.g. ``es.Reference.symbolic(lambda t: [0.3 * t / (1 + t), 0.5])``.
        """
        if yd is None and callable(t) and not isinstance(t, ca.SX):
            sym = ca.SX.sym("t")
            try:
                out = t(sym)
            except Exception as exc:  # noqa: BLE001 - user code
                raise DesignError(f"reference: yd(t) raised {type(exc).__name__}: {exc}") from None
            if isinstance(out, (list, tuple)):
                out = ca.vertcat(*[ca.SX(v) if not isinstance(v, ca.SX) else v for v in out])
            return Reference(t=sym, yd=out)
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
    """The reference as the controller consumes it.

    Made by :func:`build_reference`.

    Parameters
    ----------
    kind : {"symbolic", "runtime"}
        ``"symbolic"``: ``generator`` computes ``yd`` from ``t``;
        ``"runtime"``: the caller supplies the stacked ``yd``.
    layout : tuple of str
        Names of the entries of the stacked ``yd``, e.g. ``("q1", "q1'", "q1''", ...)``
        (length ``sum(r_i + 1)``).
    generator : casadi.Function, optional
        ``t -> yd``, the stacked reference and its derivatives (symbolic only).
    expression : str, optional
        ``y_d(t)`` as text, for the design record (symbolic only).
    """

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

    Parameters
    ----------
    ref : Reference or None
        The design's reference; None (or :meth:`Reference.runtime`) for a
        reference supplied at run time.
    relative_degree : sequence of int
        ``(r_1, ..., r_m)``: output i's reference is differentiated ``r_i`` times.
    output_names : sequence of str
        Names of the outputs, for the layout.

    Returns
    -------
    ReferenceModel
        Of kind ``"symbolic"`` (with ``generator``) or ``"runtime"``.

    Raises
    ------
    DesignError
        If ``yd`` has the wrong size (the rest is checked when the
        :class:`Reference` is built: ``t`` a scalar SX symbol, ``yd`` of ``t`` only),
        or ``ref`` is not a :class:`Reference`.

    Examples
    --------
    >>> import casadi as ca
    >>> import esiac_sym as es
    >>> t = ca.SX.sym("t")
    >>> rm = es.build_reference(es.Reference.symbolic(t, ca.sin(t)), [2], ["theta"])
    >>> rm.kind, rm.generator(0.0).full().ravel().tolist()
    ('symbolic', [0.0, 1.0, -0.0])
    """
    layout = reference_layout(relative_degree, output_names)
    if ref is not None and not isinstance(ref, Reference):
        raise DesignError(f"reference must be an es.Reference, got {type(ref).__name__}")
    if ref is None or ref.yd is None:
        return ReferenceModel(kind="runtime", layout=layout)
    t, yd = ref.t, ref.yd  # checked when the Reference was built
    m = len(relative_degree)
    if yd.shape == (1, m) and m > 1:
        yd = yd.T
    if yd.shape != (m, 1):
        raise DesignError(f"reference: yd must be m x 1 = {m} x 1, got {yd.size1()} x {yd.size2()}")
    entries = []
    for i, r in enumerate(relative_degree):
        e = yd[i]
        for _ in range(r + 1):
            entries.append(e)
            e = ca.jacobian(e, t)
    gen = ca.Function("reference", [t], [ca.vertcat(*entries)], ["t"], ["yd"])
    return ReferenceModel(kind="symbolic", layout=layout, generator=gen, expression=str(yd))
