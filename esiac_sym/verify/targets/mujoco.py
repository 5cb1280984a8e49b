"""Verification stage: the MuJoCo run of a scenario, and its comparison with the CasADi sampled run.

A scenario whose plant is a :class:`~esiac_sym.verify.plants.mujoco.MuJoCoPlant`
runs the same loop twice, with the same compiled runtime computing the
torques:

* the CasADi sampled run (:mod:`esiac_sym.verify.targets.sampled`): the design
  model, RK4 with ``u`` held over each sample period ``T_s`` (``substeps``
  steps of ``h = T_s / substeps``);
* the MuJoCo run: the model of :func:`esiac_sym.verify.plants.mujoco.load`,
  stepped by MuJoCo (``mj_step``, its RK4 at the same ``h`` by default)
  ``substeps`` times per sample with ``qfrc_applied = u`` held; the runtime
  ``<name>_esiac_step`` of the sampled run's library (the same machine code,
  called through function pointers) reads MuJoCo's state every ``T_s``,
  accumulates ``J`` and runs the MES update at the cycle's end. Every cycle
  restarts at the scenario's ``x0`` (``mj_resetData``, then ``qpos``,
  ``qvel``) with MuJoCo's time set to the global time ``k t_f``. The scenario's
  true uncertainty (the velocity rows ``Delta f_v`` of the closed loop's
  ``Delta f``, an acceleration: ``Delta(t)`` for Case 1) enters as the
  generalized force ``M(q) Delta f_v`` with MuJoCo's mass matrix
  (``mj_mulM``), from a control callback (``mjcb_control``) at every RK4 stage,
  as the CasADi plant evaluates it, or (``injection="step"``) once per step.

The loop is C (``esiac_mujoco_loop.c``, compiled once into the compile cache
against the mujoco package's headers and library, :mod:`esiac_sym.codegen.compile_cache`);
one call runs all iterations.

:class:`MuJoCoComparison` holds, per iteration, ``J`` of both runs and their
relative difference, the estimates ``delta_hat``, the largest difference of
each state over the cycle, the run's settings, the uncertainty injected the
other way (measured), and, when ``J`` does not agree within
``MuJoCoPlant.rtol``, the measured effect of one change at a time (MuJoCo's
step halved, the passive joint forces zeroed, the joint limits off, contact
off, RK4) on the first iterations: the causes are the changes that bring the
difference within the tolerance or halve it.
"""

from __future__ import annotations

import ctypes
import glob
import logging
import os
import time
from dataclasses import dataclass, field
from typing import Optional, Tuple

import casadi as ca
import numpy as np

from ...codegen import runtime as cruntime
from ...codegen.render import render
from ...errors import CodegenError, DesignError
from ...codegen import compile_cache
from ...codegen.build import compiler_flags, host_compiler
from ..closed_loop import build_closed_loop
from ..plants.mujoco import MuJoCoSetup, import_mujoco, load
from .sampled import config_array, runtime_config

__all__ = ["MuJoCoComparison", "run_mujoco", "DIAGNOSTIC_ITERATIONS", "MODEL_TOLERANCE"]

_log = logging.getLogger(__name__)

#: Iterations each measurement of a cause reruns (the first ones: before the MES makes the runs differ further).
DIAGNOSTIC_ITERATIONS = 3
#: Accelerations of the MuJoCo model this far from the design model's (relative) are a cause of their own.
MODEL_TOLERANCE = 1e-9
_FAULTS = {1: "the state diverged (|x| > 1e6 or not finite)", 2: "MuJoCo's acceleration became bad (mjWARN_BADQACC)"}
_MODES = {"stage": 1, "step": 2}


