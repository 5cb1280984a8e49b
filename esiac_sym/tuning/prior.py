"""Estimator tuning over a prior: one MES for every plant a parameter range allows (beyond the paper).

A robot user does not know the payload's mass; an estimator tuned at the true value (:func:`tune_mes` on one
scenario) can miss at every other. :func:`tune_over_prior` tunes the filtered ES of a design whose
uncertainty is :class:`~esiac_sym.PhysicalParameters` against **plants drawn from the model's prior**
(``es.Parameters(prior=...)``), never at a scenario's true value:

1. **plants**: ``plants`` parameter vectors in the prior box, the midpoints of ``plants`` equal strata of
   each range, paired by a seeded permutation per parameter (a Latin hypercube; for one parameter the
   midpoints themselves, e.g. 0.5, 1.5, 2.5, 3.5 and 4.5 kg for five plants of a 0-5 kg prior). Each runs
   the design model at those values (:meth:`~esiac_sym.model.parameters.Parameters.plant`), the family
   the scenario's true plant belongs to (a MuJoCo plant's CasADi twin is the model at its payload mass);
2. **scales, measured**: per plant a one-cycle run at the estimator's start and one at the plant's own
   values give ``J_0`` and ``J_*`` and the curvature ``c = (J_0 - J_*) / |e_0|^2`` along the start's error
   (the cost is quadratic in a certainty-equivalence error); the gradient step's gain is set from the
   largest ``c`` (the fastest plant), the Polyak step needs none;
3. **candidates**: the filtered ES at the design's frequencies, within the prior's box and from the
   design's start, with a decaying dither (``decay``, ``decay_floor`` 0.1) of amplitude ``s`` times the
   prior's width; first the Newton step with the model's curvature (``FilteredMES(curvature=...)``, the
   table of ``d^2 J / d Delta_i^2`` measured at the plants by central differences of 5 % of the width), at
   averaged rate ``gamma`` per iteration on every plant; then the gradient step at averaged rate ``mu`` per
   iteration on the fastest plant, and the normalized (Polyak) step ``gamma`` with its ``eps`` a multiple
   of the gradient a dither's distance from the minimum makes; low-pass ``l``;
4. **score, closed loop**: per plant, the estimate's centre (the dither removed: the filtered ES's ``th``)
   against the tolerance ``max(target |theta|, floor (hi - lo))`` and ``J - J_*`` against ``(J_0 - J_*) /
   10`` (or, for a plant the start is already within the tolerance of, against what the tolerance costs,
   ``c tol^2``), both their worst from iteration ``iterations`` on, in a run of ``horizon`` cycles; a
   candidate's score is the ``quantile`` of its plants' (1: the worst case); ``<= 1`` meets the targets.
   Each plant runs from the
   design's start and from starts moved by fractions of the prior's width (``robust``), its score the worst
   of them. Plants are tried hardest first, a candidate stops at the first plant that makes it worse than
   the best so far, and the search at the first candidate that meets the targets with a margin (score at
   most ``stop_at``).

Nothing in the design changes: the proposal is a labelled alternative (as :class:`MESTuning`).
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
import math
import time
from dataclasses import dataclass
from typing import Any, Optional, Tuple

import numpy as np

from ..errors import DesignError
from ..numbers import DIAGNOSTIC_DIGITS, fmt, round_sig
from ..synthesis.estimator import mes as mes_mod
from ..synthesis.estimator.averaging import washout_gain
from ..synthesis.pipeline import design as run_design
from ..verify.closed_loop import scenario_design
from ..verify.scenario import Scenario
from ..verify.simulate import simulate
from .tune import spec_code, spec_record

__all__ = ["PriorTuning", "tune_over_prior", "prior_plants"]

_log = logging.getLogger(__name__)

#: The search's grid: dither amplitudes (fractions of the prior's width), per-cycle decays, low-pass constants,
#: the gradient step's averaged rates on the fastest plant, the Polyak step's gains and its eps (in gradients a
#: dither's distance from the minimum makes).
AMPLITUDES = (0.08, 0.04)
DECAYS = (0.9, 0.85)
LOWPASS = (0.5, 0.25)
RATES = (0.15, 0.3, 0.45)
POLYAK = (0.5, 1.0)
#: The Newton step with the model's curvature: averaged contraction per iteration on every plant.
NEWTON_RATES = (0.3, 0.2, 0.4)
POLYAK_EPS = (0.3, 1.0)


def prior_plants(lo, hi, count: int, seed: int = 7) -> np.ndarray:
    """``count`` x k parameter vectors in the box: stratum midpoints, per parameter a seeded permutation."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    if not isinstance(count, int) or isinstance(count, bool) or count < 1:
        raise DesignError(f"tune over the prior: plants must be a positive int, got {count!r}")
    mid = (np.arange(count) + 0.5) / count
    rng = np.random.default_rng(seed)
    cols = [lo[i] + (hi[i] - lo[i]) * (mid if i == 0 else rng.permutation(mid)) for i in range(lo.size)]
    return np.column_stack(cols)


