"""The design pipeline end to end: model -> linearize -> gains/Lyapunov -> controller, MES, cost.

A model file defines ``design = es.Design(...)`` next to ``system``; every
field has a default so a file with only ``system`` still designs:

* reference: run time (the caller supplies the stacked ``yd``);
* gains: LQR on each integrator chain (``Q = I``, ``R = 1``);
* uncertainty: :class:`~esiac_sym.Case1` (an additive m-vector in the
  linearized model, the least structured case of the paper);
* MES: :class:`~esiac_sym.DiscreteMESGen` with Table 3's amplitudes
  (``alpha = kappa = 0.01``) and frequencies ``9.9, 9.8, 9.7, ...``;
* cost: weight 1 on every tracking-error derivative; ``t_f = 4`` (Tables 2, 3).

Each default used is listed in ``DesignResult.defaults_used`` and the summary.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Any, Optional, Sequence, Tuple

import casadi as ca
import numpy as np

from ..errors import DesignError
from ..model.system import System
from ..version import __version__
from .cost import CostModel, build_cost
from .gains import Gains, design_gains
from .lie import Linearization, LinearizationOptions, linearize
from .lyapunov import Certificate, lyapunov_certificate
from .mes import DiscreteMESGen, MESModel, build_mes
from .reference import Reference, ReferenceModel, build_reference
from .robust import Case1, Controller, Sign, build_controller

__all__ = ["Design", "DesignResult", "design", "DEFAULT_T_F", "default_mes"]

_log = logging.getLogger(__name__)

#: Cycle time used when neither the MES nor the design gives one (Tables 2 and 3 use 4 s).
DEFAULT_T_F = 4.0
_DEFAULT = "default"


def default_mes(n_params: int, t_f: float = DEFAULT_T_F) -> DiscreteMESGen:
    """Table 3's tuning extended to ``n_params``: ``alpha = kappa = 0.01``, ``omega = 9.9, 9.8, ...``."""
    omega = [round(9.9 - 0.1 * i, 10) for i in range(n_params)]
    return DiscreteMESGen(alpha=[0.01] * n_params, kappa=[0.01] * n_params, omega=omega, t_f=t_f)


@dataclass(frozen=True)
class Design:
    """The design choices of a model file (all optional, see the module docstring).

    Parameters
    ----------
    reference : Reference
        ``Reference.symbolic(t, yd)`` or ``Reference.runtime()``.
    gains : ExplicitGains, PoleGains or LQRGains
    uncertainty : StateDependent, Case1, Case2, Case3 or None
        None designs the nominal controller only (no ``u_r``, no MES).
    switching : Sign or BoundaryLayer
        The paper's exact ``sign`` (default) or a boundary layer.
    mes : DiscreteMES, DiscreteMESGen, ContinuousMES, ContinuousMESGen or None
        None: no estimator. The default is :func:`default_mes`.
    cost : QuadraticCost or CustomCost
    t_f : float, optional
        Cycle time, when the MES does not fix it.
    scenarios : sequence
        Verification scenarios (used by ``--verify``).
    allow_internal_dynamics : bool
        Accept ``sum r_i < n``; the outputs are still tracked but the zero dynamics are not checked.
    linearization : LinearizationOptions, optional
    """

    reference: Reference = field(default_factory=Reference.runtime)
    gains: Any = None
    uncertainty: Any = _DEFAULT
    switching: Any = field(default_factory=Sign)
    mes: Any = _DEFAULT
    cost: Any = None
    t_f: Optional[float] = None
    scenarios: Sequence[Any] = ()
    allow_internal_dynamics: bool = False
    linearization: Optional[LinearizationOptions] = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "scenarios", tuple(self.scenarios))


@dataclass(frozen=True)
class DesignResult:
    """Everything the design produced; later steps read it, never re-derive it."""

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
            "cost": self.cost.to_dict(),
            "defaults_used": list(self.defaults_used),
        }

    def summary(self) -> str:
        """Human-readable design summary (what ``esiac-design`` prints)."""
        from .summary import format_summary

        return format_summary(self)


def design(system: System, spec: Optional[Design] = None) -> DesignResult:
    """Run the design pipeline on ``system`` with the choices in ``spec``.

    Parameters
    ----------
    system : System
    spec : Design, optional
        Default ``Design()``.

    Returns
    -------
    DesignResult

    Raises
    ------
    LinearizationError
        An assumption of Sec. 3 fails on the domain.
    DesignError
        An invalid design choice (gains, uncertainty, MES, cost, reference).
    """
    if not isinstance(system, System):
        raise TypeError(f"design() needs an esiac_sym.System, got {type(system).__name__}")
    spec = Design() if spec is None else spec
    if not isinstance(spec, Design):
        raise DesignError(f"design must be an esiac_sym.Design, got {type(spec).__name__}")
    defaults = []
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
    mes_spec = spec.mes
    if isinstance(mes_spec, str) and mes_spec == _DEFAULT:
        mes_spec = None
        if controller.n_params:
            mes_spec = default_mes(controller.n_params, spec.t_f or DEFAULT_T_F)
            defaults.append("mes: discrete eq. esa_gen with Table 3 amplitudes, omega = 9.9, 9.8, ...")
    mes = None
    if mes_spec is not None:
        if controller.n_params == 0:
            raise DesignError("mes given but the design has no uncertainty to estimate (uncertainty=None)")
        mes = build_mes(mes_spec, controller.n_params)
    t_f = _cycle_time(spec.t_f, mes)
    if spec.t_f is None and (mes is None or mes.t_f is None):
        defaults.append(f"t_f: {DEFAULT_T_F:g} s (Tables 2 and 3)")
    if spec.cost is None:
        defaults.append("cost: weight 1 on every tracking-error derivative")
    cost = build_cost(spec.cost, rd, t_f)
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