@dataclass(frozen=True)
class MuJoCoComparison:
    """The MuJoCo run of a scenario against its CasADi sampled run (see the module docstring).

    Per iteration ``k``: ``J_casadi``, ``J_mujoco`` and ``J_relative_difference``
    (``|J_mujoco - J_casadi| / |J_casadi|``); ``delta_hat_*`` the estimate each
    cycle ran with, then the next ((iterations + 1) x n_params);
    ``state_difference`` the largest ``|x_mujoco - x_casadi|`` of each state
    over the cycle's samples (iterations x n). ``agrees``: every ``J`` within
    ``rtol``. ``injection_other``: the run with the uncertainty injected the
    other way; ``measurements``: one change at a time on the first
    iterations (only when ``J`` does not agree; ``J_difference_max`` against
    ``before``, the run's, and whether the change ``explains`` the difference:
    within ``rtol`` or halved); ``causes``: the model check's finding
    (``kind="model"``, accelerations more than :data:`MODEL_TOLERANCE` from the
    design model's) and the measurements that explain.
    """

    setup: MuJoCoSetup
    T_s: float
    samples_per_cycle: int
    substeps: int
    iterations: int
    J_casadi: np.ndarray
    J_mujoco: np.ndarray
    delta_hat_casadi: np.ndarray
    delta_hat_mujoco: np.ndarray
    state_difference: np.ndarray
    rtol: float
    injection: str
    uncertainty: str
    constraint_steps: int
    max_constraints: int
    status_counts: dict
    fault: Optional[str]
    injection_other: Optional[dict] = None
    measurements: Tuple[dict, ...] = ()
    causes: Tuple[dict, ...] = ()
    timing: Tuple[Tuple[str, float], ...] = ()
    #: states of the first and the last cycle (samples x n), MuJoCo and CasADi, for the report's figure
    X_mujoco_first: Optional[np.ndarray] = field(default=None, repr=False)
    X_mujoco_last: Optional[np.ndarray] = field(default=None, repr=False)
    X_casadi_first: Optional[np.ndarray] = field(default=None, repr=False)
    X_casadi_last: Optional[np.ndarray] = field(default=None, repr=False)

    @property
    def J_relative_difference(self) -> np.ndarray:
        return np.abs(self.J_mujoco - self.J_casadi) / np.maximum(np.abs(self.J_casadi), 1e-300)

    @property
    def agrees(self) -> bool:
        """The fault-free run's ``J`` within ``rtol`` of the CasADi run's at every iteration."""
        rel = self.J_relative_difference
        return self.fault is None and rel.size > 0 and bool(np.all(rel <= self.rtol))

    @property
    def passed(self) -> bool:
        """The MuJoCo run completed (no divergence, no fault status of the runtime); agreement is reported."""
        return self.fault is None

    def to_dict(self) -> dict:
        rel = self.J_relative_difference
        dd = np.linalg.norm(self.delta_hat_mujoco - self.delta_hat_casadi, axis=1) \
            if self.delta_hat_casadi.size else np.zeros(0)
        return {
            "settings": self.setup.to_dict(), "T_s": self.T_s, "samples_per_cycle": self.samples_per_cycle,
            "steps_per_sample": self.substeps, "iterations_compared": self.iterations, "rtol": self.rtol,
            "agrees": self.agrees, "passed": self.passed, "fault": self.fault, "injection": self.injection,
            "uncertainty": self.uncertainty,
            "J_casadi": self.J_casadi.tolist(), "J_mujoco": self.J_mujoco.tolist(),
            "J_difference_per_iteration": rel.tolist(),
            "J_difference_max": float(rel.max()) if rel.size else None,
            "delta_hat_casadi": self.delta_hat_casadi.tolist(), "delta_hat_mujoco": self.delta_hat_mujoco.tolist(),
            "delta_hat_difference_per_iteration": dd.tolist(),
            "state_difference_per_iteration": self.state_difference.tolist(),
            "state_difference_max": self.state_difference.max(axis=0).tolist() if self.state_difference.size else [],
            "constraint_steps": self.constraint_steps, "max_active_constraints": self.max_constraints,
            "status_counts": dict(self.status_counts), "injection_other": self.injection_other,
            "measurements": list(self.measurements), "causes": list(self.causes),
        }


# -- the C loop -----------------------------------------------------------------------------------------------
def _driver(nq: int, fn: ca.Function) -> str:
    return render("mujoco_loop.c", nq=nq, sz_iw=max(int(fn.sz_iw()), 1), sz_w=max(int(fn.sz_w()), 1),
                  sz_arg=max(int(fn.sz_arg()), 3), sz_res=max(int(fn.sz_res()), 1))