@dataclass(frozen=True)
class PriorTuning:
    """A filtered ES tuned over plants drawn from the prior: the proposal and what each plant measured.

    The interface :mod:`esiac_sym.workflow.stages` uses of :class:`~esiac_sym.tuning.tune.MESTuning`
    (``scenario``, ``form``, ``spec``, ``feasible``, ``target``, ``iterations``, ``law_note``, ``variant()``,
    ``spec_text()``, ``criteria()``, ``delta_norm``, ``lines()``, ``to_dict()``).
    """

    scenario: str
    form: str
    spec: Any
    feasible: bool
    reason: str
    target: float
    iterations: int
    horizon: int
    quantile: float
    floor: float
    plants: Tuple[Tuple[float, ...], ...]
    #: per plant: (centre error / tolerance, (J - J_*) / its allowance, worst centre error, worst J / J_0), from
    #: iteration N on
    measured: Tuple[Tuple[float, float, float, float], ...] = ()
    score: float = math.inf
    met: Optional[bool] = None
    runs: int = 0
    attempts: Tuple[str, ...] = ()
    wall_s: float = 0.0
    delta_norm: float = 0.0
    law_note: str = ""
    #: with ``mujoco=True``: per plant, the proposal's MuJoCo run (centre score, J score, centre error, J / J_0)
    mujoco: Tuple[Tuple[float, float, float, float], ...] = ()
    mujoco_s: float = 0.0
    #: the tolerance's floor in the parameters' unit, ``floor |hi - lo|``
    floor_abs: float = 0.0

    def criteria(self, delta_norm: float) -> tuple:
        """The proposal's promise on a scenario: ISS, ``J`` ten times lower, and the dithered estimate within the
        tolerance the tuning judged its centre by, ``max(target |Delta|, floor |hi - lo|)``, plus the dither's
        amplitude from iteration ``iterations`` on (``|a| c_N``; ``EstimateError`` measures the dithered
        estimate)."""
        from ..verify.scenario import CostDecrease, EstimateError, ISSMargin

        dither = 0.0
        if self.spec is not None:
            decay = None if self.spec.decay == 1.0 else (float(self.spec.decay), float(self.spec.decay_floor))
            dither = float(np.linalg.norm(self.spec.a)) * mes_mod.dither_factor(self.iterations, decay)
        return (ISSMargin(), CostDecrease(10.0, window=10),
                EstimateError(max(self.target * delta_norm, self.floor_abs) + dither, window=self.iterations))

    def variant(self) -> dict:
        return {"mes": self.spec}

    def spec_text(self) -> str:
        return spec_code(self.spec)

    def lines(self) -> list:
        q = "the worst case" if self.quantile >= 1 else f"the {self.quantile:g} quantile"
        out = [f"MES tuning over the prior ({self.form}, not the paper's numbers): {len(self.plants)} plants drawn "
               f"from the prior, judged by {q} of the estimate's centre (within max({self.target:g} |theta|, "
               f"{self.floor:g} of the prior's width)) and J - J_* (<= (J_0 - J_*) / 10), from iteration "
               f"{self.iterations} on; "
               f"{self.runs} closed-loop runs in {self.wall_s:.1f} s"]
        if not self.feasible:
            out.append(f"  not tunable: {self.reason}")
            return out
        out.append(f"  proposal: {self.spec_text()}")
        for p, m in zip(self.plants, self.measured):
            out.append(f"  plant {_vec(p)}: centre error {fmt(m[2], 3)} ({fmt(m[0], 3)} of its tolerance), "
                       f"largest J - J_* {fmt(m[1], 3)} of its allowance")
        out.append(f"  score {fmt(self.score, 3)}: {'meets' if self.met else 'misses'} the targets on "
                   f"{'every plant' if self.quantile >= 1 else q}")
        if self.mujoco:
            worst = max(max(m[:2]) for m in self.mujoco)
            out.append(f"  checked in MuJoCo (the scenario's plant carrying each plant's payload, the compiled runtime "
                       f"at its sample period, {self.mujoco_s:.1f} s): worst score {fmt(worst, 3)}, "
                       f"{'meets' if worst <= 1 else 'misses'} the targets")
            for p, m in zip(self.plants, self.mujoco):
                out.append(f"    plant {_vec(p)} in MuJoCo: centre error {fmt(m[2], 3)} ({fmt(m[0], 3)} of its "
                           f"tolerance), largest J - J_* {fmt(m[1], 3)} of its allowance")
        if self.reason:
            out.append(f"  note: {self.reason}")
        return out

    def to_dict(self) -> dict:
        spec = spec_record(self.spec)
        return {
            "scenario": self.scenario, "form": self.form, "label": "tuned by esiac_sym over the prior, not the "
            "paper's numbers", "spec": spec, "code": self.spec_text(), "feasible": self.feasible,
            "reason": self.reason, "target_fraction": self.target, "iterations": self.iterations,
            "horizon": self.horizon, "quantile": self.quantile, "floor": self.floor,
            "plants": [list(p) for p in self.plants],
            "measured": [dict(zip(("centre_score", "J_score", "centre_error", "J_ratio"), round_sig(list(m),
                                                                                                   DIAGNOSTIC_DIGITS)))
                         for m in self.measured],
            "score": round_sig(self.score, DIAGNOSTIC_DIGITS), "met": self.met, "runs": self.runs,
            "attempts": list(self.attempts),
            "mujoco": [dict(zip(("centre_score", "J_score", "centre_error", "J_ratio"), round_sig(list(m),
                                                                                                 DIAGNOSTIC_DIGITS)))
                       for m in self.mujoco],
        }


