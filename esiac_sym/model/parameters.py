"""Physical parameters of a mechanical model declared uncertain: :class:`Parameters` (beyond the paper).

A robot's unknowns are physical: the mass a gripper holds, a link's mass, a friction coefficient. The
rigid-body dynamics ``H(q, theta) q'' + C(q, q', theta) q' + G(q, theta) = tau`` are linear (affine) in
such parameters: in masses, first moments ``m c`` and inertias, and in viscous friction. A mechanical
``System`` (:meth:`esiac_sym.System.mechanical`) can declare some of its symbols uncertain with a prior
range; its ``f`` and ``g`` are then the model at the nominal values, and :class:`Parameters` keeps the
model in the symbols:

* ``M(x, theta)``, ``fM(x, theta)`` and the inverse dynamics ``ID(w, theta) = M w - fM``, affine in
  ``theta`` (checked: their Jacobian in ``theta`` does not depend on ``theta``);
* :meth:`Parameters.regressor`: ``Y(x, w) = d ID / d theta``, exact: ``ID(w, theta) = ID(w, theta_0) +
  Y(x, w) (theta - theta_0)``;
* :meth:`Parameters.plant`: ``f(x, theta)``, ``g(x, theta)``, the true plant at any parameter values.

:class:`esiac_sym.PhysicalParameters` designs the certainty-equivalence controller for them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Optional, Sequence, Tuple

import casadi as ca
import numpy as np

from ..errors import ModelError
from .expressions import check_names, check_units

__all__ = ["Parameters", "system_at"]


@dataclass(frozen=True)
class Parameters:
    """Symbols of a mechanical model declared uncertain, with their prior ranges (not in the paper).

    Given to :meth:`esiac_sym.System.mechanical` (``parameters=``), whose ``M``, ``fM`` and inverse
    dynamics may then use the symbols; :func:`esiac_sym.library.from_urdf` builds one for a
    :class:`~esiac_sym.library.Payload` with a mass range.

    Parameters
    ----------
    symbols : casadi.SX
        k x 1 vector of pure symbols (a link mass, a payload's mass, a friction coefficient).
    prior : (sequence of float, sequence of float)
        ``(lower, upper)``, k finite numbers each, ``lower <= upper``: the range the true values are known
        to lie in. The estimate is kept in this box unless the estimator states its own bounds.
    nominal : sequence of float, optional
        The values the design model (the System's ``f``, ``g``) uses, and where the estimate starts unless
        the estimator says otherwise. Default: the prior's lower bounds (e.g. no payload).
    names, units : sequence of str, optional
        One per symbol (default: the symbols' names, no unit).
    source : optional
        What declared them, when a model builder did (``from_urdf``: the
        :class:`~esiac_sym.library.Payload` with its mass range).
    x, f0, gB, M, fM, inverse_dynamics : optional
        Set by :meth:`esiac_sym.System.mechanical`, not by the user: the state
        and the mechanical form in ``x`` and the symbols (``M(x, theta)``,
        ``fM(x, theta)``, ``w -> ID(w, theta)``).

    Raises
    ------
    ModelError
        Symbols that are not pure, a prior of the wrong size, not finite or with ``lower > upper``, a
        ``nominal`` of the wrong size or not finite, or names/units that do not fit.

    Examples
    --------
    >>> import casadi as ca
    >>> import esiac_sym as es
    >>> x, m = ca.SX.sym("x", 2), ca.SX.sym("m")
    >>> s = es.System.mechanical(name="cart", x=x, f0=ca.vertcat(x[1], 0), gB=ca.vertcat(0, 1), M=1 + m,
    ...                          fM=-0.5 * x[1], h=x[0], domain=([-1, -1], [1, 1]),
    ...                          parameters=es.Parameters(m, prior=([0.0], [2.0]), units=["kg"]))
    >>> s.parameters.names, s.parameters.nominal, str(s.form.M)
    (('m',), (0.0,), '1')
    >>> str(s.parameters.regressor(ca.SX.sym("w")))
    'w'
    """

    symbols: ca.SX
    prior: Tuple[Tuple[float, ...], Tuple[float, ...]]
    nominal: Optional[Sequence[float]] = None
    names: Optional[Sequence[str]] = None
    units: Optional[Sequence[str]] = None
    #: set by System.mechanical: the form in x and the symbols, and the state
    x: Optional[ca.SX] = field(default=None, repr=False, compare=False)
    f0: Optional[ca.SX] = field(default=None, repr=False, compare=False)
    gB: Optional[ca.SX] = field(default=None, repr=False, compare=False)
    M: Optional[ca.SX] = field(default=None, repr=False, compare=False)
    fM: Optional[ca.SX] = field(default=None, repr=False, compare=False)
    inverse_dynamics: Optional[Callable[[ca.SX], ca.SX]] = field(default=None, repr=False, compare=False)
    #: what declared them, when a builder did (from_urdf: the Payload with its mass range)
    source: Any = field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        sym = self.symbols
        if not isinstance(sym, ca.SX) or sym.numel() == 0 or not all(sym[i].is_symbolic() for i in range(sym.numel())):
            raise ModelError("parameters: symbols must be a non-empty vector of pure SX symbols (ca.SX.sym)")
        sym = ca.reshape(sym, sym.numel(), 1)
        object.__setattr__(self, "symbols", sym)
        k = sym.numel()
        try:
            lo, hi = self.prior
            lo = tuple(float(v) for v in np.asarray(lo, dtype=float).ravel())
            hi = tuple(float(v) for v in np.asarray(hi, dtype=float).ravel())
        except (TypeError, ValueError):
            raise ModelError(f"parameters: prior must be (lower, upper) with {k} numbers each, got "
                             f"{self.prior!r}") from None
        if len(lo) != k or len(hi) != k:
            raise ModelError(f"parameters: prior must have {k} lower and {k} upper bounds (one per symbol), got "
                             f"{len(lo)} and {len(hi)}")
        bad = [i for i in range(k) if not (math.isfinite(lo[i]) and math.isfinite(hi[i]) and lo[i] <= hi[i])]
        if bad:
            raise ModelError(f"parameters: prior of {sym[bad[0]].name()} is [{lo[bad[0]]}, {hi[bad[0]]}]: it must "
                             "be finite with lower <= upper")
        object.__setattr__(self, "prior", (lo, hi))
        nom = lo if self.nominal is None else self.nominal
        try:
            nom = tuple(float(v) for v in np.asarray(nom, dtype=float).ravel())
        except (TypeError, ValueError):
            raise ModelError(f"parameters: nominal must be {k} numbers, got {self.nominal!r}") from None
        if len(nom) != k or not all(math.isfinite(v) for v in nom):
            raise ModelError(f"parameters: nominal must be {k} finite numbers, got {self.nominal!r}")
        object.__setattr__(self, "nominal", nom)
        names = [sym[i].name() for i in range(k)] if self.names is None else self.names
        object.__setattr__(self, "names", check_names(names, k, "parameters: names", "theta"))
        object.__setattr__(self, "units", check_units(self.units, k, "parameters: units"))

    @property
    def k(self) -> int:
        """The number of parameters."""
        return self.symbols.numel()

    def depends(self, expr: ca.SX) -> bool:
        """Whether ``expr`` uses any of the symbols."""
        return bool(ca.depends_on(ca.densify(ca.vec(ca.SX(expr))), self.symbols)) if ca.SX(expr).numel() else False

    def at(self, expr: ca.SX, values) -> ca.SX:
        """``expr`` with the symbols replaced by ``values`` (numbers or SX)."""
        vals = values if isinstance(values, ca.SX) else ca.SX(ca.DM(np.asarray(values, dtype=float)))
        return ca.substitute(ca.SX(expr), self.symbols, ca.reshape(vals, self.k, 1))

    def _tau(self, w: ca.SX) -> ca.SX:
        """``ID(w, theta)`` in the symbols: the inverse dynamics when given, else ``M w - fM``."""
        if self.inverse_dynamics is not None:
            return ca.SX(self.inverse_dynamics(w))
        return ca.mtimes(self.M, w) - self.fM

    def apply(self, w: ca.SX, theta) -> ca.SX:
        """The inverse dynamics ``ID(w, theta) = M(x, theta) w - fM(x, theta)`` at ``theta`` (numbers or SX)."""
        return self.at(self._tau(w), theta)

    def regressor(self, w: ca.SX) -> ca.SX:
        """``Y(x, w) = d ID(w, theta) / d theta`` (p x k), exact and free of ``theta`` (the dynamics are affine)."""
        return ca.jacobian(self._tau(w), self.symbols)

    def plant(self, theta) -> Tuple[ca.SX, ca.SX]:
        """``(f, g)`` of the model at ``theta``: ``f0 + gB M^-1 fM`` and ``gB M^-1``, in the System's ``x``."""
        M, fM = self.at(self.M, theta), self.at(self.fM, theta)
        p = M.size1()
        return self.f0 + ca.mtimes(self.gB, ca.solve(M, fM)), ca.mtimes(self.gB, ca.solve(M, ca.SX.eye(p)))

    def to_dict(self) -> dict:
        return {"names": list(self.names), "units": list(self.units), "nominal": list(self.nominal),
                "prior": [list(self.prior[0]), list(self.prior[1])],
                "model": "affine in the parameters (mechanical form M(x, theta), fM(x, theta))"}

    @staticmethod
    def attach(par: "Parameters", x: ca.SX, f0: ca.SX, gB: ca.SX, M: ca.SX, fM: ca.SX, h: ca.SX,
               inverse_dynamics: Optional[Callable[[ca.SX], ca.SX]]) -> "Parameters":
        """``par`` with the model in the symbols, after checking where they may appear and that it is affine."""
        if not isinstance(par, Parameters):
            raise ModelError(f"parameters must be an es.Parameters, got {type(par).__name__}")
        for what, expr in (("f0", f0), ("gB", gB), ("h", h)):
            if par.depends(expr):
                raise ModelError(f"parameters: {what} uses the uncertain parameters; they may appear in M, fM and "
                                 "the inverse dynamics only (the terms of H(q) q'' + C q' + G = tau)")
        allowed = ca.vertcat(ca.reshape(x, x.numel(), 1), par.symbols)
        tau_w = None
        w = ca.SX.sym("w", M.size1())
        if inverse_dynamics is not None:
            tau_w = ca.SX(inverse_dynamics(w))
        for what, expr in (("M", M), ("fM", fM), ("inverse_dynamics(w)", tau_w)):
            if expr is None:
                continue
            extra = [s.name() for s in ca.symvar(ca.SX(expr))
                     if not any(ca.is_equal(s, a) for a in ca.symvar(ca.vertcat(allowed, w)))]
            if extra:
                raise ModelError(f"parameters: {what} uses symbol(s) {', '.join(sorted(set(extra)))} that are neither "
                                 "the state nor the declared parameters")
            J = ca.jacobian(ca.vec(ca.densify(ca.SX(expr))), par.symbols)
            if ca.depends_on(ca.densify(ca.vec(J)), par.symbols):
                raise ModelError(f"parameters: {what} is not affine in the parameters "
                                 f"({', '.join(par.names)}); the regressor Y = d ID / d theta needs dynamics linear "
                                 "in them (masses, first moments, inertias, viscous friction)")
        return Parameters(symbols=par.symbols, prior=par.prior, nominal=par.nominal, names=par.names,
                          units=par.units, x=x, f0=f0, gB=gB, M=M, fM=fM, inverse_dynamics=inverse_dynamics,
                          source=par.source)


def system_at(system, values, name: Optional[str] = None):
    """The mechanical System ``system`` with its declared parameters at ``values`` (numbers): a true plant."""
    par = system.parameters
    vals = [float(v) for v in np.asarray(values, dtype=float).ravel()]
    if len(vals) != par.k:
        raise ModelError(f"{system.name}: {par.k} parameter values needed ({', '.join(par.names)}), got {len(vals)}")
    form = system.form
    return type(system).mechanical(
        name=name or system.name, x=system.x, f0=form.f0, gB=form.gB, M=par.at(par.M, vals), fM=par.at(par.fM, vals),
        h=system.h, domain=system.domain, inverse_dynamics=lambda w: par.apply(w, vals), gravity=form.gravity,
        state_names=system.state_names, input_names=system.input_names, output_names=system.output_names,
        state_units=system.state_units, input_units=system.input_units, output_units=system.output_units,
        time_unit=system.time_unit, input_limits=system.input_limits)


def nominal_of(par: Optional[Parameters], expr: Any) -> Any:
    """``expr`` at the nominal values when ``par`` is given (for the System's own ``f``, ``g``, form)."""
    return expr if par is None else par.at(expr, par.nominal)