def _mujoco_library() -> Tuple[str, str]:
    """The mujoco package's include folder and shared library."""
    mujoco = import_mujoco()
    here = os.path.dirname(os.path.abspath(mujoco.__file__))
    libs = sorted(glob.glob(os.path.join(here, "libmujoco.so*")) + glob.glob(os.path.join(here, "libmujoco*.dylib")))
    inc = os.path.join(here, "include")
    if not libs or not os.path.isfile(os.path.join(inc, "mujoco", "mujoco.h")):
        raise CodegenError(f"the mujoco package at {here} has no C headers or libmujoco (needed to compile the "
                           "MuJoCo loop); reinstall it: pip install 'esiac_sym[mujoco]'")
    return inc, libs[-1]


def _library(delta_f: ca.Function, nq: int, cc: str) -> str:
    """The loop and the uncertainty (CasADi code) in one shared library of the compile cache, linked to libmujoco."""
    inc, lib = _mujoco_library()
    fn = ca.Function("esiac_mujoco_delta_f", delta_f.sx_in(), delta_f.call(delta_f.sx_in()))
    sources = {"esiac_mujoco_delta_f.c": compile_cache.casadi_source(fn, "esiac_mujoco_delta_f.c"),
               "esiac_mujoco_loop.c": _driver(nq, fn)}
    flags = compiler_flags("double", "-O2", pedantic=False)  # mujoco.h is not -Wpedantic clean
    return compile_cache.shared_library("esiac_mujoco", sources, cc, flags, [inc],
                              ["-lm", lib, f"-Wl,-rpath,{os.path.dirname(lib)}"])[0]


class _Loop:
    """The compiled pieces of one scenario's MuJoCo run: the runtime (the sampled run's library) and the loop."""

    def __init__(self, result, scenario, sampled, cl, cc: str):
        self.lay = lay = cruntime.runtime_layout(result)
        name = result.system.name
        rt = ctypes.CDLL(sampled.library)
        self.fns = [ctypes.cast(getattr(rt, f"{name}_esiac_{f}"), ctypes.c_void_p).value
                    for f in ("init", "step", "delta_hat", "last_cost")]
        self.rt = rt
        self.cfg = config_array(lay, runtime_config(lay, scenario, sampled.T_s))
        nq = result.system.p
        self.loop = ctypes.CDLL(_library(cl.uncertainty, nq, cc))
        run = self.loop.esiac_mujoco_run
        run.restype = ctypes.c_int
        run.argtypes = [ctypes.c_void_p] * 8 + [ctypes.c_int] * 3 + [ctypes.c_double] * 2 + [ctypes.c_int] + \
            [ctypes.c_void_p] * 3 + [ctypes.c_int] + [ctypes.c_void_p] * 6
        self.run = run

    def __call__(self, setup: MuJoCoSetup, K: int, N: int, substeps: int, T_s: float, t_f: float, mode: int,
                 x0: np.ndarray) -> dict:
        mujoco = import_mujoco()
        model = setup.model
        data = mujoco.MjData(model)
        lay = self.lay
        ctx = ctypes.create_string_buffer(lay.context_bytes("double"))
        cfg = ctypes.create_string_buffer(self.cfg, lay.config_bytes("double"))
        J = np.full(K, np.nan)
        dh = np.zeros((K + 1, lay.ndelta))
        X = np.zeros((K, N, lay.nx))
        U = np.zeros((K, N, lay.nu))
        status = np.zeros((K, N), dtype=np.int8)
        counts = np.zeros(4, dtype=np.int_)
        qadr = np.asarray(setup.qpos_address, dtype=np.int32)
        dadr = np.asarray(setup.dof_address, dtype=np.int32)
        x0 = np.ascontiguousarray(x0, dtype=float)
        t0 = time.perf_counter()
        done = self.run(model._address, data._address, *self.fns, ctx, cfg, K, N, substeps, T_s, t_f, mode,
                        x0.ctypes.data, qadr.ctypes.data, dadr.ctypes.data, lay.ndelta, J.ctypes.data, dh.ctypes.data,
                        X.ctypes.data, U.ctypes.data, status.ctypes.data, counts.ctypes.data)
        wall = time.perf_counter() - t0
        if done < 0:
            raise CodegenError("the runtime refused its configuration (E_CONFIG) in the MuJoCo run")
        return {"done": int(done), "J": J[:done], "dh": dh[:done + 1], "X": X[:done], "U": U[:done],
                "status": status[:done], "counts": [int(c) for c in counts], "wall": wall}