def _vec(v) -> str:
    return "[" + ", ".join(fmt(x, 4) for x in v) + "]"


def _plant_score(centre, J, theta, iterations: int, tol: float, J_star: float, allow: float):
    """One run's (centre score, J score, centre error, J / J_0) from iteration ``iterations`` on: the worst
    ``|centre - theta|`` (rows the box clipped, NaN, left out; none left: inf) against ``tol``, and the worst
    ``J - J_*`` against ``allow``."""
    err = np.linalg.norm(np.asarray(centre, dtype=float)[iterations:] - theta, axis=1)
    ce = float(np.nanmax(err)) if np.any(np.isfinite(err)) else math.inf
    J = np.asarray(J, dtype=float)
    worst = float(np.max(J[iterations:]))
    return ce / tol, (worst - J_star) / allow, ce, worst / J[0] if J[0] > 0 else math.inf


def tune_over_prior(result, scenario: Scenario, iterations: int = 20, target: float = 0.05, floor: float = 0.01,
                    quantile: float = 1.0, plants: int = 5, horizon: Optional[int] = None, runs: int = 200,
                    seed: int = 7, robust: Tuple[float, ...] = (0.01, -0.004), stop_at: float = 0.5,
                    mujoco: bool = False) -> PriorTuning:
    """Tune a filtered ES over plants drawn from the design's prior (see the module docstring).

    Parameters
    ----------
    result : DesignResult
        A design of :class:`~esiac_sym.PhysicalParameters` (its model declares ``es.Parameters``).
    scenario : Scenario
        The scenario whose integrator, sample period and reference the runs use; its true values are not used.
    iterations : int
        The targets hold from this iteration on.
    target, floor : float
        The centre's tolerance per plant: ``max(target |theta|, floor (hi - lo))`` (norms over the parameters).
    quantile : float
        In (0, 1]: the plants' score that decides (1: the worst plant).
    plants : int
        Plants drawn from the prior.
    horizon : int, optional
        Cycles per run (default ``iterations + 10``).
    runs : int
        Most closed-loop runs of the search (scales not counted).
    seed : int
        The plants' permutation.
    stop_at : float
        The search ends at the first candidate whose score is at most this (default 0.5: the targets met with a
        factor 2 to spare on every plant); 0: the whole grid, the best taken.
    mujoco : bool
        Then run the proposal in MuJoCo on every plant: the scenario's ``MuJoCoPlant`` carrying the plant's
        payload mass (one payload parameter), the compiled runtime at the scenario's sample period, one build
        for all plants (the runtime's C is the same), scored as the CasADi runs (``PriorTuning.mujoco``). A
        check, not part of the search (a MuJoCo run of 30 cycles of the Panda takes about 5 s).
    robust : tuple of float
        Further starts per plant, the design's start moved by these fractions of the prior's width (default
        +1 % and -0.4 %): a plant's score is its worst over the starts, so that a candidate whose result hinges on
        its exact path (which a plant a little off the model's, as MuJoCo is, changes) is not chosen. ``()``: one
        start.

    Returns
    -------
    PriorTuning

    Raises
    ------
    DesignError
        Bad arguments, or a design whose uncertainty is not PhysicalParameters.
    """
    t_start = time.perf_counter()
    if not isinstance(iterations, int) or isinstance(iterations, bool) or iterations < 1:
        raise DesignError(f"tune over the prior: iterations must be a positive int, got {iterations!r}")
    for name, v, hi_ok in (("target", target, False), ("floor", floor, False), ("quantile", quantile, True)):
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not (0 < v < 1 or (hi_ok and v == 1)):
            raise DesignError(f"tune over the prior: {name} must be in (0, 1{']' if hi_ok else ')'}, got {v!r}")
    horizon = iterations + 10 if horizon is None else int(horizon)
    if horizon <= iterations:
        raise DesignError(f"tune over the prior: horizon {horizon} must exceed iterations {iterations}")
    design = scenario_design(result, dataclasses.replace(scenario, variant=None))
    par = design.system.parameters
    if getattr(design.controller, "case", None) != "parameters" or par is None:
        raise DesignError(f"{design.name}: tuning over the prior needs a design of es.PhysicalParameters (a model "
                          "with es.Parameters and their prior); use --tune-mes on one scenario otherwise")
    lo, hi = (np.asarray(b, float) for b in par.prior)
    width = hi - lo
    if np.any(width <= 0):
        raise DesignError(f"{design.name}: the prior of {list(par.names)} has zero width: nothing to tune over")
    mes0 = design.mes
    if mes0 is None or mes0.kind != "discrete":
        raise DesignError(f"{design.name}: tuning over the prior tunes a discrete filtered ES; the design's MES "
                          f"is {getattr(mes0, 'variant', None)}")
    thetas = prior_plants(lo, hi, plants, seed)
    t_f = float(design.cost.t_f)
    d0 = np.asarray(mes0.initial_delta_hat, float)  # the design's start (the prior's nominal unless it says)
    n = lo.size
    omega = list(mes0.param("omega")) if mes0.variant in ("filtered_es", "newton_es") else \
        list(mes_mod.default_frequencies(n, t_f))
    base = dataclasses.replace(scenario, variant=None, plant=None, sil=False, criteria=(), claims=(),
                               iterations=horizon)
    count = [0]

    def sim(spec, theta, cycles):
        d = dataclasses.replace(design.spec, scenarios=(), mes=spec)
        tuned = run_design(design.system, d, reuse=design)
        sc = dataclasses.replace(base, name="prior_plant", delta=[float(v) for v in theta], iterations=cycles)
        sim_log = logging.getLogger("esiac_sym.verify.simulate")
        level = sim_log.level
        sim_log.setLevel(logging.ERROR)  # a trial that diverges is a result here
        try:
            return simulate(tuned, sc, progress=False)
        finally:
            sim_log.setLevel(level)

    # scales: J_0 at the start, J_* at the plant's own values, one cycle each
    probe = dict(a=[1e-9] * n, gamma=[1e-12] * n, omega=omega, t_f=t_f, bounds=(tuple(lo), tuple(hi)))
    J0s, Jst, curv = [], [], []
    for th in thetas:
        r0 = sim(mes_mod.FilteredMES(delta0=list(d0), **probe), th, 1)
        rs = sim(mes_mod.FilteredMES(delta0=list(th), **probe), th, 1)
        if r0.iterations < 1 or rs.iterations < 1:
            raise DesignError(f"{design.name}: the first cycle failed on the plant {list(th)} drawn from the prior "
                              f"({(r0.fault or rs.fault).message if (r0.fault or rs.fault) else 'no cycle'})")
        J0s.append(float(r0.J[0]))
        Jst.append(float(rs.J[0]))
        e0 = float(np.linalg.norm(d0 - th))
        curv.append((J0s[-1] - Jst[-1]) / e0 ** 2 if e0 > 0 else math.nan)
    # the cost's curvature d^2 J / d Delta_i^2 at each plant's own values (central differences, 5 % of the width):
    # the table of the Newton step with the model's curvature (FilteredMES(curvature=...))
    table = _curvature_table(lambda th, d: float(sim(mes_mod.FilteredMES(delta0=list(d), **probe), th, 1).J[0]),
                             thetas, Jst, 0.05 * width, lo, hi)
    c_max = float(np.nanmax(curv)) if np.any(np.isfinite(curv)) else math.nan
    if not (c_max > 0):
        return PriorTuning(scenario=scenario.name, form="filtered_es", spec=None, feasible=False,
                           reason=f"J does not grow away from the plants' values (curvatures {curv})",
                           target=float(target), iterations=iterations, horizon=horizon, quantile=float(quantile),
                           floor=float(floor), plants=tuple(tuple(map(float, t)) for t in thetas),
                           wall_s=time.perf_counter() - t_start)
    tol = np.array([max(target * float(np.linalg.norm(th)), floor * float(np.linalg.norm(width))) for th in thetas])
    # J's allowance: a tenth of J_0 - J_*, or (a start already within the tolerance) what the tolerance costs
    J_allow = np.array([max(0.1 * (J0s[i] - Jst[i]), c_max * tol[i] ** 2) for i in range(len(thetas))])
    h = 0.5
    R = float(np.min(washout_gain(np.asarray(omega) * t_f, h)))
    H = 2 * c_max

    def make(kind, s, rho, lp, g):
        a = [float(f"{s * w:.4g}") for w in width]
        common = dict(a=a, omega=omega, t_f=t_f, h=h, l=lp, delta0=[float(v) for v in d0],
                      bounds=(tuple(map(float, lo)), tuple(map(float, hi))), decay=rho, decay_floor=0.1)
        if kind == "curvature":  # Newton with the model's curvature: g the averaged rate on every plant
            return mes_mod.FilteredMES(gamma=[g] * n, curvature=table, **common)
        if kind == "gradient":  # averaged rate g on the fastest plant: gamma a R H / 2 = g
            gamma = [float(f"{2 * g / (ai * R * H):.4g}") for ai in a]
            return mes_mod.FilteredMES(gamma=gamma, **common)
        gamma, kappa = g
        eps = float(f"{kappa * H * float(np.linalg.norm(a)) * 0.1:.4g}")  # the gradient at the floor's distance
        return mes_mod.FilteredMES(gamma=[gamma] * n, normalized=eps, **common)

    # each plant from the design's start and from starts moved by a fraction of the prior's width: a candidate
    # whose result hinges on its exact path (a plant a little off the model's, as MuJoCo is) scores its worst
    starts = (0.0,) + tuple(robust)
    order = list(range(len(thetas)))
    best = None  # (score, spec, measured, label)
    tried = []

    def measure(spec, i):
        """One plant's (centre score, J score, centre error, J / J_0), the worst over the starts."""
        worst = None
        for j, shift in enumerate(starts):
            if j and count[0] >= runs:
                break
            count[0] += 1
            sp = spec if not shift else dataclasses.replace(spec, delta0=[float(v) for v in
                                                                          np.clip(d0 + shift * width, lo, hi)])
            r = sim(sp, thetas[i], horizon)
            if r.iterations < horizon or r.fault is not None:
                return (math.inf, math.inf, math.inf, math.inf)
            m = _plant_score(_centre(r.mes_state, n)[:horizon], r.J, thetas[i], iterations, tol[i], Jst[i],
                             J_allow[i])
            worst = m if worst is None or max(m[:2]) > max(worst[:2]) else worst
        return worst

    def evaluate(spec, label):
        nonlocal best
        per = [None] * len(thetas)
        worst_so_far = -math.inf
        for i in order:
            if count[0] >= runs:
                break
            per[i] = measure(spec, i)
            worst_so_far = max(worst_so_far, max(per[i][:2]))
            if quantile >= 1 and best is not None and worst_so_far > best[0]:
                break  # already worse than the best
        done = [p for p in per if p is not None]
        if len(done) < len(thetas):
            sc = worst_so_far if quantile >= 1 else math.inf
        else:
            sc = float(np.quantile([max(p[:2]) for p in done], quantile))
        tried.append(f"{label}: score {fmt(sc, 3)}" + ("" if len(done) == len(thetas) else
                                                       f" (stopped after {len(done)} plants)"))
        if best is None or sc < best[0]:
            best = (sc, spec, tuple(per), label)
            # the hardest plant first next time
            order.sort(key=lambda i: -max(per[i][:2]) if per[i] is not None else 0.0)
        return sc

    grid = []
    if table is not None:  # the curvature-scheduled Newton step first: it sets the best early, the rest stop early
        grid += [("curvature", s, rho, lp, g) for s, rho, lp in itertools.product(AMPLITUDES, DECAYS, LOWPASS)
                 for g in NEWTON_RATES]
    for s, rho, lp in itertools.product(AMPLITUDES, DECAYS, LOWPASS):
        grid += [("gradient", s, rho, lp, g) for g in RATES]
        grid += [("polyak", s, rho, lp, (g, k)) for g in POLYAK for k in POLYAK_EPS]
    for kind, s, rho, lp, g in grid:
        if count[0] >= runs or (best is not None and best[0] <= stop_at):
            break
        try:
            spec = make(kind, s, rho, lp, g)
        except DesignError:
            continue
        evaluate(spec, f"{kind} step {g}, dither {s:g} of the width decaying {rho:g} per cycle, l = {lp:g}")
    met = best is not None and best[0] <= 1
    reason = "" if met else ("no candidate meets the targets on every plant within the runs; the best measured "
                             "is proposed")
    if best is not None and any(p is None for p in best[2]):
        reason = (reason + "; " if reason else "") + "the runs ran out before every plant was measured"
    measured = tuple(p if p is not None else (math.nan,) * 4 for p in best[2]) if best else ()
    mj, mj_s, wall = (), 0.0, time.perf_counter() - t_start
    if mujoco and best is not None:
        t_mj = time.perf_counter()
        mj = _mujoco_check(result, scenario, best[1], thetas, iterations, horizon, tol, Jst, J_allow)
        mj_s = time.perf_counter() - t_mj
    return PriorTuning(mujoco=mj, mujoco_s=mj_s, floor_abs=float(floor * np.linalg.norm(width)),
                       scenario=scenario.name, form="filtered_es",
                       spec=None if best is None else best[1], feasible=best is not None,
                       reason=reason if best is not None else "no candidate ran",
                       target=float(target), iterations=iterations, horizon=horizon, quantile=float(quantile),
                       floor=float(floor), plants=tuple(tuple(map(float, t)) for t in thetas), measured=measured,
                       score=math.inf if best is None else float(best[0]), met=bool(met), runs=count[0],
                       attempts=tuple(tried), wall_s=wall,
                       delta_norm=float(np.linalg.norm(scenario.delta)) if scenario.delta is not None else 0.0)


