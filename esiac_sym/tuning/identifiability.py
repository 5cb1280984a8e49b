"""Estimator analysis, step 2: is ``Delta`` identifiable from ``J``, and is ``J`` smallest there?

The paper's MES lemmas assume that the cycle cost ``J(Delta_hat)`` has a
local minimum at the true ``Delta`` (the "cost assumption"): the estimator
climbs down ``J``, so it converges to the minimizer of ``J``, wherever that is.
:func:`analyse_estimator` checks the assumption on a scenario, at the true
parameters of a few cycles (for a time-varying ``Delta(t)``: the first, the
middle and the last cycle of the run, so along its range):

* the Hessian of ``J`` at ``Delta`` (:mod:`esiac_sym.tuning.landscape`), its
  eigenvalues and eigenvectors;
* the input sensitivity Gram matrix ``int (du/dDelta_hat)' (du/dDelta_hat)
  dtau`` along the cycle run with ``Delta`` (AD of the law, exact also for
  the ``sign`` law): a direction with zero or relatively tiny eigenvalue
  (``<= 1e-6`` of the largest) is **not identifiable** -- moving the estimate
  along it changes neither ``u`` nor, to first order, the trajectory and
  ``J``;
* a local minimization of ``J`` over ``Delta_hat`` started at ``Delta``
  within the box ``Delta +- 2 |Delta|`` (SciPy L-BFGS-B with the AD gradient
  for a smooth law, Nelder-Mead on the cycle cost for the exact ``sign``),
  and the distance of its minimizer from ``Delta``: more than ``5 %`` of
  ``|Delta|`` (``MINIMUM_TOLERANCE``) says the minimum is **not** at
  ``Delta``; a minimizer on the edge of the box says ``J`` keeps falling
  that way;
* the averaged map of the design's MES (:mod:`esiac_sym.synthesis.estimator.averaging`)
  on that Hessian: the predicted error per iteration, its rate, the
  stability measure and the dither's cost penalty, from the initial
  estimate.

The findings are sentences with numbers, for the summary and the report.

**Written to the digits the computation fixes.** Another CPU, BLAS or step
sequence of the integrator moves what this analysis computes by far more than
the last bit: the cost ``J`` of a cycle by up to its integration accuracy, and
what is derived from the cost by as much again divided by the scales involved.
Each number is therefore written to an absolute accuracy (``accuracy`` in the
record) and no further (:func:`esiac_sym.numbers.round_to`): ``J`` to
:data:`ANALYSIS_RTOL` ``J_0`` (``J_0`` the cost at the initial estimate, the
cost scale), its gradient to that over ``s = max(|Delta|, 1e-3)``, its Hessian
and the Hessian's eigenvalues to that over ``s^2`` (central differences: the
cost's noise :data:`FD_NOISE_RTOL` over the step, if larger), the Gram matrix
and its eigenvalues to :data:`ANALYSIS_RTOL` of its largest eigenvalue. An
eigenvector is fixed to the matrix's accuracy over its eigenvalue's gap to the
others (Davis-Kahan), so it is written to that, with its largest entry
positive; an eigenvalue within :data:`EIGENVECTOR_GAP` accuracies of another
has no eigenvector of its own (only the cluster's subspace is fixed) and is
written as ``null``. The minimizer is fixed to the gradient's accuracy over the
smallest curvature (to :data:`FLAT_MINIMIZER` ``|Delta|`` where ``J`` is flat
within its accuracy: the cost does not fix it there), and to Nelder-Mead's
``xatol``; its distance from ``Delta`` to the same. The numbers of the findings are these written ones.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Any, Optional, Sequence, Tuple

import numpy as np

from ..numbers import fmt, fmt_vector, decade, round_sig, round_to
from ..errors import EsiacError
from ..verify.scenario import Scenario
from .landscape import CostDerivatives, CycleCost

__all__ = ["PointAnalysis", "EstimatorAnalysis", "Accuracy", "analyse_estimator", "IDENTIFIABILITY_RTOL",
           "MINIMUM_TOLERANCE", "ANALYSIS_DIGITS", "ANALYSIS_RTOL", "FD_NOISE_RTOL", "EIGENVECTOR_GAP",
           "FLAT_MINIMIZER"]

_log = logging.getLogger(__name__)

#: Significant digits of the analysis in the records: the local minimization's path (Nelder-Mead on a
#: chattering cost) and central differences amplify last-bit differences of J, so fewer than the 6 of
#: the other diagnostics.
ANALYSIS_DIGITS = 4
#: Accuracy of what the analysis writes, relative to its scale (J_0 for J; see the module docstring). Ten
#: thousand times the sensitivity integration's tolerance (1e-10): another machine's rounding, BLAS or integrator
#: step sequence stays below it.
ANALYSIS_RTOL = 1e-6
#: Noise of the cycle cost under the exact sign (chattering, relative to J): the accuracy of central differences.
FD_NOISE_RTOL = 1e-6
#: Where J is flat within its accuracy, the minimizer is written to this fraction of |Delta|.
FLAT_MINIMIZER = 1e-2
#: An eigenvalue within this many accuracies of another has no eigenvector of its own (written as null).
EIGENVECTOR_GAP = 10.0
#: A Gram eigenvalue at or below this fraction of the largest: the direction is not identifiable.
IDENTIFIABILITY_RTOL = 1e-6
#: The minimizer farther than this fraction of |Delta| from Delta: the minimum is not at Delta.
MINIMUM_TOLERANCE = 0.05
#: |J| at or below this fraction of J_0 is zero within the integration's accuracy (the set-valued integrator of the
#: exact sign: J of a sliding cycle from z(0) = 0 is 0, computed to about 1e-9 J_0).
J_FLOOR = 1e-8
#: Every Hessian eigenvalue below this fraction of J_0 / |Delta|^2: J is flat at Delta (no strict minimum there).
FLAT_RTOL = 1e-6
#: The local minimization searches the box Delta +- SEARCH_RADIUS |Delta| (a minimizer on its edge: J keeps falling).
SEARCH_RADIUS = 2.0


def _fmt(v, d: int = 3) -> str:  # the findings' numbers: 3 digits
    return fmt(v, d)


def _vec(v, d: int = 3) -> str:
    return fmt_vector(v, d)


def _oriented(vecs: np.ndarray) -> np.ndarray:
    """Eigenvectors with a deterministic sign: the largest-magnitude entry positive."""
    out = vecs.copy()
    for j in range(out.shape[1]):
        i = int(np.argmax(np.abs(out[:, j]) + 1e-12 * np.arange(out.shape[0])[::-1]))
        if out[i, j] < 0:
            out[:, j] = -out[:, j]
    return out


@dataclass(frozen=True)
class Accuracy:
    """The absolute accuracies to which one point's numbers are written (see the module docstring)."""

    J: float
    gradient: float
    hessian: float
    gram: float
    minimizer: float

    def to_dict(self) -> dict:
        return {k: decade(v) for k, v in self.__dict__.items()}


