"""The user's control-affine model: :class:`System` and its :class:`MechanicalForm`.

A model is ``xdot = f(x) + g(x) u, y = h(x)`` (eq. ``model`` of the paper with
``Delta f = 0``), given as CasADi SX expressions of one state vector ``x`` and
a box ``X = [lower, upper]`` on which the paper's assumptions are checked.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Optional, Tuple

import casadi as ca
import numpy as np

from ..errors import ModelError
from .expressions import as_sx, check_c_identifier, check_expression, check_names, check_units, parameter_symbols
from .parameters import Parameters

__all__ = ["System", "MechanicalForm", "json_float"]


@dataclass(frozen=True)
class MechanicalForm:
    """The factors of a system whose input enters through an inverse matrix.

    ``f = f0 + gB M^{-1} fM`` and ``g = gB M^{-1}`` with ``M(x)`` p x p and
    nonsingular on the domain: the form of mechanical systems
    ``H(q) q'' + C q' + G = tau`` (``f0 = [q'; 0]``, ``gB = [0; I]``, ``M = H``,
    ``fM = -(C q' + G)``). Knowing it, :func:`esiac_sym.linearize` never
    differentiates through ``M^{-1}`` and the controller applies
    ``A^{-1} = M Abar^{-1}`` without inverting ``M`` (see
    :meth:`System.mechanical`).

    Parameters
    ----------
    f0 : casadi.SX
        n x 1 drift part outside the inverse, a function of ``x`` (``[q'; 0]``).
    gB : casadi.SX
        n x p matrix in front of ``M^{-1}`` (``[0; I]``).
    M : casadi.SX
        p x p matrix, nonsingular on the domain (the inertia matrix ``H(q)``).
    fM : casadi.SX
        p x 1 (``-(C q' + G)``).
    inverse_dynamics : callable, optional
        ``w -> M w - fM`` as an SX expression (e.g. recursive Newton-Euler);
        None: the product ``M w - fM``.
    gravity : 3 floats, optional
        The gravity vector [m/s^2, base frame] the dynamics were built with,
        when the model states it (:func:`esiac_sym.library.from_urdf`); a
        ``MuJoCoPlant`` of the same robot then runs with it. None: not stated.

    Examples
    --------
    >>> import casadi as ca
    >>> import esiac_sym as es
    >>> x = ca.SX.sym("x", 2)
    >>> s = es.System.mechanical(name="mass", x=x, f0=ca.vertcat(x[1], 0), gB=ca.vertcat(0, 1),
    ...                          M=ca.SX(2.0), fM=-x[1], h=x[0], domain=([-1, -1], [1, 1]))
    >>> s.form.M.shape, str(s.g[1])
    ((1, 1), '0.5')
    """

    f0: ca.SX
    gB: ca.SX
    M: ca.SX
    fM: ca.SX
    inverse_dynamics: Optional[Any] = None
    gravity: Optional[Tuple[float, float, float]] = None

    def apply(self, w: ca.SX) -> ca.SX:
        """``M w - fM``: by the inverse dynamics when given (e.g. recursive Newton-Euler), else by product."""
        if self.inverse_dynamics is not None:
            return as_sx(self.inverse_dynamics(w), "form.inverse_dynamics(w)")
        return ca.mtimes(self.M, w) - self.fM

    def to_dict(self) -> dict:
        return {"kind": "mechanical", "M": f"{self.M.size1()} x {self.M.size2()}",
                "inverse_dynamics": self.inverse_dynamics is not None}


@dataclass(frozen=True)
class System:
    """A control-affine system ``xdot = f(x) + g(x) u``, ``y = h(x)`` on a box domain.

    Parameters
    ----------
    name : str
        Model name; prefixes every generated C symbol, so it must be a C
        identifier that is not a keyword (at most 35 characters).
    x : casadi.SX
        n x 1 vector of pure symbols, the state.
    f : casadi.SX
        n x 1 drift vector field, a function of ``x`` only.
    g : casadi.SX
        n x p input matrix, a function of ``x`` only.
    h : casadi.SX
        m x 1 output map, a function of ``x`` only, with ``p >= m``.
    domain : (sequence of float, sequence of float)
        ``(lower, upper)``, n finite floats each with ``lower < upper``: the
        bounded set X of Assumption 1 on which relative degree and the
        decoupling matrix are checked.
    state_names, input_names, output_names : sequence of str, optional
        Names used in messages, reports and C comments.
    form : MechanicalForm, optional
        The factors ``f0, gB, M, fM`` when the input enters through an inverse
        matrix; usually set by :meth:`System.mechanical`, and checked against
        ``f`` and ``g`` at a few points of the domain.
    state_units, input_units, output_units : sequence of str, optional
        Units of each state, input and output (e.g. ``"rad"``, ``"N m"``; ``""``
        for none): printed on the report's axes and in the C header's comments.
        Default: no unit.
    time_unit : str
        Unit of time ``t`` (default ``"s"``).
    input_limits : (sequence of float, sequence of float), optional
        ``(lower, upper)`` actuator limits of ``u`` (p entries each, ``-inf`` /
        ``inf`` for none). The controller does not saturate (the paper's law
        has no saturation); the report draws the limits on the ``u(t)`` plots
        and says how often the command exceeds them.
    notes : sequence of str, optional
        Choices the model's builder made for the user (e.g. a URDF joint's
        default range); shown among the design's warnings and in ``design.json``.
    parameters : Parameters, optional
        Physical parameters declared uncertain, with their prior ranges
        (beyond the paper): set by :meth:`System.mechanical` (``parameters=``),
        whose ``f``, ``g`` and form are then the model at their nominal values.

    Raises
    ------
    ModelError
        On any malformed field, with a message naming the quantity.

    Examples
    --------
    The pendulum of README's "A model file in five minutes":

    >>> import casadi as ca
    >>> import esiac_sym as es
    >>> x = ca.SX.sym("x", 2)
    >>> pendulum = es.System(
    ...     name="pendulum", x=x,
    ...     f=ca.vertcat(x[1], -9.8 * ca.sin(x[0])), g=ca.vertcat(0, 1), h=x[0],
    ...     domain=([-1.5, -5], [1.5, 5]),
    ...     state_names=["theta", "omega"], input_names=["torque"], output_names=["theta"],
    ...     state_units=["rad", "rad/s"], input_units=["N m"], output_units=["rad"])
    >>> pendulum.n, pendulum.p, pendulum.m, pendulum.domain
    (2, 1, 1, ((-1.5, -5.0), (1.5, 5.0)))
    >>> es.System(name="bad", x=x, f=x, g=ca.vertcat(0, 1), h=ca.vertcat(x[0], x[1]),
    ...           domain=([-1, -1], [1, 1]))
    Traceback (most recent call last):
    ...
    esiac_sym.errors.ModelError: g has p = 1 columns but h has m = 2 rows; the method needs p >= m
    """

    name: str
    x: ca.SX
    f: ca.SX
    g: ca.SX
    h: ca.SX
    domain: Tuple[Tuple[float, ...], Tuple[float, ...]]
    state_names: Optional[Tuple[str, ...]] = None
    input_names: Optional[Tuple[str, ...]] = None
    output_names: Optional[Tuple[str, ...]] = None
    form: Optional[MechanicalForm] = None
    state_units: Optional[Tuple[str, ...]] = None
    input_units: Optional[Tuple[str, ...]] = None
    output_units: Optional[Tuple[str, ...]] = None
    time_unit: str = "s"
    input_limits: Optional[Tuple[Tuple[float, ...], Tuple[float, ...]]] = None
    notes: Tuple[str, ...] = ()
    parameters: Optional[Parameters] = None

    def __post_init__(self) -> None:
        def set_(k: str, v: Any) -> None:  # a frozen dataclass sets its checked fields so
            object.__setattr__(self, k, v)

        check_c_identifier(self.name, "model name")
        x = self._check_state(self.x)
        set_("x", x)
        n = x.size1()
        f, g, h = (as_sx(getattr(self, k), k) for k in ("f", "g", "h"))
        if f.size2() != 1 and f.size1() == 1 and f.size2() == n:
            f = f.T
        if f.shape != (n, 1):
            raise ModelError(f"f must be n x 1 = {n} x 1 (n = len(x)), got {f.size1()} x {f.size2()}")
        if g.size1() != n:
            raise ModelError(f"g must have n = {n} rows (n = len(x)), got {g.size1()} x {g.size2()}")
        if g.size2() == 0:
            raise ModelError("g has no columns; the system needs at least one input")
        if h.numel() == 0:
            raise ModelError("h is empty; the system needs at least one output")
        if h.size2() != 1:
            raise ModelError(f"h must be a column (m x 1), got {h.size1()} x {h.size2()}")
        m, p = h.size1(), g.size2()
        if p < m:
            raise ModelError(f"g has p = {p} columns but h has m = {m} rows; the method needs p >= m")
        for quantity, expr in (("f", f), ("g", g), ("h", h)):
            check_expression(expr, x, quantity)
        set_("f", f)
        set_("g", g)
        set_("h", h)
        set_("domain", self._check_domain(self.domain, n))
        set_("state_names", check_names(self.state_names, n, "state_names", "x"))
        set_("input_names", check_names(self.input_names, p, "input_names", "u"))
        set_("output_names", check_names(self.output_names, m, "output_names", "y"))
        set_("state_units", check_units(self.state_units, n, "state_units"))
        set_("input_units", check_units(self.input_units, p, "input_units"))
        set_("output_units", check_units(self.output_units, m, "output_units"))
        if not isinstance(self.time_unit, str) or any(c in self.time_unit for c in ("\n", "*/", "/*")):
            raise ModelError(f"time_unit must be a one-line string such as 's', got {self.time_unit!r}")
        if self.input_limits is not None:
            set_("input_limits", self._check_limits(self.input_limits, p))
        notes = (self.notes,) if isinstance(self.notes, str) else self.notes
        if not isinstance(notes, (tuple, list)) or not all(isinstance(v, str) for v in notes):
            raise ModelError(f"notes must be strings (what the model's builder chose for the user), got {self.notes!r}")
        set_("notes", tuple(notes))
        if self.form is not None:
            set_("form", self._check_form(self.form, x, f, g, self.domain))
        if self.parameters is not None:
            par = self.parameters
            if not isinstance(par, Parameters) or par.M is None:
                raise ModelError("parameters are declared through System.mechanical(..., parameters=es.Parameters(...)) "
                                 "(they enter M, fM and the inverse dynamics)")
            if self.form is None or not ca.is_equal(par.x, x):
                raise ModelError("parameters belong to a mechanical form in the same state x")

    @staticmethod
    def _check_state(x: Any) -> ca.SX:
        """The state as an n x 1 SX of distinct symbols; checked before CasADi sees it (which would warn)."""
        if isinstance(x, ca.MX):
            raise ModelError("x is a casadi.MX symbol; esiac_sym needs SX (use ca.SX.sym)")
        if isinstance(x, (list, tuple)) or isinstance(x, np.ndarray) and x.dtype == object:
            x = as_sx(x, "x")  # a list of symbols
        if not isinstance(x, ca.SX):
            raise ModelError(f"x must be a casadi.SX symbol vector, got {type(x).__name__}")
        if x.numel() == 0:
            raise ModelError("x is empty; the state needs at least one element")
        if x.size2() != 1:
            if x.size1() == 1:
                x = x.T
            else:
                raise ModelError(f"x must be a column vector, got {x.size1()} x {x.size2()}")
        seen = {}
        for i in range(x.size1()):
            e = x[i]
            if e.nnz() == 0:
                raise ModelError(f"x[{i}] is a structural zero, not a symbol; every state must be a ca.SX.sym")
            if not e.is_symbolic():
                raise ModelError(f"x[{i}] is {e}, not a symbol; every state must be a ca.SX.sym (not an expression)")
            first = seen.setdefault(e.element_hash(), i)
            if first != i:
                raise ModelError(f"x[{i}] repeats the symbol {e.name()} of x[{first}]; every state must be its own "
                                 "symbol (ca.SX.sym)")
        if not x.is_valid_input():  # not reached by the checks above; kept as CasADi's own word
            raise ModelError("x must consist of distinct pure symbols (as made by ca.SX.sym)")
        return x

    @staticmethod
    def _check_form(form: Any, x: ca.SX, f: ca.SX, g: ca.SX, domain) -> MechanicalForm:
        if not isinstance(form, MechanicalForm):
            raise ModelError(f"form must be an esiac_sym.MechanicalForm, got {type(form).__name__}")
        n, p = g.shape
        parts = {k: as_sx(getattr(form, k), f"form.{k}") for k in ("f0", "gB", "M", "fM")}
        idyn = form.inverse_dynamics
        for k, shape in (("f0", (n, 1)), ("gB", (n, p)), ("M", (p, p)), ("fM", (p, 1))):
            if parts[k].shape != shape:
                raise ModelError(f"form.{k} must be {shape[0]} x {shape[1]}, "
                                 f"got {parts[k].size1()} x {parts[k].size2()}")
            check_expression(parts[k], x, f"form.{k}")
        # f and g must be what the factors say: compare at a few points
        # a plant with symbolic parameters (expressions.model_parameters): the identities hold for every value,
        # checked at parameters drawn in [0.5, 1.5]
        par = parameter_symbols()
        # g M - gB is rounding of the order of |g| |M| eps cond(M): relative to |g| |M| (a robot's H of 30 kg next to
        # a wrist's 1e-4 kg m^2 has cond(M) ~ 1e5; the symbolic QR of ca.solve loses a few more digits)
        fn = ca.Function("form_check", [x, par],
                         [f - parts["f0"] - ca.mtimes(parts["gB"], ca.solve(parts["M"], parts["fM"])),
                          ca.mtimes(g, parts["M"]) - parts["gB"], f, g, parts["M"]])
        rng = np.random.default_rng(0)
        pv = rng.uniform(0.5, 1.5, par.numel())
        for _ in range(5):
            v = rng.uniform(domain[0], domain[1])
            df, dg, fv, gv, Mv = (np.abs(np.array(a, dtype=float)).max() for a in fn(v, pv))
            if not (df <= 1e-8 * (1 + fv) and dg <= 1e-8 * (1 + gv * Mv)):
                raise ModelError("form does not match f and g: f != f0 + gB M^-1 fM or g != gB M^-1 "
                                 "(build the system with System.mechanical)")
        if idyn is not None:
            if not callable(idyn):
                raise ModelError("form.inverse_dynamics must be a callable w -> M w - fM")
            w = ca.SX.sym("w", p)
            try:
                tau = idyn(w)
            except Exception as exc:  # noqa: BLE001 - user code
                raise ModelError(f"form.inverse_dynamics raised {type(exc).__name__}: {exc}") from None
            tau = as_sx(tau, "form.inverse_dynamics(w)")
            if tau.shape != (p, 1):
                raise ModelError(f"form.inverse_dynamics must return a {p} x 1 SX expression, got {tau.size1()} x "
                                 f"{tau.size2()}")
            chk = ca.Function("idyn_check", [x, w, par], [tau - (ca.mtimes(parts["M"], w) - parts["fM"])])
            for _ in range(5):
                v, wv = rng.uniform(domain[0], domain[1]), rng.standard_normal(p)
                if np.abs(np.array(chk(v, wv, pv), dtype=float)).max() > 1e-8 * (1 + np.abs(wv).max()) * 1e3:
                    raise ModelError("form.inverse_dynamics(w) differs from M w - fM")
        grav = getattr(form, "gravity", None)
        if grav is not None:
            try:
                grav = tuple(float(v) for v in grav)
            except (TypeError, ValueError):
                raise ModelError(f"form.gravity must be 3 numbers (m/s^2), got {grav!r}") from None
            if len(grav) != 3 or not all(np.isfinite(grav)):
                raise ModelError(f"form.gravity must be 3 finite numbers (m/s^2), got {grav!r}")
        return MechanicalForm(**parts, inverse_dynamics=idyn, gravity=grav)

    @classmethod
    def mechanical(cls, name: str, x: ca.SX, f0, gB, M, fM, h, domain, inverse_dynamics=None, gravity=None,
                   parameters: Optional[Parameters] = None, **names) -> "System":
        """A system ``xdot = f0 + gB M^{-1} (fM + u)``, ``y = h``: f and g are built, the form kept.

        Parameters
        ----------
        f0 : n x 1, gB : n x p, M : p x p (nonsingular on the domain), fM : p x 1
            SX expressions of ``x``. For ``H(q) q'' + C(q, q') q' + G(q) = tau``
            with ``x = [q; q']``: ``f0 = [q'; 0]``, ``gB = [0; I]``, ``M = H``,
            ``fM = -(C q' + G)``.
        inverse_dynamics : callable, optional
            ``w -> M w - fM`` as an SX expression (e.g. recursive Newton-Euler,
            O(n) instead of forming ``M``); checked against ``M w - fM``. The
            controller then evaluates ``u`` through it.
        gravity : 3 floats, optional
            The gravity vector [m/s^2, base frame] the dynamics were built
            with, when known: a ``MuJoCoPlant`` of the robot then uses it
            instead of fitting one.
        parameters : Parameters, optional
            Symbols of ``M``, ``fM`` and the inverse dynamics declared
            uncertain with their prior ranges (beyond the paper): the System's
            ``f``, ``g`` and form are the model at their nominal values, and
            ``system.parameters`` keeps the model in the symbols (checked
            affine in them; :class:`esiac_sym.PhysicalParameters` designs for it).
        name, x, h, domain, state_names, input_names, output_names
            As for :class:`System`.
        """
        parts = [as_sx(v, k) for v, k in ((f0, "f0"), (gB, "gB"), (M, "M"), (fM, "fM"))]
        f0_, gB_, M_, fM_ = parts
        par = None
        if parameters is not None:
            xs = cls._check_state(x)
            par = Parameters.attach(parameters, xs, f0_, gB_, M_, fM_, as_sx(h, "h"), inverse_dynamics)
            M_, fM_ = par.at(M_, par.nominal), par.at(fM_, par.nominal)
            if inverse_dynamics is not None:
                idyn_theta = inverse_dynamics

                def inverse_dynamics(w, _f=idyn_theta, _p=par):  # noqa: E306 - the model at the nominal values
                    return _p.at(ca.SX(_f(w)), _p.nominal)
        if M_.size1() != M_.size2() or fM_.shape != (M_.size1(), 1) or gB_.size2() != M_.size1():
            raise ModelError(f"mechanical form: M must be p x p, fM p x 1 and gB n x p; got M {M_.size1()} x "
                             f"{M_.size2()}, fM {fM_.size1()} x {fM_.size2()}, gB {gB_.size1()} x {gB_.size2()}")
        p = M_.size1()
        f = f0_ + ca.mtimes(gB_, ca.solve(M_, fM_))
        g = ca.mtimes(gB_, ca.solve(M_, ca.SX.eye(p)))
        return cls(name=name, x=x, f=f, g=g, h=h, domain=domain,
                   form=MechanicalForm(f0=f0_, gB=gB_, M=M_, fM=fM_, inverse_dynamics=inverse_dynamics,
                                       gravity=None if gravity is None else tuple(float(v) for v in gravity)),
                   parameters=par, **names)

    @staticmethod
    def _check_limits(limits: Any, p: int) -> Tuple[Tuple[float, ...], Tuple[float, ...]]:
        try:
            lower, upper = limits
            lo, up = _reals(lower), _reals(upper)
        except (TypeError, ValueError):
            raise ModelError("input_limits must be a pair (lower, upper) of p numbers each (-inf/inf for none)") \
                from None
        for what, arr in (("lower", lo), ("upper", up)):
            if arr.size != p:
                raise ModelError(f"input_limits {what} has {arr.size} entries but there are p = {p} inputs")
            if np.any(np.isnan(arr)):
                raise ModelError(f"input_limits {what} holds NaN")
        bad = np.flatnonzero(lo >= up)
        if bad.size:
            i = int(bad[0])
            raise ModelError(f"input_limits of input {i + 1}: lower {lo[i]} is not below upper {up[i]}")
        return tuple(float(v) for v in lo), tuple(float(v) for v in up)

    @staticmethod
    def _check_domain(domain: Any, n: int) -> Tuple[Tuple[float, ...], Tuple[float, ...]]:
        try:
            lower, upper = domain
        except (TypeError, ValueError):
            raise ModelError("domain must be a pair (lower, upper) of n floats each") from None
        try:
            lo, up = _reals(lower), _reals(upper)
        except (TypeError, ValueError):
            raise ModelError("domain bounds must be numbers (lower and upper, n each)") from None
        for what, arr in (("lower", lo), ("upper", up)):
            if arr.size != n:
                raise ModelError(f"domain {what} bound has {arr.size} entries but the state has n = {n}")
            if not np.all(np.isfinite(arr)):
                i = int(np.flatnonzero(~np.isfinite(arr))[0])
                raise ModelError(f"domain {what} bound of state {i + 1} is not finite ({arr[i]}); X must be bounded")
        bad = np.flatnonzero(lo >= up)
        if bad.size:
            i = int(bad[0])
            raise ModelError(f"domain of state {i + 1}: lower {lo[i]} is not below upper {up[i]}")
        return tuple(float(v) for v in lo), tuple(float(v) for v in up)

    @property
    def n(self) -> int:
        """Number of states."""
        return self.x.size1()

    @property
    def m(self) -> int:
        """Number of outputs."""
        return self.h.size1()

    @property
    def p(self) -> int:
        """Number of inputs."""
        return self.g.size2()

    def to_dict(self) -> dict:
        """JSON-ready description (dimensions, names, domain)."""
        return {
            "name": self.name,
            "n": self.n,
            "m": self.m,
            "p": self.p,
            "state_names": list(self.state_names),
            "input_names": list(self.input_names),
            "output_names": list(self.output_names),
            "domain": {"lower": list(self.domain[0]), "upper": list(self.domain[1])},
            "form": None if self.form is None else self.form.to_dict(),
            "state_units": list(self.state_units),
            "input_units": list(self.input_units),
            "output_units": list(self.output_units),
            "time_unit": self.time_unit,
            "input_limits": None if self.input_limits is None else
            {"lower": [json_float(v) for v in self.input_limits[0]],
             "upper": [json_float(v) for v in self.input_limits[1]]},
            **({"notes": list(self.notes)} if self.notes else {}),
            **({"parameters": self.parameters.to_dict()} if self.parameters is not None else {}),
        }


def _reals(values: Any) -> np.ndarray:
    """``values`` as a flat float array; TypeError/ValueError unless they are real numbers (None is not NaN)."""
    if isinstance(values, (str, bytes)):
        raise TypeError("a string is not a number")
    arr = np.asarray(values)
    if arr.dtype.kind not in "biuf":
        raise TypeError(f"not real numbers: {arr.dtype}")
    return arr.astype(float).ravel()


def json_float(v: float):
    """A finite float, or the strings "-inf"/"inf" (JSON has no infinities)."""
    return v if np.isfinite(v) else ("inf" if v > 0 else "-inf")