def _mujoco_check(result, scenario, spec, thetas, iterations: int, horizon: int, tol, Jst, J_allow):
    """The proposal's MuJoCo run on every plant (see :func:`tune_over_prior` ``mujoco``)."""
    from ..verify.plants.mujoco import MuJoCoPlant
    from ..verify.targets.mujoco import run_mujoco
    from ..verify.targets.sampled import run_sampled

    plant = getattr(scenario, "plant", None)
    if not isinstance(plant, MuJoCoPlant) or plant.payload is None or thetas.shape[1] != 1:
        raise DesignError(f"tune over the prior with mujoco=True: scenario {scenario.name} needs a MuJoCoPlant "
                          "carrying a payload (MuJoCoPlant(..., payload=es.library.Payload(...))) and the design "
                          "one payload mass as its parameter")
    out = []
    for i, th in enumerate(thetas):
        pl = dataclasses.replace(plant, payload=dataclasses.replace(plant.payload, mass=float(th[0])))
        sc = dataclasses.replace(scenario, name=f"prior_plant_{i}", delta=[float(th[0])], plant=pl,
                                 variant={"mes": spec}, iterations=horizon, criteria=(), claims=())
        d = scenario_design(result, sc)
        sampled = run_sampled(d, sc, keep_samples=True)
        mj = run_mujoco(d, sc, sampled, diagnose=False)
        if mj is None or mj.iterations < horizon:
            out.append((math.inf,) * 4)
            continue
        out.append(_plant_score(mes_mod.estimate_centre(d.mes, mj.delta_hat_mujoco)[:horizon], mj.J_mujoco, th,
                                iterations, tol[i], Jst[i], J_allow[i]))
    return tuple(out)