def _written_vectors(values, vecs: np.ndarray, quantum: float) -> list:
    """The eigenvectors (columns of ``vecs``) as written: each to ``quantum`` over its gap, largest entry positive;
    ``None`` for an eigenvalue within :data:`EIGENVECTOR_GAP` accuracies of another (no eigenvector of its own)."""
    out = []
    values = np.asarray(values, dtype=float)
    for j in range(values.size):
        others = np.delete(values, j)
        gap = float(np.min(np.abs(others - values[j]))) if others.size else math.inf
        if gap <= EIGENVECTOR_GAP * quantum:
            out.append(None)
            continue
        v = round_to(vecs[:, j].tolist(), max(quantum / gap, 1e-4), ANALYSIS_DIGITS)
        i = int(np.argmax(np.abs(v)))  # the first of equal magnitudes
        out.append([-x + 0.0 for x in v] if v[i] < 0 else v)
    return out


@dataclass(frozen=True)
class PointAnalysis:
    """The cost assumption at the true parameters of one cycle."""

    cycle: int
    delta: Tuple[float, ...]
    derivatives: CostDerivatives
    eigenvalues: Tuple[float, ...]
    eigenvectors: Tuple[Tuple[float, ...], ...]  # columns
    gram_eigenvalues: Tuple[float, ...]
    gram_eigenvectors: Tuple[Tuple[float, ...], ...]
    unidentifiable: Tuple[Tuple[float, ...], ...]  # unit directions
    minimizer: Optional[Tuple[float, ...]]
    J_min: Optional[float]
    distance: Optional[float]
    minimum_at_delta: Optional[bool]
    minimizer_method: str
    accuracy: Optional[Accuracy] = None

    def written(self) -> dict:
        """The numbers as the record writes them: each to its accuracy (see the module docstring)."""
        d, a = self.derivatives, self.accuracy
        if a is None:
            a = Accuracy(*(math.nan,) * 5)
        H = np.array(self.eigenvectors, dtype=float)
        G = np.array(self.gram_eigenvectors, dtype=float)
        gvals = round_to(list(self.gram_eigenvalues), a.gram, ANALYSIS_DIGITS)
        Jw = round_to(d.J, a.J, ANALYSIS_DIGITS)
        evw = round_to(list(self.eigenvalues), a.hessian, ANALYSIS_DIGITS)
        # J flat within its accuracy around Delta: where the minimization stopped is not fixed by J (not written)
        flat = Jw == 0 and all(abs(v) <= decade(a.hessian) for v in evw)
        xm = None if self.minimizer is None or flat else round_to(list(self.minimizer), a.minimizer, ANALYSIS_DIGITS)
        return {
            "cycle": self.cycle, "delta": round_sig(list(self.delta), ANALYSIS_DIGITS),
            "J": Jw, "gradient": round_to(list(d.gradient), a.gradient, ANALYSIS_DIGITS),
            "hessian": round_to([list(r) for r in d.hessian], a.hessian, ANALYSIS_DIGITS),
            "derivatives_method": d.method,
            "hessian_eigenvalues": evw,
            "hessian_eigenvectors": _written_vectors(self.eigenvalues, H, a.hessian),
            "gram_eigenvalues": gvals,
            "gram_eigenvectors": _written_vectors(self.gram_eigenvalues, G, a.gram),
            "unidentifiable_directions": [v for v, g in zip(_written_vectors(self.gram_eigenvalues, G, a.gram), gvals)
                                          if g <= IDENTIFIABILITY_RTOL * max(max(gvals), 1e-300)],
            "minimizer": xm,
            "J_min": None if self.J_min is None else round_to(self.J_min, a.J, ANALYSIS_DIGITS),
            "minimizer_distance": None if self.distance is None or xm is None else
            round_to(self.distance, a.minimizer, ANALYSIS_DIGITS),
            "minimizer_fixed_by_J": None if self.minimizer is None else not flat,
            "minimum_at_delta": self.minimum_at_delta, "minimizer_method": self.minimizer_method,
        }

    def to_dict(self) -> dict:
        out = self.written()
        out["eigenvectors_layout"] = ("one unit vector per eigenvalue, in their order; null: the eigenvalue is within "
                                      f"{EIGENVECTOR_GAP:g} accuracies of another, only their subspace is fixed")
        out["accuracy"] = None if self.accuracy is None else self.accuracy.to_dict()
        return out


