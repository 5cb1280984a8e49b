"""Design stage, step 3c: the learning cost ``J`` of eqs. ``cost`` and ``cost_gen``.

``J = int_0^{t_f} F(z(t)) dt`` over one cycle. :class:`QuadraticCost` is the
paper's eq. ``cost``, ``Q1 int |q - q_d|^2 + Q2 int |q' - q_d'|^2``,
generalized: ``weights[k]`` weighs the k-th derivative of every tracking
error (``weights = (Q1, Q2)`` for the manipulator). :class:`CustomCost` takes
any ``F(z)``. The paper needs ``F(0) = 0`` and ``F(z) > 0`` for ``z != 0``;
both are checked (the latter at 200 seeded random ``z`` and on each unit
vector).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Sequence, Tuple

import casadi as ca
import numpy as np

from ..errors import DesignError
from ..model.expressions import as_sx, check_numbers

__all__ = ["QuadraticCost", "CustomCost", "CostSpec", "CostModel", "build_cost"]


@dataclass(frozen=True)
class QuadraticCost:
    """``F(z) = sum_i sum_k weights[k] (e_i^(k))^2``; default weight 1 on every derivative.

    Parameters
    ----------
    weights : sequence of float
        One finite, non-negative weight per derivative order ``k = 0 .. r - 1``
        (``(Q1, Q2)`` of eq. ``cost`` for the manipulator); empty (the
        default): weight 1 on every derivative. Orders beyond the weights
        given get none, which :func:`build_cost` refuses (``F`` must be
        positive away from zero).

    Raises
    ------
    DesignError
        A weight that is not a finite, non-negative number.

    Examples
    --------
    >>> import esiac_sym as es
    >>> cost = es.build_cost(es.QuadraticCost(weights=(1.0, 0.5)), [2], t_f=4.0)
    >>> cost.description, float(cost.F([1.0, 2.0]))
    ('1 |e^(0)|^2 + 0.5 |e^(1)|^2', 3.0)
    """

    weights: Sequence[float] = ()

    def __post_init__(self) -> None:
        w = check_numbers(self.weights, "QuadraticCost weights (one per derivative order)", DesignError,
                          allow_empty=True)
        if any(v < 0 for v in w):
            raise DesignError(f"QuadraticCost weights must be finite and non-negative, got {list(w)}")
        object.__setattr__(self, "weights", w)


@dataclass(frozen=True)
class CustomCost:
    """``F(z)``: a callable taking the SX tracking-error vector ``z`` and returning a scalar SX.

    Parameters
    ----------
    F : callable
        ``z -> F(z)``, a scalar SX expression of the error vector ``z`` only
        (``z = [z^1, ..., z^m]``, ``sum(r_i)`` entries), zero at zero and
        positive elsewhere (checked by :func:`build_cost`).
    description : str
        A one-line text for the summary, the record and the C comments
        (default ``"custom F(z)"``).

    Raises
    ------
    DesignError
        ``F`` not callable, or a ``description`` that is empty, spans lines
        or holds a C comment delimiter.

    Examples
    --------
    >>> import casadi as ca
    >>> import esiac_sym as es
    >>> cost = es.build_cost(es.CustomCost(lambda z: ca.sumsqr(z) ** 2, "quartic"), [2], t_f=4.0)
    >>> cost.description, float(cost.F([1.0, 1.0]))
    ('quartic', 4.0)
    """

    F: Callable[[ca.SX], ca.SX]
    description: str = "custom F(z)"

    def __post_init__(self) -> None:
        if not callable(self.F):
            raise DesignError(f"CustomCost F must be a callable z -> scalar SX, got {type(self.F).__name__}")
        if not isinstance(self.description, str) or not self.description.strip() \
                or any(c in self.description for c in ("\n", "*/", "/*")):
            raise DesignError("CustomCost description must be a non-empty one-line string (no comment delimiters), "
                              f"got {self.description!r}")


CostSpec = (QuadraticCost, CustomCost)


@dataclass(frozen=True)
class CostModel:
    """``F`` as a function of ``z`` (``F(z) -> F``) and the cycle length ``t_f``.

    Made by :func:`build_cost`.

    Parameters
    ----------
    F : casadi.Function
        ``z -> F``, the integrand of eq. ``cost``.
    description : str
        ``F`` as text (e.g. ``"1 |e^(0)|^2 + 1 |e^(1)|^2"``).
    weights : tuple of float
        The weights per derivative order of a quadratic cost (empty for a custom one).
    t_f : float
        The cycle length: ``J = int_0^{t_f} F(z(t)) dt``.
    """

    F: ca.Function = field(repr=False)
    description: str
    weights: Tuple[float, ...]
    t_f: float

    def to_dict(self) -> dict:
        return {"F": self.description, "weights": list(self.weights), "t_f": self.t_f}


def build_cost(spec, relative_degree: Sequence[int], t_f: float) -> CostModel:
    """Build ``F(z)`` for the error vector ``z = [z^1, ..., z^m]`` and check it.

    Parameters
    ----------
    spec : QuadraticCost, CustomCost or None
        The cost; None: ``QuadraticCost()`` (weight 1 on every derivative).
    relative_degree : sequence of int
        ``(r_1, ..., r_m)``: ``z`` has ``sum(r_i)`` entries.
    t_f : float
        The cycle length.

    Returns
    -------
    CostModel
        ``F`` as a CasADi function of ``z``, its description, weights and ``t_f``.

    Raises
    ------
    DesignError
        Negative or non-finite weights, an ``F`` that is not a scalar of ``z``,
        not zero at zero, or not positive away from zero.

    Examples
    --------
    >>> import esiac_sym as es
    >>> es.build_cost(None, [2], t_f=4.0)
    CostModel(description='1 |e^(0)|^2 + 1 |e^(1)|^2', weights=(1.0, 1.0), t_f=4.0)
    >>> es.build_cost(es.QuadraticCost(weights=(1.0, 0.0)), [2], t_f=4.0)
    Traceback (most recent call last):
    ...
    esiac_sym.errors.DesignError: cost F(z) is not positive at z = [0.0, 1.0] (F = 0); ...
    """
    rd = tuple(relative_degree)
    n = sum(rd)
    z = ca.SX.sym("z", n)
    if spec is None:
        spec = QuadraticCost()
    if isinstance(spec, QuadraticCost):
        rmax = max(rd)
        w = tuple(float(v) for v in spec.weights) if len(spec.weights) else (1.0,) * rmax
        if not all(np.isfinite(w)) or any(v < 0 for v in w):
            raise DesignError(f"cost weights must be finite and non-negative, got {list(spec.weights)}")
        terms, off = [], 0
        for r in rd:
            for k in range(r):
                if k < len(w) and w[k] != 0:
                    terms.append(w[k] * z[off + k] ** 2)
            off += r
        F = ca.sum1(ca.vertcat(*terms)) if terms else ca.SX(0)
        desc = " + ".join(f"{v:g} |e^({k})|^2" for k, v in enumerate(w))
        weights = w
    elif isinstance(spec, CustomCost):
        try:
            F = spec.F(z)
        except Exception as exc:  # noqa: BLE001 - user code
            raise DesignError(f"cost F(z) raised {type(exc).__name__}: {exc}") from None
        F = as_sx(F, "cost F(z)", DesignError)
        if F.numel() != 1:
            raise DesignError(f"cost F(z) must return a scalar casadi.SX expression of z, "
                              f"got {F.size1()} x {F.size2()}")
        desc, weights = spec.description, ()
    else:
        raise DesignError(f"cost must be QuadraticCost or CustomCost, got {type(spec).__name__}")
    fn = ca.Function("F", [z], [F], ["z"], ["F"], {"allow_free": True})
    if fn.has_free():
        raise DesignError("cost F(z) uses symbols other than z")
    if abs(float(fn(np.zeros(n)))) > 1e-12:
        raise DesignError(f"cost F(0) = {float(fn(np.zeros(n))):g}; the paper needs F(0) = 0")
    rng = np.random.default_rng(1)
    probes = np.hstack([np.eye(n), rng.standard_normal((n, 200))])
    vals = np.array(fn.map(probes.shape[1])(probes)).ravel()
    if not np.all(vals > 0):
        j = int(np.flatnonzero(~(vals > 0))[0])
        raise DesignError(
            f"cost F(z) is not positive at z = {np.round(probes[:, j], 4).tolist()} (F = {vals[j]:g}); "
            "the paper needs F(z) > 0 for z != 0 (give a positive weight to every derivative order)"
        )
    return CostModel(F=fn, description=desc, weights=weights, t_f=float(t_f))
