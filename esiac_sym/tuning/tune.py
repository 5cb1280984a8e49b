"""Estimator analysis, step 3: an MES tuned from the model, with its prediction and its check in simulation.

:func:`tune_mes` chooses, for one scenario and one MES form, the sampled
frequencies, the dither amplitudes and the gains, from the Hessian ``H`` of
the cycle cost at its minimizer (:mod:`esiac_sym.tuning.identifiability`)
and the averaged map of the form (:mod:`esiac_sym.synthesis.estimator.averaging`):

1. **frequencies**: sampled frequencies ``theta_i = omega_i t_f mod 2 pi``
   evenly spaced in a band where the form's averaged gain has the descent
   sign (``cos theta > 0`` for eq. ``esa``: ``[0.6, 1.1]`` rad; ``(0, pi)``
   for the others: ``[1.1, 1.9]`` rad), and with ``2 theta_min > theta_max``
   so that no sum of two sampled frequencies meets a third (the lemmas'
   condition and its aliased form, checked again by ``build_mes``);
   ``omega_i = (2 pi q + theta_i) / t_f`` with ``q`` putting them near 9.8 rad/s;
2. **gains**: per-parameter averaged gains ``c_i = mu / H_ii`` (a Jacobi
   scaling: equal rates on a diagonal ``H``) with one scale ``mu <= 0.3``
   (averaging needs the estimate to move slowly against the dither);
3. **dither**: amplitudes ``A_i = s |Delta| / sqrt(n)`` with one scale ``s``;
   the dither's cost penalty ``sum A_i^2 H_ii / 4`` at most
   ``penalty_fraction (J_0 - J_*)``;
4. a grid over ``(mu, s)`` (``mu`` only for eq. ``esa``, whose amplitude is
   its gain) keeps the pair whose **predicted error envelope** -- the averaged
   error ``|e_k|`` plus the dither ``|A|`` plus the ``J``-proportional
   excursion of the form (``j_excursion * J_k``, ``J_k = J_* + e_k' H e_k / 2``)
   -- stays below ``target |Delta|`` from the earliest iteration, never
   exceeds ``1.5 |e_0| + target |Delta|`` on the way, and has the stability
   measure at most 1 (half the bound 2: a margin);
5. the best predictions (``attempts``, one per dither scale, low-pass and
   dither shape -- equal amplitudes, or amplitudes ``~ H_ii^(-1/2)``: equal
   cost per parameter) run in closed loop (``2 N`` iterations, the scenario's
   integrator); a proposal **meets its target** when from iteration ``N`` on
   the estimate error is at most ``target |Delta|`` and ``J_N - J_* <= (J_0 -
   J_*) / 10``. While none does, a seeded random search in closed loop
   perturbs the best measured (``refine`` runs: ``mu`` and ``s`` by factors
   up to 2.5, the low-pass); the best measured is returned with what it
   measured and every run tried. The prediction is the averaged map's for it.

A direction that is not identifiable cannot be tuned: for a state-dependent
uncertainty under the paper's eq. ``case2`` (``u`` sees only ``||Delta_hat||``)
:func:`tune_mes` switches to the certainty-equivalence law
(``StateDependent(law="certainty_equivalence")``, not the paper's law, labelled)
unless ``law="paper"`` is asked for, and says so. Nothing is changed in the
design: the proposal is a labelled alternative (``MESTuning.spec``,
``MESTuning.variant()`` for a scenario).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from dataclasses import dataclass, field
from typing import Any, Optional, Tuple

import numpy as np

from ..numbers import fmt, DIAGNOSTIC_DIGITS, round_sig
from ..errors import DesignError
from ..synthesis.estimator import mes as mes_mod
from ..synthesis.pipeline import design as run_design
from ..verify.scenario import Scenario
from ..verify.closed_loop import scenario_design
from ..verify.simulate import simulate
from .identifiability import EstimatorAnalysis, analyse_estimator
from .landscape import CycleCost, cycle_mean_delta

__all__ = ["MESTuning", "tune_mes", "FORMS", "tuned_frequencies"]

_log = logging.getLogger(__name__)

#: The MES forms :func:`tune_mes` can tune: variant name -> spec class name.
FORMS = {"esa": "DiscreteMES", "esa_gen_discrete": "DiscreteMESGen", "filtered_es": "FilteredMES",
         "newton_es": "NewtonMES"}
_BANDS = {"esa": (0.6, 1.1)}
_BAND = (1.1, 1.9)
_TWO_PI = 2 * math.pi
#: A form's stability measure must stay at or below this (the bound is 2).
STABILITY_MARGIN = 1.0
#: Largest averaged step ``c_i H_ii`` per iteration: averaging needs the estimate to move slowly against the
#: dither (a dither period is 2 pi / theta = 3 to 10 iterations).
MU_MAX = 0.3


def tuned_frequencies(n: int, t_f: float, band: Tuple[float, float], near: float = 9.8) -> Tuple[float, ...]:
    """``n`` frequencies whose sampled values ``omega t_f mod 2 pi`` are evenly spaced in ``band`` (rad).

    The construction of :func:`esiac_sym.synthesis.estimator.mes.default_frequencies`
    on another band; ``2 band[0] > band[1]`` keeps every sum of two sampled
    frequencies off every third.
    """
    lo, hi = band
    d = (hi - lo) / 2 if n == 1 else (hi - lo) / (n - 1)
    q = max(0, round((near * t_f - 0.5 * (lo + hi)) / _TWO_PI))
    dec = max(0, math.ceil(math.log10(50.0 * t_f / d)))
    return tuple(round((_TWO_PI * q + hi - i * d) / t_f, dec) for i in range(n))


@dataclass(frozen=True)
class MESTuning:
    """A tuned MES for one scenario: the proposal, its prediction and what the closed loop measured."""

    scenario: str
    form: str
    spec: Any
    uncertainty: Any
    law_note: str
    feasible: bool
    reason: str
    analysis: EstimatorAnalysis = field(repr=False)
    target: float
    iterations: int
    prediction: Tuple[float, ...] = ()
    predicted_iteration: Optional[int] = None
    simulated_error: Tuple[float, ...] = ()
    simulated_J: Tuple[float, ...] = ()
    J_star: Optional[float] = None
    met: Optional[bool] = None
    attempts: Tuple[str, ...] = ()
    wall_s: float = 0.0
    #: the analysis under the design's own law, when the tuning switched to another (certainty equivalence)
    original: Optional[EstimatorAnalysis] = field(default=None, repr=False)

    @property
    def delta_norm(self) -> float:
        """``|Delta|`` of the scenario tuned on (the error target's scale)."""
        return float(np.linalg.norm(self.analysis.first.delta))

    def criteria(self, delta_norm: float) -> tuple:
        """What the proposal promised, as criteria: the ISS certificate, the error target from iteration
        ``iterations`` on (a run of ``2 iterations``), and ``J`` ten times lower."""
        from ..verify.scenario import CostDecrease, EstimateError, ISSMargin

        return (ISSMargin(), CostDecrease(10.0, window=10),
                EstimateError(self.target * delta_norm, window=self.iterations))

    def variant(self) -> dict:
        """The design fields a scenario replaces to run the proposal (``Scenario(variant=...)``)."""
        out = {"mes": self.spec}
        if self.uncertainty is not None:
            out["uncertainty"] = self.uncertainty
        return out

    def spec_text(self) -> str:
        """The proposal as model-file code (``es.<Class>(...)``), numbers as the record has them."""
        return spec_code(self.spec)

    def lines(self) -> list:
        out = [f"MES tuning for scenario {self.scenario} ({self.form}, not the paper's numbers): target |delta_hat "
               f"- Delta| <= {self.target:g} |Delta| within {self.iterations} iterations"]
        if self.law_note:
            out.append(f"  {self.law_note}")
        if not self.feasible:
            out.append(f"  not tunable: {self.reason}")
            return out
        out.append(f"  proposal: {self.spec_text()}")
        if self.prediction:
            it = "never" if self.predicted_iteration is None else f"from iteration {self.predicted_iteration}"
            out.append(f"  predicted (averaged map): error envelope below the target {it}; "
                       f"{_f(self.prediction[min(self.iterations, len(self.prediction) - 1)])} at iteration "
                       f"{self.iterations}")
        if self.simulated_error:
            e = np.asarray(self.simulated_error)
            N = self.iterations
            tail = float(np.max(e[N:])) if e.size > N else float(e[-1])
            Jmax = float(np.max(self.simulated_J))
            out.append(f"  simulated ({len(e)} iterations): |delta_hat - Delta| "
                       f"{_f(e[0])} -> {_f(e[min(N, e.size - 1)])} "
                       f"at iteration {N}, at most {_f(tail)} from iteration {N} on; J {_f(self.simulated_J[0])} -> "
                       f"{_f(self.simulated_J[min(N, len(self.simulated_J) - 1)])} (J_* {_f(self.J_star)}): "
                       f"{'meets' if self.met else 'misses'} the target; largest J {_f(Jmax)} "
                       f"({_f(Jmax / self.simulated_J[0])} J_0)")
        an = self.analysis
        if an.drift_per_cycle > 0 and self.spec is not None:
            rate = self._rate()
            if rate is not None and rate < 1:
                out.append(f"  tracking: Delta(t) drifts by up to {_f(an.drift_per_cycle)} per cycle; at the averaged "
                           f"rate {rate:.3g} per iteration the estimate lags by about drift / (1 - rate) = "
                           f"{_f(an.drift_per_cycle / (1 - rate))}")
        if self.reason:
            out.append(f"  note: {self.reason}")
        return out

    def _rate(self) -> Optional[float]:
        """The averaged map's contraction per iteration for the proposal, on the analysis's Hessian."""
        from ..synthesis.estimator.averaging import averaged_map

        try:
            avg = averaged_map(mes_mod.build_mes(self.spec, self.analysis.n_params))
            return float(avg.rate(self.analysis.first.derivatives.H))
        except (DesignError, ValueError, np.linalg.LinAlgError):
            return None

    def to_dict(self) -> dict:
        spec = spec_record(self.spec)
        return {
            "scenario": self.scenario, "form": self.form, "label": "tuned by esiac_sym, not the paper's numbers",
            "spec": spec, "code": self.spec_text(), "law": self.law_note or None, "feasible": self.feasible,
            "reason": self.reason, "target_fraction": self.target, "iterations": self.iterations,
            "prediction": round_sig(list(self.prediction), DIAGNOSTIC_DIGITS),
            "predicted_iteration": self.predicted_iteration,
            "simulated_error": round_sig(list(self.simulated_error), DIAGNOSTIC_DIGITS),
            "simulated_J": round_sig(list(self.simulated_J), DIAGNOSTIC_DIGITS),
            "J_star": round_sig(self.J_star), "met": self.met, "attempts": list(self.attempts),
            "analysis": self.analysis.to_dict(),
            "analysis_under_the_design_law": None if self.original is None else self.original.to_dict(),
        }


def spec_code(spec) -> str:
    """An MES spec as model-file code, ``es.<Class>(...)``: the fields set (None, ``check_aliasing`` and a
    constant dither's ``decay`` and ``decay_floor`` left out)."""
    if spec is None:
        return ""
    fields = []
    for f in dataclasses.fields(spec):
        v = getattr(spec, f.name)
        if v is None or f.name == "check_aliasing" or (f.name in ("decay", "decay_floor")
                                                        and getattr(spec, "decay", 1.0) == 1.0):
            continue
        fields.append(f"{f.name}={_code(v)}")
    return f"es.{type(spec).__name__}({', '.join(fields)})"


def spec_record(spec) -> Optional[dict]:
    """An MES spec as a JSON-ready record: its class and every field (tuples as lists); None for None."""
    if spec is None:
        return None
    return {"class": type(spec).__name__, **{f.name: _plain(getattr(spec, f.name)) for f in dataclasses.fields(spec)}}


def _f(v) -> str:  # the tuning's text: 3 digits
    return fmt(v, 3)


def _plain(v):
    if isinstance(v, tuple):
        return [_plain(x) for x in v]
    return v


def _code(v) -> str:
    if isinstance(v, (tuple, list)):
        return "[" + ", ".join(_code(x) for x in v) + "]"
    if isinstance(v, float):
        return repr(float(f"{v:.6g}"))
    return repr(v)


def _sig(v: float, d: int = 4) -> float:
    return float(f"{v:.{d}g}")


def _spec(form: str, t_f: float, omega, c, A, d0, H, bounds=None, lowpass: float = 1.0):
    """The MES spec of ``form`` with averaged gains ``c`` and dither amplitudes ``A`` (numbers to 4 digits)."""
    w = np.asarray(omega, float)
    th = np.mod(w * t_f, _TWO_PI)
    cls = getattr(mes_mod, FORMS[form])
    delta0 = [float(v) for v in d0]
    extra = {"bounds": bounds} if bounds is not None else {}
    if form == "esa":
        a = np.sqrt(2 * c / (t_f * np.cos(th)))
        return cls(a=[_sig(v) for v in a], omega=list(w), t_f=t_f, delta0=delta0, x0=delta0, **extra)
    if form == "esa_gen_discrete":
        alpha = 2 * A * np.sin(th / 2) / (t_f * np.sqrt(w))
        kappa = 4 * c * np.tan(th / 2) / (t_f ** 2 * alpha * w)
        return cls(alpha=[_sig(v) for v in alpha], kappa=[_sig(v) for v in kappa], omega=list(w), t_f=t_f,
                   delta0=delta0, **extra)
    h = 0.5
    z = np.exp(1j * th)
    reg = np.real((z - 1) / (z - 1 + h))
    if form == "filtered_es":
        gamma = 2 * c / (A * reg)
        return cls(a=[_sig(v) for v in A], gamma=[_sig(v) for v in gamma], omega=list(w), t_f=t_f, h=h, l=lowpass,
                   delta0=delta0, **extra)
    # newton_es: Newton step gamma on the preconditioned gradient, Gamma0 the inverse model Hessian
    mu = float(np.mean(c * np.diag(H)))
    G0 = np.linalg.inv(H)
    G0 = 0.5 * (G0 + G0.T)
    return cls(a=[_sig(v) for v in A], gamma=_sig(min(mu, 1.0)), omega=list(w), t_f=t_f, h=h, l=lowpass, r=0.05,
               Gamma0=[[_sig(v, 6) for v in row] for row in G0], delta0=delta0, **extra)


def _envelope(avg, H, e0, N: int, J_star: float, spec=None) -> np.ndarray:
    """Predicted bound on ``|delta_hat_k - Delta_*|``: averaged error + dither + J-proportional excursion.

    The excursions: ``j_excursion * J_k`` for the forms without a filter on
    ``J``; for the washout forms, the step ``gamma eta`` that a change of the
    mean cost ``J_k - J_(k-1)`` makes through the washout (the averaged map
    assumes a slowly varying mean: this is what that costs while it falls).
    """
    e = np.asarray(avg.predict(H, e0, N), dtype=float)
    # the quadratic model's J_k along the averaged error (its size is what the excursion scales with)
    Jk = J_star + 0.5 * float(np.max(np.linalg.eigvalsh(H))) * e ** 2 + avg.dither_penalty(H)
    A = float(np.linalg.norm(avg.dither_amplitude))
    exc = float(np.linalg.norm(avg.j_excursion)) * Jk
    gamma = getattr(spec, "gamma", None)
    if gamma is not None:
        g = float(np.linalg.norm(np.atleast_1d(gamma)))
        if hasattr(spec, "Gamma0"):  # Newton: gamma Gam M eta, |M| = 2 / a
            g *= float(np.linalg.norm(np.asarray(spec.Gamma0, float), 2)) * 2 / float(np.min(spec.a))
        exc = exc + g * np.abs(np.diff(Jk, prepend=Jk[0]))
    return e + A + exc


def _first_below(env: np.ndarray, level: float) -> Optional[int]:
    above = np.flatnonzero(env > level)
    if above.size == 0:
        return 0
    k = int(above[-1]) + 1
    return k if k < env.size else None


def tune_mes(result, scenario: Scenario, iterations: int = 20, form: Optional[str] = None, target: float = 0.1,
             penalty_fraction: float = 0.05, law: Optional[str] = None, simulate_check: bool = True,
             attempts: int = 8, refine: int = 24, search: int = 160) -> MESTuning:
    """Tune an MES for ``scenario`` from the model (see the module docstring).

    Parameters
    ----------
    result : DesignResult
        The design whose MES is tuned (a scenario ``variant`` applied).
    scenario : Scenario
        The true plant (``delta``, ``x0``) the estimator is tuned on.
    iterations : int
        The error must fall below ``target |Delta|`` within this many iterations.
    form : {"esa", "esa_gen_discrete", "filtered_es", "newton_es"}, optional
        Default: the design's discrete form, or ``"filtered_es"``.
    target : float
        Fraction of ``|Delta|``.
    penalty_fraction : float
        Largest dither penalty as a fraction of ``J_0 - J_*``.
    law : {None, "paper", "certainty_equivalence"}
        For a state-dependent uncertainty: None switches to certainty
        equivalence when ``Delta_hat`` is not identifiable under the paper's law.
    simulate_check : bool
        Run the ``attempts`` best predictions in closed loop, then (``refine``
        runs at most, until one meets the target) a seeded random search around
        the best measured, in the averaged map's parameters; then, for the
        filtered ES, ``search`` more closed-loop runs at most of a seeded random
        search in the spec's own numbers (each ``a_i`` and ``gamma_i``, ``h``,
        ``l``; frequencies kept), which the averaged map ties together.
    attempts : int
        Number of the best predictions run in closed loop (default 8).
    refine : int
        Most closed-loop runs of the random search around the best measured (default 24).
    search : int
        Most closed-loop runs of the filtered ES's search in its own numbers (default 160).

    Returns
    -------
    MESTuning
        The proposal (``spec``, a spec of the chosen ``form``, or None when
        ``feasible`` is False, with the ``reason``), the averaged map's
        ``prediction`` of the error and ``predicted_iteration``, and, with
        ``simulate_check``, what the closed loop measured (``simulated_error``,
        ``met``, ``attempts``). ``spec_text()`` writes it as model-file code.

    Raises
    ------
    DesignError
        Bad arguments, a design without an MES or parameters.
    SimulationError
        A cycle of the analysis failed.

    Examples
    --------
    >>> import casadi as ca
    >>> import esiac_sym as es
    >>> x = ca.SX.sym("x", 2)
    >>> pendulum = es.System(name="pendulum", x=x, f=ca.vertcat(x[1], -9.8 * ca.sin(x[0])),
    ...                      g=ca.vertcat(0, 1), h=x[0], domain=([-1.5, -5], [1.5, 5]))
    >>> t = ca.SX.sym("t")
    >>> res = es.design(pendulum, es.Design(
    ...     reference=es.Reference.symbolic(t, ca.sin(t)), gains=es.PoleGains([[-2, -2]]),
    ...     mes=es.DiscreteMESGen(alpha=[0.05], kappa=[0.05], omega=[9.9], t_f=4.0),
    ...     scenarios=[es.Scenario("unknown_load", delta=[2.0], iterations=5)]))
    >>> tuned = es.tune_mes(res, res.spec.scenarios[0], form="filtered_es", iterations=10,
    ...                     simulate_check=False)
    >>> tuned.feasible, type(tuned.spec).__name__, tuned.predicted_iteration
    (True, 'FilteredMES', 11)
    >>> tuned.spec_text()
    'es.FilteredMES(a=[...], gamma=[...], omega=[9.9], t_f=4.0, h=0.5, l=0.5, delta0=[0.0])'
    """
    t_start = time.perf_counter()
    if not isinstance(iterations, int) or isinstance(iterations, bool) or iterations < 1:
        raise DesignError(f"tune_mes iterations must be a positive int, got {iterations!r}")
    if not (isinstance(target, (int, float)) and 0 < target < 1):
        raise DesignError(f"tune_mes target must be a fraction of |Delta| in (0, 1), got {target!r}")
    if law not in (None, "paper", "certainty_equivalence"):
        raise DesignError(f"tune_mes law must be None, 'paper' or 'certainty_equivalence', got {law!r}")
    design = scenario_design(result, scenario)
    if design.mes is None or design.controller.n_params == 0:
        raise DesignError(f"{design.name}: the design estimates no parameters; nothing to tune")
    if form is None:
        form = design.mes.variant if design.mes.variant in FORMS else "filtered_es"
    if form not in FORMS:
        raise DesignError(f"tune_mes form must be one of {', '.join(FORMS)}, got {form!r}")
    law_note, unc, original = "", None, None
    spec_unc = design.spec.uncertainty
    if law == "certainty_equivalence" and getattr(spec_unc, "law", None) == "paper":  # asked: switch first
        unc = dataclasses.replace(spec_unc, law="certainty_equivalence")
        scenario = dataclasses.replace(scenario, variant=dict(scenario.variant or {}, uncertainty=unc))
        design = scenario_design(result, scenario)
        law_note = "certainty-equivalence law (not the paper's), as asked"
    cost = CycleCost(design, scenario)
    analysis = analyse_estimator(design, scenario, iterations=2 * iterations, cost=cost)
    if not analysis.identifiable and law is None and getattr(spec_unc, "law", None) == "paper":
        unc = dataclasses.replace(spec_unc, law="certainty_equivalence")
        scenario = dataclasses.replace(scenario, variant=dict(scenario.variant or {}, uncertainty=unc))
        law_note = ("switched to the certainty-equivalence law (StateDependent(law='certainty_equivalence'), not the "
                    "paper's law): under eq. case2 delta_hat is not identifiable (" + _unidentified(analysis) + ")")
        design = scenario_design(result, scenario)
        original = analysis
        cost = CycleCost(design, scenario)
        analysis = analyse_estimator(design, scenario, iterations=2 * iterations, cost=cost)
    base = dict(scenario=scenario.name, form=form, uncertainty=unc, law_note=law_note, analysis=analysis,
                target=float(target), iterations=iterations, original=original)
    if not analysis.identifiable:
        return MESTuning(spec=None, feasible=False, reason=_unidentified(analysis) + "; no tuning can make the "
                         "estimate converge to Delta along it", wall_s=time.perf_counter() - t_start, **base)
    p0 = analysis.first
    star = analysis.target
    delta = np.array(p0.delta)
    H = cost.derivatives(star, 0).H
    if np.min(np.linalg.eigvalsh(H)) <= 0:
        return MESTuning(spec=None, feasible=False, reason=f"the cost's Hessian at its minimizer is not positive "
                         f"definite (eigenvalues {np.linalg.eigvalsh(H).tolist()})",
                         wall_s=time.perf_counter() - t_start, **base)
    J_star = float(cost.J(star, 0))
    J0 = analysis.J0
    d0 = np.asarray(analysis.delta_hat0, float)
    e0 = d0 - star
    n = d0.size
    t_f = float(design.cost.t_f)
    omega = tuned_frequencies(n, t_f, _BANDS.get(form, _BAND))
    scale = float(np.linalg.norm(delta))
    level = target * scale
    Hd = np.diag(H)
    from ..synthesis.estimator.averaging import averaged_map

    cands = []
    s_grid = [None] if form == "esa" else list(np.geomspace(0.004, 0.3, 12))
    l_grid = (1.0,) if form in ("esa", "esa_gen_discrete") else (1.0, 0.5, 0.25)
    shapes = ("equal",) if form == "esa" else ("equal", "curvature")

    def make(mu, s, lp, shape):
        """The spec, its averaged map and its predicted envelope for one choice; None when it breaks a bound."""
        c = mu / Hd
        if s is None:
            A = np.zeros(n)
        else:
            w = np.ones(n) if shape == "equal" else 1.0 / np.sqrt(Hd)
            A = s * scale * w / np.linalg.norm(w)
        try:
            spec = _spec(form, t_f, omega, c, A, d0, H, lowpass=lp)
            avg = averaged_map(mes_mod.build_mes(spec, n))
        except (DesignError, ValueError, ZeroDivisionError, np.linalg.LinAlgError):
            return None
        if avg.step_bound(H) > STABILITY_MARGIN or avg.rate(H) >= 1:
            return None
        if avg.dither_penalty(H) > penalty_fraction * max(J0 - J_star, 0.0):
            return None
        env = _envelope(avg, H, e0, 2 * iterations, J_star, spec)
        return spec, env

    for mu in np.geomspace(1e-3, MU_MAX, 25):
        for s in s_grid:
            for lp in l_grid:
                for shape in shapes:
                    made = make(mu, s, lp, shape)
                    if made is None:
                        continue
                    spec, env = made
                    if float(np.max(env)) > 1.5 * float(np.linalg.norm(e0)) + level:
                        continue  # a predicted excursion beyond the start: the quadratic model and averaging fail
                    k = _first_below(env, level)
                    key = (k if k is not None and k <= iterations else 10 ** 6, float(np.max(env[iterations:])))
                    cands.append((key, float(mu), s, lp, shape, spec, env))
    if not cands:
        return MESTuning(spec=None, feasible=False, reason="no gain keeps the averaged map stable with the dither "
                         "penalty below its bound", wall_s=time.perf_counter() - t_start, **base)
    cands.sort(key=lambda c: c[0])
    (k_pred, _), mu, s, lp, shape, spec, env = cands[0]
    tried = []
    result_sim = None
    if simulate_check:
        # the best predictions, one per (dither scale, low-pass, dither shape) first; then a local random search
        # in closed loop around the best measured (the measurements decide among what the model allows)
        shortlist, seen = [], set()
        for cnd in cands:
            tag = (cnd[2], cnd[3], cnd[4])
            if tag not in seen:
                seen.add(tag)
                shortlist.append(cnd[1:5])
            if len(shortlist) >= attempts:
                break
        rng = np.random.default_rng(12)
        best_choice = None

        def score(met, err):
            return (not met, float(np.max(err[iterations:])) if len(err) > iterations else float("inf"))

        def run(choice):
            nonlocal result_sim, best_choice
            made = make(*choice)
            if made is None:
                return
            spec_c, env_c = made
            met, err, Js = _check(design, scenario, spec_c, iterations, J_star, J0, level)
            mu_c, s_c, lp_c, sh_c = choice
            tried.append(f"mu = {mu_c:.3g}, dither {0.0 if s_c is None else s_c:.3g} |Delta| ({sh_c}), "
                         f"l = {lp_c:g}: {'meets' if met else 'misses'} the target (max error from iteration "
                         f"{iterations} on: {score(met, err)[1]:.3g})")
            if result_sim is None or score(met, err) < score(result_sim[0], result_sim[1]):
                result_sim = (met, err, Js, spec_c, env_c)
                best_choice = choice

        for choice in shortlist:
            run(choice)
        for _ in range(refine):
            if result_sim is not None and result_sim[0]:
                break
            mu_c, s_c, lp_c, sh_c = best_choice
            mu_n = min(MU_MAX, mu_c * 10 ** rng.uniform(-0.4, 0.4))
            s_n = None if s_c is None else min(0.3, s_c * 10 ** rng.uniform(-0.4, 0.4))
            lp_n = lp_c if len(l_grid) == 1 else float(rng.choice(l_grid + (0.1,)))
            run((mu_n, s_n, lp_n, str(rng.choice(shapes))))
        if form == "filtered_es" and result_sim is not None and not result_sim[0]:
            def envelope(spec_c):  # the averaged map's prediction for a spec outside the grid
                try:
                    return _envelope(averaged_map(mes_mod.build_mes(spec_c, n)), H, e0, 2 * iterations, J_star,
                                     spec_c)
                except (DesignError, ValueError, np.linalg.LinAlgError):
                    return None

            found = _spec_search(design, scenario, result_sim, iterations, J_star, J0, level, search,
                                 np.random.default_rng(13), score, tried, envelope)
            if found is not None:
                result_sim = found
        met, err, Js, spec, env = result_sim
    k_pred = _first_below(env, level)
    reason = ""
    if k_pred is None or k_pred > iterations:
        when = "never" if k_pred is None else f"at iteration {k_pred}"
        reason = f"the averaged map predicts the target is reached {when} within {2 * iterations}: {_limit(form)}"
    if not analysis.minimum_at_delta and analysis.minimum_at_delta is not None:
        reason = (reason + "; " if reason else "") + "J is not smallest at Delta: the estimate goes to the minimizer"
    return MESTuning(spec=spec, feasible=True, reason=reason, prediction=tuple(float(v) for v in env),
                     predicted_iteration=k_pred,
                     simulated_error=() if result_sim is None else tuple(float(v) for v in err),
                     simulated_J=() if result_sim is None else tuple(float(v) for v in Js), J_star=J_star,
                     met=None if result_sim is None else bool(met), attempts=tuple(tried),
                     wall_s=time.perf_counter() - t_start, **base)


def _spec_search(design, scenario, best, N: int, J_star: float, J0: float, level: float, budget: int, rng, score,
                 tried: list, envelope):
    """Seeded random search in the filtered ES's own numbers around the best measured spec (see :func:`tune_mes`).

    The first half of the trials search wide around the best so far (every ``a_i`` times ``10^U(-1, 1)``, every
    ``gamma_i`` times ``10^U(-1.5, 1.5)``, ``h`` from ``U(0.2, 1.6)``, ``l`` from ``{1, 0.5, 0.25, 0.1}``), the
    second half near it (``10^U(-0.3, 0.3)``, ``10^U(-0.5, 0.5)``, ``h + U(-0.3, 0.3)`` kept in ``[0.1, 1.9]``, a
    new ``l`` half of the time); each is run in closed loop like the other checks. Returns the new best
    ``(met, err, J, spec, env)`` or None.
    """
    met, err, Js, spec, env = best
    found = None
    for trial in range(budget):
        if met:
            break
        wide = trial < budget // 2  # first far from the best (another basin), then near it
        a = [_sig(v * 10 ** rng.uniform(*((-1.0, 1.0) if wide else (-0.3, 0.3)))) for v in spec.a]
        g = [_sig(v * 10 ** rng.uniform(*((-1.5, 1.5) if wide else (-0.5, 0.5)))) for v in spec.gamma]
        h = _sig(float(rng.uniform(0.2, 1.6) if wide else np.clip(spec.h + rng.uniform(-0.3, 0.3), 0.1, 1.9)))
        lp = float(rng.choice((1.0, 0.5, 0.25, 0.1))) if wide or rng.uniform() < 0.5 else spec.l
        try:
            cand = dataclasses.replace(spec, a=a, gamma=g, h=h, l=lp)
        except DesignError:
            continue
        m2, e2, J2 = _check(design, scenario, cand, N, J_star, J0, level)
        tried.append(f"filtered ES a = {a}, gamma = {g}, h = {h:g}, l = {lp:g}: {'meets' if m2 else 'misses'} the "
                     f"target (max error from iteration {N} on: {score(m2, e2)[1]:.3g})")
        if score(m2, e2) < score(met, err):
            env_c = envelope(cand)
            if env_c is None:
                continue
            met, err, Js, spec, env = m2, e2, J2, cand, env_c
            found = (met, err, Js, spec, env)
    return found


def _worse(old_err, new_err, N) -> bool:
    return float(np.max(new_err[N:])) < float(np.max(old_err[N:]))


def _limit(form: str) -> str:
    if form in ("esa", "esa_gen_discrete"):
        return ("this form has no filter on J: its update is proportional to J itself, so the estimate makes an "
                "excursion proportional to J each cycle (j_excursion of the averaged map); a faster gain makes it "
                "larger, a larger dither costs J")
    return "the dither needed to measure the gradient and the stability margin bound the rate"


def _unidentified(an: EstimatorAnalysis) -> str:
    dirs = [v for p in an.points for v in p.unidentifiable]
    return "direction " + ", ".join("(" + ", ".join(f"{x:.3g}" for x in v) + ")" for v in dirs[:2]) + \
        " of delta_hat does not change u"


def _check(design, scenario: Scenario, spec, N: int, J_star: float, J0: float, level: float):
    """Run ``spec`` in closed loop for ``2 N`` iterations: ``(met, |delta_hat_k - Delta_k|, J_k)``."""
    sc = dataclasses.replace(scenario, variant=None, iterations=2 * N, name=scenario.name + "_tuned")
    d = dataclasses.replace(design.spec, scenarios=(), mes=spec)
    tuned = run_design(design.system, d, reuse=design)
    sim_log = logging.getLogger("esiac_sym.verify.simulate")
    log_level = sim_log.level
    sim_log.setLevel(logging.ERROR)  # a trial that diverges is a result here, not a warning for the user
    try:
        sim = simulate(tuned, sc, progress=False)
    finally:
        sim_log.setLevel(log_level)
    if sim.iterations == 0:
        return False, np.array([np.inf]), np.array([np.inf])
    true = np.array([cycle_mean_delta(sim.closed_loop, sim.tau, k, sc.time) for k in range(sim.iterations)])
    err = np.linalg.norm(sim.delta_hat - true, axis=1)
    J = sim.J
    if sim.iterations < 2 * N:  # a fault: the missing iterations count as infinitely wrong
        err = np.concatenate([err, np.full(2 * N - sim.iterations, np.inf)])
        J = np.concatenate([J, np.full(2 * N - sim.iterations, np.inf)])
    ok = sim.fault is None and sim.iterations == 2 * N and float(np.max(err[N:])) <= level and \
        J[N] - J_star <= (J0 - J_star) / 10
    return bool(ok), err, J