@dataclass(frozen=True)
class EstimatorAnalysis:
    """What the model says about the scenario's estimator (see the module docstring)."""

    scenario: str
    n_params: int
    smooth: bool
    points: Tuple[PointAnalysis, ...]
    delta_hat0: Tuple[float, ...]
    J0: float
    averaged: Any = field(default=None, repr=False)
    prediction: Optional[Tuple[float, ...]] = None
    predicted_halving: Optional[float] = None
    rate: Optional[float] = None
    step_bound: Optional[float] = None
    dither_penalty: Optional[float] = None
    drift_per_cycle: float = 0.0
    findings: Tuple[str, ...] = ()
    evaluations: int = 0

    @property
    def first(self) -> PointAnalysis:
        return self.points[0]

    @property
    def target(self) -> np.ndarray:
        """Where the estimator goes: the minimizer of ``J`` at cycle 0 (or ``Delta`` when none was found)."""
        p = self.first
        return np.array(p.minimizer if p.minimizer is not None else p.delta)

    @property
    def identifiable(self) -> bool:
        return all(not p.unidentifiable for p in self.points)

    @property
    def minimum_at_delta(self) -> Optional[bool]:
        vals = [p.minimum_at_delta for p in self.points if p.minimum_at_delta is not None]
        return None if not vals else all(vals)

    def to_dict(self) -> dict:
        return round_sig({
            "scenario": self.scenario, "n_params": self.n_params, "smooth_law": self.smooth,
            "points": [p.to_dict() for p in self.points],
            "delta_hat0": round_sig(list(self.delta_hat0)), "J0": round_sig(self.J0),
            "identifiable": self.identifiable, "minimum_at_delta": self.minimum_at_delta,
            "averaged": None if self.averaged is None else self.averaged.to_dict(),
            "prediction": None if self.prediction is None else round_sig(list(self.prediction)),
            "predicted_halving_iteration": round_sig(self.predicted_halving),
            "rate": round_sig(self.rate), "step_bound": round_sig(self.step_bound),
            "dither_penalty": round_sig(self.dither_penalty),
            "drift_per_cycle": round_sig(self.drift_per_cycle),
            "findings": list(self.findings),
        }, ANALYSIS_DIGITS)