def _curvature_table(J, thetas, Jst, step, lo, hi):
    """``(points, values)`` of ``d^2 J / d Delta_i^2`` at each plant's values, by central differences of ``step_i``
    (``J(theta, delta0)`` one cycle's cost; ``Jst`` at ``delta0 = theta``); rows sorted by the point. None where a
    difference is not positive (a cost that is not convex along a parameter: no table, the other steps only)."""
    n = thetas.shape[1]
    pts, vals = [], []
    for i in range(n):
        row = []
        for p, th in enumerate(thetas):
            d = np.zeros(n)
            d[i] = step[i]
            up, dn = np.minimum(th + d, hi), np.maximum(th - d, lo)
            h_up, h_dn = float(up[i] - th[i]), float(th[i] - dn[i])
            if h_up <= 0 or h_dn <= 0:
                return None
            Ju, Jd = J(th, up), J(th, dn)
            c = 2 * (h_dn * Ju + h_up * Jd - (h_up + h_dn) * Jst[p]) / (h_up * h_dn * (h_up + h_dn))
            if not c > 0:
                return None
            row.append((float(th[i]), float(f"{c:.4g}")))
        row.sort()
        if len({r[0] for r in row}) < len(row):
            return None
        pts.append([r[0] for r in row])
        vals.append([r[1] for r in row])
    return pts, vals


def _centre(mes_state, n: int) -> np.ndarray:
    """The filtered ES's centre ``th`` before each cycle (its first ``n`` state entries)."""
    return np.asarray(mes_state, float)[:, :n]
