"""Verification scenarios: the true plant, the learning run and its pass/fail criteria.

A model file lists scenarios in ``es.Design(scenarios=[...])``; ``--verify``
simulates each (:mod:`esiac_sym.verify.simulate`), checks it (:mod:`esiac_sym.verify.verification`)
and reports it (:mod:`esiac_sym.report`).

The plant of a scenario is eq. ``model`` with its *true* uncertainty:

* ``delta``: the true parameter vector, same layout as ``delta_hat`` (a
  constant, or a callable ``t -> SX`` for ``Delta(t)`` such as eq.
  ``time-varying``). It is what ``e_Delta = Delta - Delta^`` of the ISS bound is
  measured against, and it fixes the default ``Delta b``: ``Delta(t)`` for
  Case 1 (eq. ``case1``), ``Delta(t) L(x)`` for the state-dependent cases with
  an m x 1 ``L`` (eq. ``robot_case2``: ``Delta b = diag(D1, D2) G(q)``),
  ``Delta(t) (Q(x) + eta(t))`` for Case 3 (eq. ``affine``, needs ``eta``);
* ``delta_b``: any other ``Delta b``, a callable ``(x, t) -> SX`` m-vector in
  the linearized coordinates of eq. ``model_un``;
* ``delta_f``: the uncertainty in state coordinates, ``(x, t) -> SX`` n-vector,
  instead of the matched ``Delta f = g(x) A(x)^+ Delta b`` used otherwise
  (exactly ``[0; Delta b]`` for the manipulator, where ``g = [0; H^-1]`` and
  ``A = H^-1``).

Time: each learning iteration ``k`` runs the tracking task over ``tau in [0, t_f]``
from ``x0`` (the reference restarts each cycle). ``Delta(t)`` sees global time
``t = k t_f + tau`` (``time="global"``, default: eq. ``time-varying`` varies over
hundreds of seconds, far longer than one cycle, so the paper's "track Delta(t)
within 100 iterations" needs it), or per-cycle time ``tau`` (``time="cycle"``).

The initial state: the paper says only "x0 is a given initial condition"
(eq. ``model``). The default ``x0="reference"`` starts every cycle on the
reference, ``xi(x0) = [y_d(0), ..., y_d^(r-1)(0)]`` (``z(0) = 0``), so ``J``
measures only the effect of the uncertainty; give a vector for any other
choice and say why in ``description``.

The plant (``plant``): None, the design model; an :class:`~esiac_sym.System`
of the same robot with other parameters (model mismatch), which every run of
the scenario integrates (:mod:`esiac_sym.verify.plants.model_plant`); or a
:class:`~esiac_sym.verify.plants.mujoco.MuJoCoPlant`, a MuJoCo model stepped
with the compiled runtime and compared with the CasADi sampled run
(:mod:`esiac_sym.verify.targets.mujoco`).

Criteria decide pass/fail (``--verify`` exits non-zero on a failure); claims
are statements of the paper, evaluated the same way and reported beside the
measured value, never turned into pass/fail.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Optional, Sequence, Tuple, Union

import casadi as ca
import numpy as np

from ..errors import DesignError
from ..model.expressions import check_count, check_number
from ..model.system import System, json_float
from .plants.mujoco import MuJoCoPlant

__all__ = [
    "Scenario", "IntegratorSpec", "METHODS",
    "Criterion", "ISSMargin", "InitialCost", "CostBelow", "CostDecrease", "CostBounded", "EstimateError",
    "TrackingErrorBelow", "Claim", "CheckResult",
]

#: Integration methods (see :class:`IntegratorSpec`).
METHODS = ("auto", "implicit_sign", "cvodes", "rk4", "rk45", "rosenbrock", "collocation")
_TIME = ("global", "cycle")
_KINDS = ("nominal", "faithful", "sensitivity", "improvement")
#: Window (iterations) of the default learning criterion: mean J of the last 10 iterations <= J_0.
DEFAULT_LEARNING_WINDOW = 10


@dataclass(frozen=True)
class IntegratorSpec:
    """How a cycle is integrated (``casadi.integrator``), and the limits that stop a stalled run.

    Parameters
    ----------
    method : {"auto", "implicit_sign", "cvodes", "rk4", "rk45", "rosenbrock", "collocation"}
        ``"implicit_sign"``: for a law that switches with the exact ``sign``
        (eq. ``case2``, ``case3``): the set-valued implicit step of the sign
        (chattering-free, converges to the Filippov solution; Acary and
        Brogliato 2010), the stiff high-gain term linearly implicit,
        extrapolated to order 4 over each macro-step ``step`` (default: the
        sample interval), graded steps at the cycle's start
        (:mod:`esiac_sym.verify.stiff`).
        ``"cvodes"``: adaptive BDF with Newton (stiff, smooth loops).
        ``"rk4"``: classical RK4 with a fixed step (CasADi ``erk``), which
        steps through the exact ``sign`` of eq. ``case2`` (chattering around
        the sliding surface instead of sliding on it) below the explicit
        stability limit of the stiff loop. ``"rk45"``: adaptive explicit 5(4)
        pair. ``"rosenbrock"``: linearly implicit, L-stable, adaptive or fixed
        (``step``); for stiff smooth loops. ``"collocation"``: fixed-grid
        implicit Radau (fails on the exact ``sign``: Newton does not converge).
        The exact ``sign`` has no derivative for a Newton iteration and makes
        adaptive steps collapse in sliding mode.
        ``"auto"``: ``"implicit_sign"`` when the controller switches with the
        exact ``sign``, ``"cvodes"`` otherwise.
    rtol, atol : float
        Tolerances of the adaptive methods (cost quadrature included).
    step : float, optional
        Fixed step of ``rk4``/``rosenbrock``/``collocation``, macro-step of
        ``implicit_sign`` (at most the sample interval). Default for
        ``rk4``: half the RK4 stability limit ``2.785 / rho``, ``rho`` the
        largest spectral radius of the closed-loop Jacobian over ``x0`` and
        sampled states of the model's domain, and at most one sample interval.
    samples : int
        Samples per cycle, endpoints included (the ISS check is made at each).
    max_num_steps : int
        Adaptive methods: most steps per sample interval before the cycle is
        declared stalled (CVODES "too much work").
    jit : bool, optional
        Compile the closed loop to C for the run (needs a C compiler; once per
        generated source, :mod:`esiac_sym.codegen.compile_cache`); default: for
        ``implicit_sign``, ``rk4`` and ``rk45`` when ``gcc``/``cc`` is found.
    max_wall_time : float
        Seconds a scenario may run; checked between cycles.

    Raises
    ------
    DesignError
        An unknown ``method``, a tolerance, ``step`` or ``max_wall_time`` that
        is not a positive number, ``samples`` not an int >= 2,
        ``max_num_steps`` not a positive int, or a ``jit`` that is not
        True, False or None.

    Examples
    --------
    >>> import esiac_sym as es
    >>> spec = es.IntegratorSpec(method="rk4", step=1e-3, samples=201)
    >>> spec.method, spec.step, spec.samples
    ('rk4', 0.001, 201)
    >>> sc = es.Scenario("coarse", delta=[2.0], iterations=3, integrator=spec)
    """

    method: str = "auto"
    rtol: float = 1e-8
    atol: float = 1e-10
    step: Optional[float] = None
    samples: int = 401
    max_num_steps: int = 2000
    jit: Optional[bool] = None
    max_wall_time: float = 600.0

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise DesignError(f"integrator method must be one of {', '.join(METHODS)}, got {self.method!r}")
        for name in ("rtol", "atol", "max_wall_time"):
            _positive(getattr(self, name), f"integrator {name}")
        if self.step is not None:
            _positive(self.step, "integrator step")
        if not isinstance(self.samples, int) or isinstance(self.samples, bool) or self.samples < 2:
            raise DesignError(f"integrator samples must be an int >= 2 (endpoints included), got {self.samples!r}")
        if not isinstance(self.max_num_steps, int) or isinstance(self.max_num_steps, bool) or self.max_num_steps < 1:
            raise DesignError(f"integrator max_num_steps must be a positive int, got {self.max_num_steps!r}")
        if self.jit is not None and not isinstance(self.jit, bool):
            raise DesignError(f"integrator jit must be True, False or None (default: when a compiler is found), "
                              f"got {self.jit!r}")

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def _numbers(crit, **fields) -> None:
    """Check (and store as float) the numeric fields of a criterion: ``name={"above": 0}`` or ``{"at_least": 1}``."""
    cls = type(crit).__name__
    for name, bound in fields.items():
        object.__setattr__(crit, name, check_number(getattr(crit, name), f"{cls} {name}", DesignError, **bound))


def _positive(v, what: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
        raise DesignError(f"{what} must be a positive number, got {v!r}")
    return float(v)


@dataclass(frozen=True)
class CheckResult:
    """The outcome of a criterion or a claim on one scenario run."""

    name: str
    passed: Optional[bool]
    measured: str
    expected: str
    detail: str = ""

    def to_dict(self) -> dict:
        return dict(self.__dict__)


class Criterion:
    """Base of the pass/fail criteria; ``evaluate(metrics)`` returns a :class:`CheckResult`.

    ``metrics`` is a :class:`esiac_sym.verify.verification.ScenarioMetrics` (arrays per
    iteration ``J``, ``estimate_error``, ...). A run that ended with a fault
    is evaluated on the iterations it completed.
    """

    def evaluate(self, metrics) -> CheckResult:  # pragma: no cover - interface
        raise NotImplementedError

    def to_dict(self) -> dict:
        return {"kind": type(self).__name__, **self.__dict__}


def _nz(metrics) -> int:
    return int(len(metrics.J))


@dataclass(frozen=True)
class ISSMargin(Criterion):
    """The ISS certificate along the trajectory: at every sample ``bound - dV/dt >= -(atol + rtol * scale)``.

    ``dV/dt`` is eq. ``general`` with the plant's true ``Delta b``; ``bound`` is
    the theorem proof's (e.g. ``-|z|^2 + |e_Delta|^2 / 2``); ``scale`` is the
    largest of ``|dV/dt|``, ``|bound|`` and 1 at that sample (round-off).
    Every :class:`Scenario` has one among its criteria (added when none is given).

    Parameters
    ----------
    atol : float
        Absolute slack for round-off, ``>= 0`` (default 1e-9).
    rtol : float
        Slack relative to ``scale``, ``>= 0`` (default 1e-9).

    Raises
    ------
    DesignError
        A tolerance that is not a non-negative number.

    Examples
    --------
    >>> import numpy as np
    >>> from types import SimpleNamespace
    >>> import esiac_sym as es
    >>> metrics = SimpleNamespace(iss_margin=np.array([[0.0, 0.5]]), iss_scale=np.ones((1, 2)),
    ...                           tau=np.array([0.0, 4.0]))
    >>> es.ISSMargin().evaluate(metrics).passed
    True
    """

    atol: float = 1e-9
    rtol: float = 1e-9

    def __post_init__(self) -> None:
        _numbers(self, atol={"at_least": 0}, rtol={"at_least": 0})

    def evaluate(self, metrics) -> CheckResult:
        expected = f">= -({self.atol:g} + {self.rtol:g} scale) at every sample"
        margin, scale = metrics.iss_margin, metrics.iss_scale
        if margin is None or np.size(margin) == 0:
            return CheckResult("ISS certificate along the trajectory", None, "n/a (no sample)", expected)
        margin = np.asarray(margin, dtype=float)
        slack = margin + self.atol + self.rtol * np.asarray(scale, dtype=float)
        ok = bool(np.all(np.isfinite(margin)) and np.all(slack >= 0))
        k, j = np.unravel_index(int(np.nanargmin(margin)), margin.shape)
        meas = (f"worst margin {margin[k, j]:.3e} at iteration {k}, tau = {metrics.tau[j]:.4g} s "
                f"(scale {scale[k, j]:.3g})")
        return CheckResult("ISS certificate along the trajectory", ok, meas, expected)


@dataclass(frozen=True)
class InitialCost(Criterion):
    """``J`` of the first iteration within ``rtol`` of ``value`` ("J starts around value").

    Parameters
    ----------
    value : float
        The expected ``J_0``, a positive number (for ``J_0 == 0`` use :class:`CostBelow`).
    rtol : float
        Relative tolerance, positive (default 0.25: within 25 %).

    Raises
    ------
    DesignError
        ``value`` or ``rtol`` not a positive number.

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> import esiac_sym as es
    >>> es.InitialCost(1.0).evaluate(SimpleNamespace(J=[1.1, 0.4])).measured
    'J_0 = 1.1'
    """

    value: float
    rtol: float = 0.25

    def __post_init__(self) -> None:
        # J >= 0, and a relative tolerance around 0 would ask for J_0 == 0 exactly: use CostBelow for that
        _numbers(self, value={"above": 0}, rtol={"above": 0})

    def evaluate(self, metrics) -> CheckResult:
        if _nz(metrics) == 0:
            return CheckResult("initial cost", False, "no iteration completed", f"J_0 ~ {self.value:g}")
        j0 = float(metrics.J[0])
        ok = abs(j0 - self.value) <= self.rtol * abs(self.value)
        return CheckResult("initial cost", ok, f"J_0 = {j0:.4g}", f"J_0 = {self.value:g} +- {100 * self.rtol:g} %")


@dataclass(frozen=True)
class CostBelow(Criterion):
    """``J < value``: at the last iteration, or (``within=N``) at some iteration among the first N.

    Parameters
    ----------
    value : float
        The bound on ``J``, a positive number.
    within : int, optional
        ``N``: pass when some ``J_k`` with ``k < N`` is below ``value``; None
        (the default): the last iteration's ``J``.

    Raises
    ------
    DesignError
        ``value`` not a positive number, or ``within`` not a positive int.

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> import esiac_sym as es
    >>> r = es.CostBelow(0.5, within=3).evaluate(SimpleNamespace(J=[1.0, 0.6, 0.4, 0.7]))
    >>> r.passed, r.measured
    (True, 'J_0 = 1, first at iteration 2')
    """

    value: float
    within: Optional[int] = None

    def __post_init__(self) -> None:
        _numbers(self, value={"above": 0})  # J >= 0: J < value <= 0 could never pass
        if self.within is not None:
            object.__setattr__(self, "within", check_count(self.within, "CostBelow within (iterations)", DesignError))

    def evaluate(self, metrics) -> CheckResult:
        J = np.asarray(metrics.J, dtype=float)
        if J.size == 0:
            return CheckResult("cost below", False, "no iteration completed", f"J < {self.value:g}")
        if self.within is None:
            ok = bool(J[-1] < self.value)
            return CheckResult("final cost", ok, f"J_final = {J[-1]:.4g}", f"J < {self.value:g} at the last iteration")
        head = J[: self.within]
        below = np.flatnonzero(head < self.value)
        first = f"first at iteration {int(below[0])}" if below.size else f"min {head.min():.4g}"
        ok = bool(below.size)
        return CheckResult("cost below within", ok, f"J_0 = {J[0]:.4g}, {first}",
                           f"J < {self.value:g} within {self.within} iterations")


@dataclass(frozen=True)
class CostDecrease(Criterion):
    """``mean(J over the last window iterations) <= J_0 / factor``.

    ``factor=1`` (the default criterion with ``window=10``): learning did not
    make tracking worse.

    Parameters
    ----------
    factor : float
        The decrease asked for, a positive number (default 1: no increase).
    window : int
        Number of last iterations averaged, a positive int (default 1).
    rtol : float
        Relative slack for round-off, in ``[0, 1)`` (default 1e-9): a loop that
        does not learn gives ``J_k = J_0 (1 + 1e-16)``, not worse.

    Raises
    ------
    DesignError
        A ``factor`` that is not positive, a ``window`` that is not a positive int, or ``rtol``
        outside ``[0, 1)``.

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> import esiac_sym as es
    >>> es.CostDecrease(2.0).evaluate(SimpleNamespace(J=[1.0, 0.4])).passed
    True
    """

    factor: float = 1.0
    window: int = 1
    #: relative slack for round-off: a loop that does not learn gives J_k = J_0 (1 + 1e-16), not worse
    rtol: float = 1e-9

    def __post_init__(self) -> None:
        _positive(self.factor, "CostDecrease factor")
        if not isinstance(self.window, int) or isinstance(self.window, bool) or self.window < 1:
            raise DesignError(f"CostDecrease window must be a positive int, got {self.window!r}")
        if isinstance(self.rtol, bool) or not isinstance(self.rtol, (int, float)) or not 0 <= self.rtol < 1:
            raise DesignError(f"CostDecrease rtol must be a number in [0, 1), got {self.rtol!r}")

    def evaluate(self, metrics) -> CheckResult:
        J = np.asarray(metrics.J, dtype=float)
        if J.size == 0:
            return CheckResult("cost decrease", False, "no iteration completed", "")
        tail = float(np.mean(J[-self.window:]))
        ok = bool(tail <= J[0] / self.factor * (1 + self.rtol))
        name = "learning did not make J worse" if self.factor == 1 else "cost decrease"
        return CheckResult(name, ok, f"J_0 = {J[0]:.4g}, mean of last {min(self.window, J.size)} = {tail:.4g}",
                           "<= J_0" if self.factor == 1 else f"<= J_0 / {self.factor:g}")


@dataclass(frozen=True)
class CostBounded(Criterion):
    """``max_k J_k <= factor * J_0`` (the learning never makes tracking much worse).

    Parameters
    ----------
    factor : float
        The largest growth allowed, at least 1 (default 2).

    Raises
    ------
    DesignError
        A ``factor`` below 1 (``J_0`` is one of the ``J_k``: it could never pass).

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> import esiac_sym as es
    >>> es.CostBounded().evaluate(SimpleNamespace(J=[1.0, 2.5, 0.4])).passed
    False
    """

    factor: float = 2.0

    def __post_init__(self) -> None:
        _numbers(self, factor={"at_least": 1})  # J_0 is one of the J_k: a factor below 1 can never pass

    def evaluate(self, metrics) -> CheckResult:
        J = np.asarray(metrics.J, dtype=float)
        if J.size == 0:
            return CheckResult("cost bounded", False, "no iteration completed", "")
        ok = bool(np.all(np.isfinite(J)) and J.max() <= self.factor * J[0])
        return CheckResult("cost bounded", ok, f"max J = {J.max():.4g} (J_0 = {J[0]:.4g})", f"<= {self.factor:g} J_0")


@dataclass(frozen=True)
class EstimateError(Criterion):
    """``|delta_hat_k - Delta|`` (Euclidean, parameter vector) ``<= value`` over the last ``window`` iterations.

    For a time-varying ``Delta(t)`` the true value of iteration k is its mean over the cycle.

    Parameters
    ----------
    value : float
        The bound on the estimate error, a positive number.
    window : int
        Number of last iterations that must all meet it, a positive int (default 1).

    Raises
    ------
    DesignError
        ``value`` not a positive number, or ``window`` not a positive int.

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> import esiac_sym as es
    >>> es.EstimateError(0.1, window=2).evaluate(SimpleNamespace(estimate_error=[2.0, 0.05, 0.08])).passed
    True
    """

    value: float
    window: int = 1

    def __post_init__(self) -> None:
        _numbers(self, value={"above": 0})
        object.__setattr__(self, "window", check_count(self.window, "EstimateError window (iterations)", DesignError))

    def evaluate(self, metrics) -> CheckResult:
        e = np.asarray(metrics.estimate_error, dtype=float)
        if e.size == 0:
            return CheckResult("estimate error", False, "no iteration completed", f"<= {self.value:g}")
        tail = e[-self.window:]
        ok = bool(np.all(tail <= self.value))
        return CheckResult("estimate error", ok,
                           f"max |delta_hat - Delta| over last {tail.size} = {tail.max():.4g} (final {e[-1]:.4g})",
                           f"<= {self.value:g}")


@dataclass(frozen=True)
class TrackingErrorBelow(Criterion):
    """Largest output tracking error ``max_t |y - y_d|_inf`` of the last iteration ``<= value``.

    Parameters
    ----------
    value : float
        The bound on the tracking error, a positive number.

    Raises
    ------
    DesignError
        ``value`` not a positive number.

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> import esiac_sym as es
    >>> es.TrackingErrorBelow(0.01).evaluate(SimpleNamespace(max_output_error=[0.1, 0.005])).passed
    True
    """

    value: float

    def __post_init__(self) -> None:
        _numbers(self, value={"above": 0})

    def evaluate(self, metrics) -> CheckResult:
        e = np.asarray(metrics.max_output_error, dtype=float)
        if e.size == 0:
            return CheckResult("tracking error", False, "no iteration completed", f"<= {self.value:g}")
        return CheckResult("tracking error", bool(e[-1] <= self.value), f"max |y - y_d| = {e[-1]:.4g} (last iteration)",
                           f"<= {self.value:g}")


@dataclass(frozen=True)
class Claim:
    """A statement of the paper, checked by ``check`` and reported (never pass/fail).

    ``text`` quotes or paraphrases the paper; ``source`` names where (e.g.
    "Sec. 5.2, Fig. 2"); ``note`` is what the reproduction knows about a
    difference (it is printed beside the measured value).

    Parameters
    ----------
    text : str
        The paper's statement, non-empty.
    check : Criterion
        The criterion that measures it (:class:`CostBelow`, :class:`EstimateError`, ...).
    source : str
        Where in the paper (default ``""``).
    note : str
        What is known about a difference (default ``""``).

    Raises
    ------
    DesignError
        An empty ``text``, a ``check`` that is not a criterion, or a
        ``source``/``note`` that is not a string.

    Examples
    --------
    >>> import esiac_sym as es
    >>> claim = es.Claim("J falls below 0.5 within 3 iterations", es.CostBelow(0.5, within=3),
    ...                  source="Sec. 5.2, Fig. 2")
    >>> sc = es.Scenario("paper", delta=[2.0], iterations=5, claims=[claim])
    >>> sc.claims[0].source
    'Sec. 5.2, Fig. 2'
    """

    text: str
    check: Criterion
    source: str = ""
    note: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.text, str) or not self.text.strip():
            raise DesignError(f"Claim text must be a non-empty string (the paper's statement), got {self.text!r}")
        if not isinstance(self.check, Criterion):
            raise DesignError(f"Claim check must be an es criterion (CostBelow, EstimateError, ...), got "
                              f"{type(self.check).__name__}")
        for name in ("source", "note"):
            if not isinstance(getattr(self, name), str):
                raise DesignError(f"Claim {name} must be a string, got {type(getattr(self, name)).__name__}")

    def to_dict(self) -> dict:
        return {"text": self.text, "source": self.source, "note": self.note, "check": self.check.to_dict()}


Callable2 = Callable[[Any, Any], Any]


@dataclass(frozen=True)
class Scenario:
    """One verification run of a design (see the module docstring).

    Parameters
    ----------
    name : str
        Identifier (letters, digits, ``_``, ``-``); names the figures.
    delta : sequence of float or callable, optional
        True parameter vector (``delta_hat``'s layout), constant or ``t -> SX``.
        Required when the design estimates parameters.
    x0 : "reference" or sequence of float
        Initial state of every cycle (the paper does not state it).
    iterations : int
        Learning iterations (cycles of ``t_f``), a positive int (default 100).
    delta_b, delta_f : callable, optional
        ``(x, t) -> SX``: the true ``Delta b`` (m) or ``Delta f`` (n), instead of the default.
    eta : callable, optional
        ``t -> SX`` m-vector: the unknown ``eta(t)`` of Case 3 (eq. ``affine``).
    time : {"global", "cycle"}
        The time ``Delta(t)`` sees: ``k t_f + tau`` or ``tau``.
    integrator : IntegratorSpec
        How each cycle is integrated (default ``IntegratorSpec()``: ``"auto"``).
    criteria : sequence of Criterion
        Pass/fail. An :class:`ISSMargin` is added when none is given. With no
        criteria at all, the default is ``ISSMargin()`` and ``CostDecrease(factor=1,
        window=10)``: the certificate holds and learning did not make tracking
        worse (mean ``J`` of the last 10 iterations ``<= J_0``).
    claims : sequence of Claim
        The paper's statements to compare with (reported only).
    kind : {"nominal", "faithful", "sensitivity", "improvement"}
        ``nominal`` (default): the design as given, on your model.
        ``faithful``: a set-up as the paper states it (the bundled examples);
        ``sensitivity`` (a parameter the paper does not fix, changed) and
        ``improvement`` (a design option beside the paper's) are labelled so in
        the report.
    variant : mapping, optional
        Replacements of :class:`~esiac_sym.Design` fields for this scenario
        (an improvement that needs a different design, e.g. ``{"switching":
        es.BoundaryLayer(0.01)}``); the report labels it.
    description : str
        Why this scenario, and the choice of ``x0``.
    sil : bool, optional
        Also run the loop with the compiled C controller and MES (software in
        the loop) and compare it with the CasADi run. Default (None): on for the
        first scenario of the design, off for the others. ``--no-sil`` turns it
        off everywhere.
    sample_period : float, False or None
        The sampled run (:mod:`esiac_sym.verify.targets.sampled`): the plant in
        continuous time, the compiled runtime (``<name>_esiac_step``) with a
        zero-order hold at this period, computing ``J`` and updating the
        estimate itself; compared with the continuous-time run. None
        (default): the design's ``T_s`` (``Design.sample_period``); False: no
        sampled run. It must divide ``t_f``.
    saturation : (sequence, sequence), optional
        ``(u_min, u_max)`` of the runtime in the sampled run (default: the
        runtime's, the model's ``input_limits`` or none); ``-inf``/``inf`` for none.
    rate_limit : sequence of float, optional
        ``|du/dt|`` bound per input of the runtime in the sampled run (default none).
    plant : None, System or MuJoCoPlant
        The true plant. None (default): the design model. A
        :class:`~esiac_sym.System`: every run of the scenario (continuous-time,
        software in the loop, sampled, the probes) integrates it instead of the
        design model, with the scenario's uncertainty matched through its own
        decoupling matrix; it must have the design model's ``n``, ``m``, ``p``
        and state, input and output names (checked with the design, a
        DesignError naming the scenario). A
        :class:`~esiac_sym.verify.plants.mujoco.MuJoCoPlant`: the CasADi runs
        integrate the design model, and a MuJoCo run of the same robot, with
        the compiled runtime computing the torques, is compared per iteration
        with the sampled run (which it needs: ``sample_period`` may not be False).
        With a true plant, the uncertainty is the plant's difference from the
        design model and nothing else (``add_delta``).
    add_delta : bool
        With a ``plant``: also add the modelled uncertainty of ``delta`` (its
        ``Delta b``, matched through the plant's own decoupling matrix) on top
        of the plant, e.g. a heavier arm under the paper's ``Delta(t)``, or a
        MuJoCo run of the design's own URDF that learns the paper's ``Delta``.
        Default False: the true plant is the uncertainty, and ``delta`` is only
        the value the estimate is measured against (e.g. a payload's true
        mass). Explicit ``delta_b``/``delta_f`` are always added. Without a
        plant it changes nothing (the uncertainty is the modelled one).

    Raises
    ------
    DesignError
        A field of the wrong type or value (name, iterations, time, kind,
        integrator, ``x0``, ``delta``, the callables, ``sil``,
        ``sample_period``, saturation, rate limit, plant, criteria, claims,
        variant), with a message naming the scenario. Whether it fits the
        design is checked when it is simulated.

    Examples
    --------
    >>> import esiac_sym as es
    >>> sc = es.Scenario("unknown_load", delta=[2.0], iterations=5, description="a constant load torque")
    >>> sc.x0, sc.criteria
    ('reference', (ISSMargin(atol=1e-09, rtol=1e-09), CostDecrease(factor=1.0, window=10, rtol=1e-09)))
    >>> es.Scenario("drift", delta=lambda t: [2.0 + 0.1 * t], criteria=[es.EstimateError(0.5)]).criteria
    (ISSMargin(atol=1e-09, rtol=1e-09), EstimateError(value=0.5, window=1))
    >>> es.Scenario("two words")
    Traceback (most recent call last):
    ...
    esiac_sym.errors.DesignError: scenario name must be letters, digits, '_' or '-', got 'two words'
    """

    name: str
    delta: Any = None
    x0: Union[str, Sequence[float]] = "reference"
    iterations: int = 100
    delta_b: Optional[Callable2] = None
    delta_f: Optional[Callable2] = None
    eta: Optional[Callable[[Any], Any]] = None
    time: str = "global"
    integrator: IntegratorSpec = field(default_factory=IntegratorSpec)
    criteria: Sequence[Criterion] = ()
    claims: Sequence[Claim] = ()
    kind: str = "nominal"
    variant: Optional[Mapping[str, Any]] = None
    description: str = ""
    sil: Optional[bool] = None
    sample_period: Union[None, bool, float] = None
    saturation: Optional[Tuple[Sequence[float], Sequence[float]]] = None
    rate_limit: Optional[Sequence[float]] = None
    #: not compared (a System's expressions have no equality) nor in the repr (they can be long)
    plant: Union[None, System, MuJoCoPlant] = field(default=None, compare=False, repr=False)
    add_delta: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name or not all(c.isalnum() or c in "_-" for c in self.name):
            raise DesignError(f"scenario name must be letters, digits, '_' or '-', got {self.name!r}")
        where = f"scenario {self.name}"
        if not isinstance(self.iterations, int) or isinstance(self.iterations, bool) or self.iterations < 1:
            raise DesignError(f"{where}: iterations must be a positive int, got {self.iterations!r}")
        if self.time not in _TIME:
            raise DesignError(f"{where}: time must be 'global' (k t_f + tau) or 'cycle' (tau), got {self.time!r}")
        if self.kind not in _KINDS:
            raise DesignError(f"{where}: kind must be one of {', '.join(_KINDS)}, got {self.kind!r}")
        if not isinstance(self.integrator, IntegratorSpec):
            raise DesignError(f"{where}: integrator must be an es.IntegratorSpec, got {type(self.integrator).__name__}")
        if isinstance(self.x0, str):
            if self.x0 != "reference":
                raise DesignError(f"{where}: x0 must be 'reference' or a vector, got {self.x0!r}")
        else:
            object.__setattr__(self, "x0", _constant(self.x0, f"{where}: x0", "'reference' or a vector"))
        for nm in ("delta_b", "delta_f", "eta"):
            v = getattr(self, nm)
            if v is not None and not callable(v):
                raise DesignError(f"{where}: {nm} must be a callable, got {type(v).__name__}")
        if self.delta is not None and not callable(self.delta):
            object.__setattr__(self, "delta", _constant(self.delta, f"{where}: delta", "numbers or a callable t -> SX"))
        if not isinstance(self.description, str):
            raise DesignError(f"{where}: description must be a string, got {type(self.description).__name__}")
        if self.sil is not None and not isinstance(self.sil, bool):
            raise DesignError(f"{where}: sil must be True, False or None (default: the first scenario), "
                              f"got {self.sil!r}")
        sp = self.sample_period
        if sp is True or (sp is not None and sp is not False and (isinstance(sp, bool) or not isinstance(
                sp, (int, float)) or not math.isfinite(sp) or sp <= 0)):
            raise DesignError(f"{where}: sample_period must be a positive number, False (no sampled run) or None "
                              f"(the design's T_s), got {sp!r}")
        if self.saturation is not None:
            try:
                lo, hi = self.saturation
            except (TypeError, ValueError):
                raise DesignError(f"{where}: saturation must be a pair (u_min, u_max)") from None
            lo = _limits(lo, f"{where}: saturation u_min")
            hi = _limits(hi, f"{where}: saturation u_max")
            if len(lo) != len(hi) or not all(a < b for a, b in zip(lo, hi)):
                raise DesignError(f"{where}: saturation needs u_min < u_max entry by entry, got {lo} and {hi}")
            object.__setattr__(self, "saturation", (lo, hi))
        if self.rate_limit is not None:
            rl = _limits(self.rate_limit, f"{where}: rate_limit")
            if not all(v > 0 for v in rl):
                raise DesignError(f"{where}: rate_limit must be positive (inf: none), got {rl}")
            object.__setattr__(self, "rate_limit", rl)
        if self.plant is not None and not isinstance(self.plant, (System, MuJoCoPlant)):
            raise DesignError(f"{where}: plant must be None (the design model), an es.System or an es.MuJoCoPlant, "
                              f"got {type(self.plant).__name__}")
        if not isinstance(self.add_delta, bool):
            raise DesignError(f"{where}: add_delta must be True or False, got {self.add_delta!r}")
        if isinstance(self.plant, MuJoCoPlant) and self.sample_period is False:
            raise DesignError(f"{where}: a MuJoCo plant runs against the sampled run; sample_period cannot be False")
        if isinstance(self.criteria, Criterion):
            raise DesignError(f"{where}: criteria must be a list of criteria, "
                              f"got a single {type(self.criteria).__name__}")
        crit = tuple(self.criteria)
        for c in crit:
            if not isinstance(c, Criterion):
                raise DesignError(f"{where}: criteria must be es criteria (ISSMargin, CostBelow, ...), got {c!r}")
        if not crit:
            crit = (ISSMargin(), CostDecrease(factor=1.0, window=DEFAULT_LEARNING_WINDOW))
        if not any(isinstance(c, ISSMargin) for c in crit):
            crit = (ISSMargin(),) + crit
        object.__setattr__(self, "criteria", crit)
        claims = tuple(self.claims)
        for c in claims:
            if not isinstance(c, Claim):
                raise DesignError(f"{where}: claims must be es.Claim, got {type(c).__name__}")
        object.__setattr__(self, "claims", claims)
        if self.variant is not None:
            if not isinstance(self.variant, Mapping):
                raise DesignError(f"{where}: variant must be a mapping of Design fields, "
                                  f"got {type(self.variant).__name__}")
            object.__setattr__(self, "variant", dict(self.variant))

    def to_dict(self) -> dict:
        """The scenario as data (callables by their source text when available; ``plant`` only when given)."""
        d = {
            "name": self.name,
            "kind": self.kind,
            "description": self.description,
            "x0": self.x0 if isinstance(self.x0, str) else list(self.x0),
            "iterations": self.iterations,
            "delta": _describe(self.delta),
            "delta_b": _describe(self.delta_b),
            "delta_f": _describe(self.delta_f),
            "eta": _describe(self.eta),
            "time": self.time,
            "integrator": self.integrator.to_dict(),
            "criteria": [c.to_dict() for c in self.criteria],
            "claims": [c.to_dict() for c in self.claims],
            "variant": None if self.variant is None else {k: repr(v) for k, v in sorted(self.variant.items())},
            "sil": self.sil,
            "sample_period": self.sample_period,
            "saturation": None if self.saturation is None else [[json_float(v) for v in b] for b in self.saturation],
            "rate_limit": None if self.rate_limit is None else [json_float(v) for v in self.rate_limit],
        }
        if self.plant is not None:
            d["add_delta"] = self.add_delta
        if isinstance(self.plant, System):
            d["plant"] = {"kind": "System", "name": self.plant.name, "n": self.plant.n, "p": self.plant.p,
                          "m": self.plant.m}
        elif self.plant is not None:
            d["plant"] = self.plant.to_dict()
        return d


def _limits(value: Any, what: str) -> Tuple[float, ...]:
    """Numbers, +-inf allowed, no NaN."""
    try:
        arr = np.asarray(value, dtype=float).ravel()
    except (TypeError, ValueError):
        raise DesignError(f"{what} must be numbers (inf for none), got {value!r}") from None
    if arr.size == 0 or np.any(np.isnan(arr)):
        raise DesignError(f"{what} must be numbers without NaN (inf for none), got {value!r}")
    return tuple(float(v) for v in arr)


def _constant(value: Any, what: str, expected: str) -> tuple:
    """A constant vector (numbers, an array, a DM or an SX without symbols) as floats; else a DesignError.

    An SX with symbols is refused by name, not turned into NaN by NumPy.
    """
    if isinstance(value, ca.MX):
        raise DesignError(f"{what} must be {expected}, got a casadi.MX expression")
    if isinstance(value, ca.SX):
        names = [str(v) for v in ca.symvar(value)]
        if names:
            raise DesignError(f"{what} uses {', '.join(names)}, but may depend on nothing (it is a constant; "
                              "Delta(t) is a callable t -> SX, a state-dependent uncertainty delta_b(x, t))")
        value = ca.evalf(value)
    if isinstance(value, ca.DM):
        value = np.array(value)
    if isinstance(value, (str, bytes)) or value is None:
        raise DesignError(f"{what} must be {expected}, got {value!r}")
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError):
        raise DesignError(f"{what} must be {expected}, got {value!r}") from None
    if arr.dtype.kind not in "iuf":  # None, strings, booleans, SX entries: not NaN, an error
        raise DesignError(f"{what} must be {expected}, got {value!r}")
    arr = arr.astype(float).ravel()
    if not np.all(np.isfinite(arr)):
        raise DesignError(f"{what} must be finite, got {[float(v) for v in arr]}")
    return tuple(float(v) for v in arr)


def _describe(v) -> Any:
    if v is None or isinstance(v, (tuple, list)):
        return None if v is None else list(v)
    import inspect

    try:
        src = inspect.getsource(v).strip()
    except (OSError, TypeError):
        src = repr(v)
    return " ".join(src.split())