def _minimize(cost: CycleCost, start: np.ndarray, k: int, scale: float):
    """Local minimizer of ``J(., k)`` from ``start``: ``(x, J, method)`` or ``(None, None, why)``."""
    from scipy.optimize import minimize  # only this analysis needs SciPy's optimizers

    n = start.size
    if cost.smooth:
        def fun(d):
            return cost.value_and_gradient(d, k)

        box = [(v - SEARCH_RADIUS * scale, v + SEARCH_RADIUS * scale) for v in start]
        try:
            r = minimize(fun, start, jac=True, method="L-BFGS-B", bounds=box,
                         options={"gtol": 1e-12, "ftol": 1e-15, "maxiter": 200})
        except (RuntimeError, EsiacError) as exc:
            return None, None, f"L-BFGS-B failed: {exc}"
        _log.info("L-BFGS-B: %d iterations", r.nit)  # the count is a last-bit matter: logged, not written
        return r.x, float(r.fun), "L-BFGS-B with the AD gradient"
    simplex = np.vstack([start] + [start + 0.1 * scale * e for e in np.eye(n)])

    def J(d):
        if np.max(np.abs(d - start)) > SEARCH_RADIUS * scale:
            return np.inf  # the search region
        try:
            return cost.J(d, k)
        except EsiacError:
            return np.inf

    r = minimize(J, start, method="Nelder-Mead",
                 options={"initial_simplex": simplex, "xatol": 1e-3 * scale, "fatol": 0.0, "maxfev": 60 * n})
    _log.info("Nelder-Mead: %d cycles", r.nfev)
    return r.x, float(r.fun), f"Nelder-Mead on the cycle cost (xatol {1e-3 * scale:.3g})"