def _substeps(plant, T_s: float, sampled_substeps: int) -> int:
    if plant.timestep is None:
        return sampled_substeps
    r = T_s / plant.timestep
    n = int(round(r))
    if n < 1 or abs(r - n) > 1e-9 * r:
        raise DesignError(f"MuJoCoPlant {plant.path}: timestep {plant.timestep:g} does not divide the sample period "
                          f"T_s = {T_s:g}")
    return n


def _rel(Jm: np.ndarray, Jc: np.ndarray) -> float:
    k = min(Jm.size, Jc.size)
    if k == 0:
        return float("nan")
    return float(np.max(np.abs(Jm[:k] - Jc[:k]) / np.maximum(np.abs(Jc[:k]), 1e-300)))


def _measure(loop, plant, setup, result, sampled, base: float, K: int, N: int, substeps: int, mode: int, x0,
             constraint_steps: int) -> list:
    """One change at a time, on the first iterations: its J difference from the CasADi run against the run's."""
    import dataclasses

    T_s, t_f = sampled.T_s, float(result.cost.t_f)
    # (what, the plant, load's overrides, steps per sample, injection mode)
    changes = [("MuJoCo's step halved", plant, dict(timestep=T_s / (2 * substeps)), 2 * substeps, mode)]
    if setup.has_passive and setup.passive:
        changes.append(("joint damping, armature, friction loss and stiffness zeroed", plant, dict(passive=False),
                        substeps, mode))
    if setup.limits_on and constraint_steps:
        changes.append(("joint-limit constraints off", plant, dict(limits=False), substeps, mode))
    if mode == 2:
        changes.append(("the uncertainty at every RK4 stage", plant, {}, substeps, 1))
    if plant.gravity is not None:
        changes.append(("gravity fitted to the design model", dataclasses.replace(plant, gravity=None), {}, substeps,
                        mode))
    if plant.contact or plant.integrator != "RK4":
        changes.append(("contact off and MuJoCo's RK4", dataclasses.replace(plant, contact=False, integrator="RK4"), {},
                        substeps, mode))
    out = []
    for what, pl, kw, sub, md in changes:
        kw.setdefault("timestep", T_s / sub)
        r = loop(load(pl, result, **kw), K, N, sub, T_s, t_f, md, x0)
        v = _rel(r["J"], sampled.J[:K]) if r["done"] == K else float("nan")
        out.append({"change": what, "iterations": K, "J_difference_max": v, "before": base,
                    "explains": bool(v <= plant.rtol or v <= 0.5 * base)})
    return out


