"""The design pipeline end to end: model -> linearize -> gains/Lyapunov -> controller, MES, cost.

A model file defines ``design = es.Design(...)`` next to ``system``; every
field has a default so a file with only ``system`` still designs:

* reference: run time (the caller supplies the stacked ``yd``);
* gains: LQR on each integrator chain (``Q = I``, ``R = 1``);
* uncertainty: :class:`~esiac_sym.Case1` (an additive m-vector in the
  linearized model, the least structured case of the paper);
* MES: :class:`~esiac_sym.DiscreteMESGen` with Table 3's amplitudes
  (``alpha = kappa = 0.01``) and frequencies (:func:`default_mes`) that meet
  every checked condition for any number of parameters (``9.9, 9.8`` for two
  at ``t_f = 4``, as Table 3);
* cost: weight 1 on every tracking-error derivative; ``t_f = 4`` (Tables 2, 3).

Each default used is listed in ``DesignResult.defaults_used`` and the summary.
Every field is checked when the ``Design`` is built (types; ``t_f``; an MES
without uncertainty; ``t_f`` against the MES's own): a wrong one is a
DesignError naming the field, e.g. ``Design.linearization must be an
es.LinearizationOptions, got dict``.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass, field
from typing import Any, Iterable, Mapping, Optional, Sequence, Tuple

import casadi as ca
import numpy as np

from ..numbers import DIAGNOSTIC_DIGITS, round_sig
from ..errors import DesignError
from ..model.expressions import check_number
from ..model.system import System
from ..version import __version__
from .cost import CostModel, CustomCost, QuadraticCost, build_cost
from .gains import ExplicitGains, Gains, LQRGains, PoleGains, design_gains
from .lie import Linearization, LinearizationOptions, linearize
from .lyapunov import Certificate, lyapunov_certificate
from .estimator.mes import (ContinuousMES, ContinuousMESGen, DiscreteMES, DiscreteMESGen, FilteredMES, MESModel,
    NewtonMES, build_mes, default_frequencies)
from .reference import Reference, ReferenceModel, build_reference
from .robust import BoundaryLayer, Case1, Case3, Controller, PhysicalParameters, Sign, StateDependent, build_controller

__all__ = ["Design", "DesignResult", "design", "DEFAULT_T_F", "default_mes"]

_log = logging.getLogger(__name__)

#: Cycle time used when neither the MES nor the design gives one (Tables 2 and 3 use 4 s).
DEFAULT_T_F = 4.0
_DEFAULT = "default"


def default_mes(n_params: int, t_f: float = DEFAULT_T_F) -> DiscreteMESGen:
    """Table 3's tuning extended to ``n_params``: ``alpha = kappa = 0.01``, ``omega`` by :func:`default_frequencies`.

    At ``t_f = 4`` the frequencies are Table 3's ``9.9, 9.8`` (and 9.7) for up
    to three parameters, then evenly spaced from 9.9 to 9.7; for any number of
    parameters and any ``t_f`` they meet the conditions :func:`build_mes`
    checks, the aliasing of the sampled frequencies included (the proof is in
    :func:`default_frequencies`).
    """
    return DiscreteMESGen(alpha=[0.01] * n_params, kappa=[0.01] * n_params, omega=default_frequencies(n_params, t_f),
                          t_f=t_f)


@dataclass(frozen=True)
class Design:
    """The design choices of a model file (all optional, see the module docstring).

    Parameters
    ----------
    reference : Reference
        ``Reference.symbolic(t, yd)`` or ``Reference.runtime()`` (the default).
    gains : ExplicitGains, PoleGains or LQRGains
        The feedback gains of eq. ``feedback``; None (the default): ``LQRGains()``.
    uncertainty : StateDependent, Case1, Case2, Case3 or None
        None designs the nominal controller only (no ``u_r``, no MES).
        Default: :class:`~esiac_sym.Case1`.
    switching : Sign or BoundaryLayer
        The paper's exact ``sign`` (default) or a boundary layer.
    mes : DiscreteMES, DiscreteMESGen, ContinuousMES, ContinuousMESGen, FilteredMES, NewtonMES or None
        None: no estimator. The default is :func:`default_mes`.
    cost : QuadraticCost or CustomCost
        The cost ``J`` of a cycle (eq. ``cost``); None (the default): weight 1
        on every tracking-error derivative.
    t_f : float, optional
        Cycle time, when the MES does not fix it.
    scenarios : sequence
        Verification scenarios (used by ``--verify``).
    campaigns : sequence
        Robustness campaigns over the scenarios (``es.Campaign``, run by ``--campaign``).
    allow_internal_dynamics : bool
        Accept ``sum r_i < n``; the outputs are still tracked but the zero dynamics are not checked.
    linearization : LinearizationOptions, optional
        Tolerances and sampling of the assumption checks of :func:`esiac_sym.linearize`;
        default ``LinearizationOptions()``.
    sample_period : float, optional
        ``T_s`` of the embedded runtime (``generated/<name>/<name>_esiac.c``)
        and of the sampled verification: it must divide the cycle time ``t_f``
        (``t_f / T_s`` an integer within 1e-9). Default: the largest period
        not above 1 ms (in the model's time unit) that divides ``t_f``
        (``t_f / ceil(1000 t_f)``; 1 ms for ``t_f = 4``).

    Raises
    ------
    DesignError
        A field of the wrong type, a ``t_f`` or ``sample_period`` that is not
        a positive number, an MES without uncertainty, a ``t_f`` that differs
        from the MES's own, ``scenarios`` or ``campaigns`` that are not lists
        of :class:`~esiac_sym.Scenario` / :class:`~esiac_sym.Campaign`, or two
        campaigns of one name; the message names the field.

    Examples
    --------
    The design of README's pendulum (the fields not given keep their defaults):

    >>> import casadi as ca
    >>> import esiac_sym as es
    >>> t = ca.SX.sym("t")
    >>> spec = es.Design(
    ...     reference=es.Reference.symbolic(t, ca.sin(t)),
    ...     gains=es.PoleGains([[-2, -2]]),
    ...     uncertainty=es.Case1(),
    ...     mes=es.DiscreteMESGen(alpha=[0.05], kappa=[0.05], omega=[9.9], t_f=4.0),
    ...     cost=es.QuadraticCost(weights=(1.0, 1.0)),
    ...     scenarios=[es.Scenario("unknown_load", delta=[2.0], iterations=5)])
    >>> spec.scenarios[0].name, spec.t_f
    ('unknown_load', None)
    >>> es.Design(t_f=2.0, mes=es.DiscreteMESGen(alpha=[0.05], kappa=[0.05], omega=[9.9], t_f=4.0))
    Traceback (most recent call last):
    ...
    esiac_sym.errors.DesignError: Design.t_f = 2 differs from the MES cycle time t_f = 4
    """

    reference: Reference = field(default_factory=Reference.runtime)
    gains: Any = None
    uncertainty: Any = _DEFAULT
    switching: Any = field(default_factory=Sign)
    mes: Any = _DEFAULT
    cost: Any = None
    t_f: Optional[float] = None
    scenarios: Sequence[Any] = ()
    campaigns: Sequence[Any] = ()
    allow_internal_dynamics: bool = False
    linearization: Optional[LinearizationOptions] = None
    sample_period: Optional[float] = None

    def __post_init__(self) -> None:
        _of_type(self.reference, "reference", (Reference,), "an es.Reference (Reference.symbolic(t, yd) or "
                 "Reference.runtime())")
        _of_type(self.gains, "gains", (type(None), ExplicitGains, PoleGains, LQRGains),
                 "es.ExplicitGains, es.PoleGains, es.LQRGains or None (LQR)")
        if not _is_default(self.uncertainty):
            _of_type(self.uncertainty, "uncertainty", (type(None), StateDependent, Case1, Case3, PhysicalParameters),
                     "es.StateDependent, es.Case1, es.Case2, es.Case3, es.PhysicalParameters or None (nominal)")
        _of_type(self.switching, "switching", (Sign, BoundaryLayer), "es.Sign() or es.BoundaryLayer(eps)")
        if not _is_default(self.mes):
            _of_type(self.mes, "mes", (type(None), DiscreteMES, DiscreteMESGen, ContinuousMES, ContinuousMESGen,
                                       FilteredMES, NewtonMES),
                     "es.DiscreteMES, es.DiscreteMESGen, es.ContinuousMES, es.ContinuousMESGen, es.FilteredMES, "
                     "es.NewtonMES or None")
        _of_type(self.cost, "cost", (type(None), QuadraticCost, CustomCost), "es.QuadraticCost, es.CustomCost or None")
        if self.t_f is not None:
            check_number(self.t_f, "Design.t_f (cycle time)", DesignError, above=0)
        if self.sample_period is not None:
            check_number(self.sample_period, "Design.sample_period (T_s of the runtime)", DesignError, above=0)
        _of_type(self.linearization, "linearization", (type(None), LinearizationOptions), "an es.LinearizationOptions")
        if not isinstance(self.allow_internal_dynamics, bool):
            raise DesignError(f"Design.allow_internal_dynamics must be True or False, "
                              f"got {self.allow_internal_dynamics!r}")
        if isinstance(self.scenarios, (str, bytes, Mapping)) or not isinstance(self.scenarios, Iterable):
            raise DesignError(f"Design.scenarios must be a list of es.Scenario, got {type(self.scenarios).__name__}")
        object.__setattr__(self, "scenarios", tuple(self.scenarios))
        if isinstance(self.campaigns, (str, bytes, Mapping)) or not isinstance(self.campaigns, Iterable):
            raise DesignError(f"Design.campaigns must be a list of es.Campaign, got {type(self.campaigns).__name__}")
        object.__setattr__(self, "campaigns", tuple(self.campaigns))
        names = [getattr(c, "name", None) for c in self.campaigns]
        if any(type(c).__name__ != "Campaign" for c in self.campaigns):
            raise DesignError("Design.campaigns must be a list of es.Campaign")
        if len(set(names)) != len(names):
            raise DesignError(f"Design.campaigns: two campaigns are named "
                              f"{[x for x in names if names.count(x) > 1][0]!r}")
        if self.uncertainty is None and self.mes is not None and not _is_default(self.mes):
            raise DesignError("Design.mes given but Design.uncertainty is None: there is nothing to estimate")
        mes_t_f = None if self.mes is None or _is_default(self.mes) else self.mes.t_f
        if self.t_f is not None and mes_t_f is not None and abs(float(mes_t_f) - float(self.t_f)) > 1e-12:
            raise DesignError(f"Design.t_f = {self.t_f:g} differs from the MES cycle time t_f = {mes_t_f:g}")


def _is_default(value: Any) -> bool:
    return isinstance(value, str) and value == _DEFAULT


def _of_type(value: Any, name: str, types: tuple, expected: str) -> None:
    if not isinstance(value, types):
        raise DesignError(f"Design.{name} must be {expected}, got {type(value).__name__}")


@dataclass(frozen=True)
class DesignResult:
    """Everything the design produced; later steps read it, never re-derive it.

    Made by :func:`design`.

    Parameters
    ----------
    system : System
        The model designed for.
    spec : Design
        The design choices (with their defaults, as given).
    linearization : Linearization
        Step 1: relative degree, ``A``, ``b``, ``xi`` and the assumption checks.
    gains : Gains
        The gains of eq. ``feedback``.
    certificate : Certificate
        ``P`` of eq. ``lyap``.
    reference : ReferenceModel
        The reference as the controller consumes it.
    controller : Controller
        ``u = u_n + u_r`` and its companions.
    mes : MESModel or None
        The estimator; None without uncertainty or with ``Design(mes=None)``.
    cost : CostModel
        The cost of a cycle (eq. ``cost``) and ``t_f``.
    cost_integrand : casadi.Function
        ``(x, yd) -> F(z)``, the integrand of eq. ``cost`` in the state.
    defaults_used : tuple of str
        Each default the design used, as the summary lists it.
    """

    system: System
    spec: Design = field(repr=False)
    linearization: Linearization
    gains: Gains
    certificate: Certificate
    reference: ReferenceModel
    controller: Controller
    mes: Optional[MESModel]
    cost: CostModel
    cost_integrand: ca.Function = field(repr=False)
    defaults_used: Tuple[str, ...] = ()

    @property
    def name(self) -> str:
        return self.system.name

    @property
    def sample_period(self) -> float:
        """``T_s`` of the runtime (``Design.sample_period`` or its default; checked by :func:`design`)."""
        return samples_per_cycle(self.spec.sample_period, self.cost.t_f, "Design.sample_period")[0]

    @property
    def samples_per_cycle(self) -> int:
        """``t_f / T_s``."""
        return samples_per_cycle(self.spec.sample_period, self.cost.t_f, "Design.sample_period")[1]

    def to_dict(self) -> dict:
        return {
            "model": self.system.name,
            "tool": {"esiac_sym": __version__, "casadi": ca.__version__},
            "system": self.system.to_dict(),
            "linearization": self.linearization.to_dict(),
            "relative_degree": list(self.linearization.relative_degree),
            "gains": self.gains.to_dict(),
            "lyapunov": self.certificate.to_dict(),
            "reference": self.reference.to_dict(),
            "robust": self.controller.to_dict(),
            "mes": None if self.mes is None else self.mes.to_dict(),
            "mes_averaged": None if self.mes is None else round_sig(self.mes_averaged().to_dict(), DIAGNOSTIC_DIGITS),
            "cost": self.cost.to_dict(),
            "sample_period": self.sample_period,
            "samples_per_cycle": self.samples_per_cycle,
            "defaults_used": list(self.defaults_used),
            "warnings": list(self.warnings()),
        }

    def mes_averaged(self):
        """The averaged map of the MES (:func:`~esiac_sym.synthesis.estimator.averaging.averaged_map`), None without
        MES."""
        from .estimator.averaging import averaged_map

        return None if self.mes is None else averaged_map(self.mes, self.cost.t_f)

    def warnings(self) -> Tuple[str, ...]:
        """The design's warnings: the model's notes (``System.notes``), then each MES parameter whose averaged update
        climbs the cost."""
        from .estimator.averaging import gain_warnings

        return tuple(self.system.notes) + (() if self.mes is None else gain_warnings(self.mes_averaged()))

    def summary(self) -> str:
        """Human-readable design summary (what ``esiac-design`` prints)."""
        from .summary import format_summary

        return format_summary(self)


def design(system: System, spec: Optional[Design] = None, *, reuse: Optional["DesignResult"] = None) -> DesignResult:
    """Run the design pipeline on ``system`` with the choices in ``spec``.

    Parameters
    ----------
    system : System
        The model (``xdot = f(x) + g(x) u, y = h(x)`` on its domain).
    spec : Design, optional
        Default ``Design()``.
    reuse : DesignResult, optional
        An earlier design of the same ``system`` object: its linearization (step 1, the costly one) is taken
        when ``spec`` asks for the same linearization options (a scenario's variant of a design).

    Returns
    -------
    DesignResult
        Linearization, gains, certificate, reference, controller, MES and cost.

    Raises
    ------
    LinearizationError
        An assumption of Sec. 3 fails on the domain.
    DesignError
        An invalid design choice (gains, uncertainty, MES, cost, reference).

    Examples
    --------
    >>> import casadi as ca
    >>> import esiac_sym as es
    >>> x = ca.SX.sym("x", 2)
    >>> pendulum = es.System(name="pendulum", x=x, f=ca.vertcat(x[1], -9.8 * ca.sin(x[0])),
    ...                      g=ca.vertcat(0, 1), h=x[0], domain=([-1.5, -5], [1.5, 5]))
    >>> t = ca.SX.sym("t")
    >>> res = es.design(pendulum, es.Design(reference=es.Reference.symbolic(t, ca.sin(t)),
    ...                                     gains=es.PoleGains([[-2, -2]])))
    >>> res.linearization.relative_degree, res.gains.K, res.controller.case
    ((2,), ((4.0, 4.0),), 'case1')
    >>> res.mes.variant, res.cost.t_f
    ('esa_gen_discrete', 4.0)
    >>> for line in res.defaults_used:
    ...     print(line)
    uncertainty: Case 1 (additive m-vector Delta(t), eq. case1)
    mes: discrete eq. esa_gen with Table 3 amplitudes, omega = 9.9
    cost: weight 1 on every tracking-error derivative
    sample_period: the largest period not above 1 ms that divides t_f
    """
    if not isinstance(system, System):
        raise TypeError(f"design() needs an esiac_sym.System, got {type(system).__name__}")
    spec = Design() if spec is None else spec
    if not isinstance(spec, Design):
        raise DesignError(f"design must be an esiac_sym.Design, got {type(spec).__name__}")
    defaults = []
    if reuse is not None and reuse.system is system and reuse.spec.linearization == spec.linearization and \
            reuse.spec.allow_internal_dynamics == spec.allow_internal_dynamics:
        lin = reuse.linearization
    else:
        lin = linearize(system, allow_internal_dynamics=spec.allow_internal_dynamics, options=spec.linearization)
    rd = lin.relative_degree
    if spec.gains is None:
        defaults.append("gains: LQR on each integrator chain (Q = I, R = 1)")
    gains = design_gains(rd, spec.gains, system.output_names)
    cert = lyapunov_certificate(rd, gains)
    if not isinstance(spec.reference, Reference):
        raise DesignError(f"reference must be an esiac_sym.Reference, got {type(spec.reference).__name__}")
    ref = build_reference(spec.reference, rd, system.output_names)
    uncertainty = spec.uncertainty
    if isinstance(uncertainty, str) and uncertainty == _DEFAULT:
        uncertainty = Case1()
        defaults.append("uncertainty: Case 1 (additive m-vector Delta(t), eq. case1)")
    controller = build_controller(lin, gains, cert, ref, uncertainty, spec.switching)
    mes = None
    prior = system.parameters if isinstance(uncertainty, PhysicalParameters) else None
    applied: dict = {}  # what the prior set on the MES (PhysicalParameters)
    if _is_default(spec.mes):
        if controller.n_params:
            mes, applied = _default_mes(controller.n_params, spec.t_f or DEFAULT_T_F, prior)
            shown = ", ".join(f"{w:g}" for w in mes.param("omega")[:3]) + (", ..." if mes.n_params > 3 else "")
            defaults.append(f"mes: discrete eq. esa_gen with Table 3 amplitudes, omega = {shown}")
    elif spec.mes is not None:
        if controller.n_params == 0:
            raise DesignError("mes given but the design has no uncertainty to estimate (uncertainty=None)")
        mes_spec, applied = _within_prior(spec.mes, prior)
        mes = build_mes(mes_spec, controller.n_params)
    said = ([f"starts at the nominal values {list(prior.nominal)}"] if applied.keys() & {"delta0", "x0"} else []) + \
        ([f"stays in the prior box {[list(b) for b in prior.prior]}"] if "bounds" in applied else [])
    if said:
        defaults.append(f"mes: the estimate of {', '.join(prior.names)} {' and '.join(said)} "
                        "(PhysicalParameters; the MES's delta0 and bounds override)")
    t_f = _cycle_time(spec.t_f, mes)
    if spec.t_f is None and (mes is None or mes.t_f is None):
        defaults.append(f"t_f: {DEFAULT_T_F:g} s (Tables 2 and 3)")
    if spec.cost is None:
        defaults.append("cost: weight 1 on every tracking-error derivative")
    cost = build_cost(spec.cost, rd, t_f)
    samples_per_cycle(spec.sample_period, t_f, "Design.sample_period")
    if spec.sample_period is None:
        defaults.append("sample_period: the largest period not above 1 ms that divides t_f")
    x = system.x
    yd = ca.SX.sym("yd", ref.size)
    integrand = ca.Function("cost_integrand", [x, yd], [cost.F(controller.error(x, yd))], ["x", "yd"], ["F"])
    _log.info("design of %s complete", system.name)
    return DesignResult(
        system=system,
        spec=spec,
        linearization=lin,
        gains=gains,
        certificate=cert,
        reference=ref,
        controller=controller,
        mes=mes,
        cost=cost,
        cost_integrand=integrand,
        defaults_used=tuple(defaults),
    )


#: The default sample period's ceiling (in the model's time unit) and the tolerance on ``t_f / T_s``.
DEFAULT_SAMPLE_PERIOD = 1e-3
SAMPLE_RTOL = 1e-9


def samples_per_cycle(sample_period: Optional[float], t_f: float, what: str) -> Tuple[float, int]:
    """``(T_s, N)`` with ``N T_s = t_f``: ``sample_period`` checked, or the default (see :class:`Design`).

    Raises
    ------
    DesignError
        ``t_f / sample_period`` is not an integer (within ``SAMPLE_RTOL``) or is 0.
    """
    if sample_period is None:
        n = int(np.ceil(t_f / DEFAULT_SAMPLE_PERIOD * (1 - SAMPLE_RTOL)))
        return t_f / n, n
    ratio = t_f / float(sample_period)
    n = int(round(ratio))
    if n < 1 or abs(ratio - n) > SAMPLE_RTOL * ratio:
        raise DesignError(f"{what} = {float(sample_period):g} does not divide the cycle time t_f = {t_f:g} "
                          f"(t_f / T_s = {ratio:.10g}, not an integer)")
    return t_f / n, n


def _within_prior(mes_spec, par) -> Tuple[Any, dict]:
    """``(spec, changes)``: the MES spec with the prior's box as its bounds and the nominal values as its start,
    where it states none (a design of :class:`PhysicalParameters`; ``par`` None: the spec unchanged), and the
    fields so set."""
    changes: dict = {}
    if par is None:
        return mes_spec, changes
    if getattr(mes_spec, "bounds", None) is None:
        changes["bounds"] = par.prior
    if getattr(mes_spec, "delta0", None) is None and getattr(mes_spec, "x0", None) is None:
        changes["delta0" if hasattr(mes_spec, "delta0") else "x0"] = par.nominal  # ContinuousMES: its state x0
    return (dataclasses.replace(mes_spec, **changes) if changes else mes_spec), changes


def _default_mes(n_params: int, t_f: float, par=None) -> Tuple[MESModel, dict]:
    """The default MES built and what the prior set on it (:func:`_within_prior`), or a DesignError saying the
    frequencies are defaults and what to set instead."""
    try:
        mes_spec, changes = _within_prior(default_mes(n_params, t_f), par)
        return build_mes(mes_spec, n_params), changes
    except DesignError as exc:
        raise DesignError(f"mes: the default MES (Design.mes not given) for {n_params} parameters at t_f = {t_f:g} "
                          f"fails a check: {exc}; set Design.mes (e.g. es.DiscreteMESGen(alpha=..., kappa=..., "
                          "omega=..., t_f=...)) or Design.t_f") from None


def _cycle_time(t_f_spec, mes: Optional[MESModel]) -> float:
    if t_f_spec is not None:
        if isinstance(t_f_spec, bool) or not isinstance(t_f_spec, (int, float)) or not np.isfinite(t_f_spec) \
                or t_f_spec <= 0:
            raise DesignError(f"t_f (cycle time) must be a positive number, got {t_f_spec!r}")
        if mes is not None and mes.t_f is not None and abs(mes.t_f - t_f_spec) > 1e-12:
            raise DesignError(f"t_f = {t_f_spec:g} differs from the MES cycle time t_f = {mes.t_f:g}")
        return float(t_f_spec)
    if mes is not None and mes.t_f is not None:
        return mes.t_f
    return DEFAULT_T_F