def _accuracy(der, J_scale: float, scale: float, gram_top: float, H: np.ndarray, smooth: bool) -> Accuracy:
    """The accuracies of one point's numbers (see the module docstring)."""
    qJ = ANALYSIS_RTOL * max(abs(J_scale), abs(der.J), 1e-300)
    qg, qH = qJ / scale, qJ / scale ** 2
    if der.step is not None:  # central differences: the cost's noise over the step
        noise = FD_NOISE_RTOL * max(abs(J_scale), abs(der.J))
        qg, qH = max(qg, noise / der.step), max(qH, 4 * noise / der.step ** 2)
    lam = float(np.min(np.linalg.eigvalsh(H))) if H.size else 0.0
    # the minimizer: where the gradient is zero within its accuracy; where J is flat within its accuracy the
    # cost does not fix it, and it is written to FLAT_MINIMIZER |Delta| (where the minimization stopped)
    qx = qg / lam if lam > EIGENVECTOR_GAP * qH else FLAT_MINIMIZER * scale
    if not smooth:
        qx = max(qx, 1e-3 * scale)  # Nelder-Mead's xatol
    return Accuracy(J=qJ, gradient=qg, hessian=qH, gram=ANALYSIS_RTOL * max(gram_top, 1e-300),
                    minimizer=min(qx, FLAT_MINIMIZER * scale))


def _point(cost: CycleCost, k: int, minimize: bool, J_scale: float) -> PointAnalysis:
    delta = cost.true_delta(k)
    der = cost.derivatives(delta, k)
    H = der.H
    ev, V = np.linalg.eigh(H)
    V = _oriented(V)
    G = cost.input_gram(delta, k)
    gev, GV = np.linalg.eigh(0.5 * (G + G.T))
    GV = _oriented(GV)
    top = max(float(np.max(np.abs(gev))), 1e-300)
    gev = np.where(np.abs(gev) <= 1e-12 * top, 0.0, gev)  # round-off (its digits differ from CPU to CPU)
    un = tuple(tuple(float(x) for x in GV[:, j]) for j in range(gev.size) if gev[j] <= IDENTIFIABILITY_RTOL * top)
    scale = max(float(np.linalg.norm(delta)), 1e-3)
    acc = _accuracy(der, J_scale, scale, top, H, cost.smooth)
    xm = Jm = dist = at = None
    how = "not run"
    if minimize:
        xm, Jm, how = _minimize(cost, delta, k, scale)
        if xm is not None:
            dist = float(np.linalg.norm(xm - delta))
            at = bool(dist <= MINIMUM_TOLERANCE * scale)
            xm = tuple(float(v) for v in xm)
    return PointAnalysis(cycle=k, delta=tuple(float(v) for v in delta), derivatives=der,
                         eigenvalues=tuple(float(v) for v in ev), eigenvectors=tuple(map(tuple, V)),
                         gram_eigenvalues=tuple(float(v) for v in gev), gram_eigenvectors=tuple(map(tuple, GV)),
                         unidentifiable=un, minimizer=xm, J_min=Jm, distance=dist, minimum_at_delta=at,
                         minimizer_method=how, accuracy=acc)


def _averaged(result):
    mes = result.mes
    if mes is None:
        return None
    from ..synthesis.estimator.averaging import averaged_map

    return averaged_map(mes)