def run_mujoco(result, scenario, sampled, iterations: Optional[int] = None,
               cc: Optional[str] = None, diagnose: bool = True) -> Optional[MuJoCoComparison]:
    """The MuJoCo run of ``scenario`` against its sampled run ``sampled`` (see the module docstring).

    Parameters
    ----------
    result : DesignResult
        The scenario's design (its variant applied).
    scenario : Scenario
        With ``plant=MuJoCoPlant(...)``.
    sampled : SampledResult
        The scenario's CasADi sampled run, with its states kept (``run_sampled(..., keep_samples=True)``).
    iterations : int, optional
        Default: those of the sampled run.
    diagnose : bool
        Run the other injection and, when J disagrees, the one-change-at-a-time measurements (default); False:
        the run alone (a tuner's check).

    Returns
    -------
    MuJoCoComparison
        None when the sampled run has no states (no runtime, or none kept).

    Raises
    ------
    DesignError
        No mujoco package, a model that does not fit the design, an uncertainty with a position part, a
        timestep that does not divide ``T_s``.
    CodegenError
        No C compiler, or the loop does not compile.
    """

    if sampled is None or sampled.X is None:
        return None
    t_start = time.perf_counter()
    plant = scenario.plant
    cl = build_closed_loop(result, scenario)
    nq = result.system.p
    x, tau, t0 = ca.SX.sym("x", result.system.n), ca.SX.sym("tau"), ca.SX.sym("t0")
    df = cl.uncertainty(x, tau, t0)
    if not all(df[i].is_zero() for i in range(nq)):
        raise DesignError(f"scenario {scenario.name}: its uncertainty Delta f has a part in the rows of q, which a "
                          "MuJoCo plant cannot apply (it applies generalized forces); give delta_b or delta_f with "
                          "zero position rows")
    mode = _MODES[plant.injection] if not df.is_zero() else 0
    T_s, N = sampled.T_s, sampled.samples_per_cycle
    K = min(int(iterations if iterations is not None else sampled.iterations), sampled.iterations)
    substeps = _substeps(plant, T_s, sampled.substeps)
    setup = load(plant, result, timestep=T_s / substeps, reference=cl.true_plant)
    loop = _Loop(result, scenario, sampled, cl, host_compiler(cc, "the MuJoCo run"))
    t_built = time.perf_counter()
    x0 = np.asarray(cl.x0, dtype=float)
    t_f = float(result.cost.t_f)
    r = loop(setup, K, N, substeps, T_s, t_f, mode, x0)
    t_run = time.perf_counter()
    k = r["done"]
    Jc, Xc = sampled.J[:k], sampled.X[:k]
    diff = np.max(np.abs(r["X"] - Xc), axis=1) if k else np.zeros((0, result.system.n))
    fault = None
    if k < K:
        fault = f"{_FAULTS.get(r['counts'][3], 'the run stopped')} in cycle {k} of the MuJoCo run"
    st = r["status"]
    counts = {nm: int(np.sum(st == v)) for nm, v, _ in cruntime.STATUS}
    if fault is None and np.any(st < 0):
        fault = "the runtime returned a fault status in the MuJoCo run: " + ", ".join(
            f"{nm} {c}" for nm, c in counts.items() if c and cruntime.CODES[nm] < 0)
    other = None
    if mode and k and diagnose:
        alt = 3 - mode
        ro = loop(setup, k, N, substeps, T_s, t_f, alt, x0)
        other = {"injection": "step" if alt == 2 else "stage", "iterations": int(ro["done"]),
                 "J_difference_max": _rel(ro["J"], Jc),
                 "J_difference_from_this_run_max": _rel(ro["J"], r["J"]),
                 "uncertainty_evaluations": ro["counts"][2]}
    t_other = time.perf_counter()
    rel = _rel(r["J"], Jc)
    agrees = fault is None and k > 0 and rel <= plant.rtol
    measured, causes = [], []
    if setup.acceleration_difference > MODEL_TOLERANCE:
        causes.append({"kind": "model", "acceleration_difference": setup.acceleration_difference,
                       **({"reference": cl.true_plant.name} if cl.true_plant is not None else {})})
    if not agrees and k > 0 and diagnose:
        Kd = min(k, DIAGNOSTIC_ITERATIONS)
        base = _rel(r["J"][:Kd], Jc[:Kd])
        measured = _measure(loop, plant, setup, result, sampled, base, Kd, N, substeps, mode, x0, r["counts"][0])
        causes += [dict(m, kind="change") for m in measured if m["explains"]]
    t_end = time.perf_counter()
    last = k - 1
    _log.info("MuJoCo run of %s: %d iterations, J within %.3g relative of the sampled run", scenario.name, k, rel)
    return MuJoCoComparison(
        setup=setup, T_s=T_s, samples_per_cycle=N, substeps=substeps, iterations=k, J_casadi=Jc, J_mujoco=r["J"],
        delta_hat_casadi=sampled.delta_hat[:k + 1], delta_hat_mujoco=r["dh"], state_difference=diff,
        rtol=plant.rtol, injection=plant.injection if mode else "none", uncertainty=cl.injection,
        constraint_steps=r["counts"][0], max_constraints=r["counts"][1],
        status_counts={nm: c for nm, c in counts.items() if c}, fault=fault, injection_other=other,
        measurements=tuple(measured), causes=tuple(causes),
        timing=(("build", t_built - t_start), ("run", t_run - t_built), ("run_wall_c", r["wall"]),
                ("other_injection", t_other - t_run), ("measurements", t_end - t_other)),
        X_mujoco_first=r["X"][0].copy() if k else None, X_mujoco_last=r["X"][last].copy() if k else None,
        X_casadi_first=Xc[0].copy() if k else None, X_casadi_last=Xc[last].copy() if k else None)