def analyse_estimator(result, scenario: Scenario, cycles: Optional[Sequence[int]] = None, minimize: bool = True,
                      iterations: Optional[int] = None, cost: Optional[CycleCost] = None) -> EstimatorAnalysis:
    """Check the cost assumption and predict the estimator on ``scenario`` (see the module docstring).

    Parameters
    ----------
    result : DesignResult
        The design the scenario runs (a scenario ``variant`` applied).
    scenario : Scenario
        The true plant (``delta``, ``x0``) the estimator runs on.
    cycles : sequence of int, optional
        Cycles at which to analyse; default 0 for a constant ``Delta``, and
        0, the middle and the last cycle for a time-varying one.
    minimize : bool
        Run the local minimization.
    iterations : int, optional
        Length of the prediction (default the scenario's).
    cost : CycleCost, optional
        The cost of a cycle of this design and scenario
        (:class:`esiac_sym.tuning.landscape.CycleCost`) to reuse, its
        integrator and counted evaluations included; default: a new one.

    Returns
    -------
    EstimatorAnalysis
        Per analysed cycle the derivatives of ``J`` at the true parameters, the
        identifiability and the local minimizer; the averaged map's prediction
        of the estimate error (``prediction``, ``rate``, ``predicted_halving``),
        and the ``findings`` as sentences.

    Raises
    ------
    SimulationError
        A cycle at the true parameters failed.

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
    >>> an = es.analyse_estimator(res, res.spec.scenarios[0], iterations=5)
    >>> an.identifiable, an.minimum_at_delta, an.delta_hat0
    (True, True, (0.0,))
    >>> print(an.findings[1])
    identifiable: input sensitivity Gram eigenvalues (4) (smallest / largest = 1)
    """
    cost = cost if cost is not None else CycleCost(result, scenario)
    N = scenario.iterations if iterations is None else int(iterations)
    if cycles is None:
        cycles = (0, N // 2, N - 1) if callable(scenario.delta) and N > 2 else (0,)
    # the estimate of cycle 0 (for a continuous MES its output at t = 0, which is initial_delta_hat)
    d0 = np.asarray(result.mes.initial_delta_hat if result.mes is not None else np.zeros(cost.n_params), float)
    J0 = cost.J(d0, 0)
    points = tuple(_point(cost, int(k), minimize, J0) for k in dict.fromkeys(cycles))
    deltas = np.array([cost.true_delta(k) for k in range(0, N, max(1, N // 50))] + [cost.true_delta(N - 1)])
    drift = float(np.max(np.linalg.norm(np.diff(deltas, axis=0), axis=1)) / max(1, N // 50)) if len(deltas) > 1 else 0.0
    avg = _averaged(result)
    first = points[0]
    wf = first.written()
    target = np.array(wf["minimizer"] if wf["minimizer"] is not None else first.delta, dtype=float)
    # the prediction from the Hessian as written (to its accuracy): the same numbers on every machine
    H = np.array(wf["hessian"], dtype=float)
    pred = halving = rate = bound = pen = None
    if avg is not None:
        e0 = d0 - target
        try:  # all or nothing
            pred, halving, rate, bound, pen = (tuple(float(v) for v in avg.predict(H, e0, N)),
                                               avg.halving_iteration(H, e0), float(avg.rate(H)),
                                               float(avg.step_bound(H)), float(avg.dither_penalty(H)))
        except (ValueError, np.linalg.LinAlgError) as exc:
            _log.info("averaged map: %s", exc)
    an = EstimatorAnalysis(scenario=scenario.name, n_params=cost.n_params, smooth=cost.smooth, points=points,
                           delta_hat0=tuple(float(v) for v in d0), J0=float(J0), averaged=avg, prediction=pred,
                           predicted_halving=halving, rate=rate, step_bound=bound, dither_penalty=pen,
                           drift_per_cycle=drift, evaluations=cost.evaluations)
    return _with_findings(an, result)


def flat_at_delta(an: EstimatorAnalysis, p: PointAnalysis) -> bool:
    """J and its curvature at Delta vanish (within the analysis' accuracy): no strict local minimum there."""
    scale = max(float(np.linalg.norm(p.delta)), 1e-3)
    J0 = abs(an.J0)
    w = p.written()
    return J0 > 0 and abs(w["J"]) <= J_FLOOR * J0 and \
        max(abs(v) for v in w["hessian_eigenvalues"]) * scale ** 2 <= FLAT_RTOL * J0


def _with_findings(an: EstimatorAnalysis, result) -> EstimatorAnalysis:
    import dataclasses

    out = []
    p = an.first
    w = p.written()
    floor = J_FLOOR * abs(an.J0)

    def fJ(v, acc):
        return _fmt(v) + (f" (below the analysis' accuracy, {_fmt(decade(acc))})" if abs(v) <= floor else "")

    def away(wq, acc) -> str:
        d = wq["minimizer_distance"]
        return (f"coincides with Delta {_vec(wq['delta'])} to the analysis' accuracy ({_fmt(decade(acc))})" if d == 0
                else f"is {_fmt(d)} from Delta {_vec(wq['delta'])}")

    qJ = p.accuracy.J if p.accuracy is not None else floor
    out.append(f"J at the true Delta {_vec(w['delta'])} (cycle {p.cycle}): {fJ(w['J'], qJ)}; gradient "
               f"{_vec(w['gradient'])}; Hessian eigenvalues {_vec(w['hessian_eigenvalues'])} "
               f"({p.derivatives.method})")
    if flat_at_delta(an, p):
        out.append(f"J is flat at the true Delta, so the cost assumption fails: J and every curvature vanish there "
                   f"(|Hessian eigenvalue| |Delta|^2 <= {FLAT_RTOL:g} J_0), J has no strict local minimum at Delta "
                   "and cannot lead the estimate to it")
    gev = w["gram_eigenvalues"]
    if w["unidentifiable_directions"] or p.unidentifiable:
        dirs = "; ".join("(a subspace of several)" if v is None else _vec(v) for v in w["unidentifiable_directions"])
        out.append(f"not identifiable: moving delta_hat along {dirs} does not change u (input sensitivity "
                   f"Gram eigenvalues {', '.join(_fmt(v) for v in gev)}: the smallest <= {IDENTIFIABILITY_RTOL:g} of "
                   "the largest), so J cannot tell the estimates along it apart")
    else:
        out.append(f"identifiable: input sensitivity Gram eigenvalues {_vec(gev)} (smallest / largest = "
                   f"{_fmt(min(gev) / max(max(gev), 1e-300))})")
    for q in an.points:
        if q.minimizer is None:
            continue
        wq = q.written()
        qJ = q.accuracy.J if q.accuracy is not None else floor
        where = f"cycle {q.cycle}: " if len(an.points) > 1 else ""
        if q.minimum_at_delta and wq["minimizer"] is not None:
            out.append(f"{where}J has a local minimum at the true Delta: the minimizer {_vec(wq['minimizer'])} "
                       f"{away(wq, q.accuracy.minimizer if q.accuracy else 0.0)} (J_min {fJ(wq['J_min'], qJ)}; "
                       f"{q.minimizer_method})")
        else:
            scale = max(float(np.linalg.norm(q.delta)), 1e-3)
            edge = np.max(np.abs(np.array(q.minimizer) - np.array(q.delta))) >= (SEARCH_RADIUS - 1e-3) * scale
            if wq["minimizer"] is None or flat_at_delta(an, q) and abs(wq["J_min"]) <= floor:
                out.append(f"{where}a local minimization from the true Delta {_vec(wq['delta'])} moves away from it "
                           f"where J is as small (J_min {fJ(wq['J_min'], qJ)}; {q.minimizer_method}; where it stops "
                           "is not fixed by J): J is flat around Delta, so its minimum does not single Delta out")
                continue
            out.append(f"{where}the cost assumption fails: J is not smallest at the true Delta {_vec(wq['delta'])} "
                       f"(J = {fJ(wq['J'], qJ)}); a local minimization from it ends at {_vec(wq['minimizer'])}, "
                       f"{_fmt(wq['minimizer_distance'])} away (J_min {fJ(wq['J_min'], qJ)}; {q.minimizer_method})"
                       + (f", on the edge of the searched box Delta +- {SEARCH_RADIUS:g} |Delta|: J keeps falling "
                          "that way" if edge else ""))
    if an.averaged is not None and an.prediction is not None and an.rate is not None:
        name = an.averaged.variant
        e = an.prediction
        txt = (f"averaged {name}: from |e_0| = {_fmt(e[0])} the predicted error is {_fmt(e[-1])} after "
               f"{len(e) - 1} iterations (rate {_fmt(an.rate, 4)} per iteration")
        txt += f", halves at iteration {_fmt(an.predicted_halving)})" if an.predicted_halving is not None else \
            ", does not halve)"
        out.append(txt + f"; stability measure {_fmt(an.step_bound)} (< 2 needed); dither penalty "
                   f"{_fmt(an.dither_penalty)} (J_0 = {_fmt(an.J0)})")
    if an.drift_per_cycle > 0:
        out.append(f"Delta(t) drifts by up to {_fmt(an.drift_per_cycle)} per cycle")
    return dataclasses.replace(an, findings=tuple(out))
