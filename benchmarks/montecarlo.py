"""Section 6: Monte Carlo verification, 1000 scenarios x 100 iterations of the time-varying example.

Each scenario draws a true uncertainty ``Delta(t) = [a1 - b1 sin(0.01 t), a2 - b2 cos(0.01 t)]``
(``a_i ~ U(0.5, 1.5)``, ``b_i ~ U(0, 0.3)``; the example's is a = 1, b = (0.14, 0.12))
and an initial state (the reference's, each entry moved by up to 0.2).

helper-2's :class:`esiac_sym.verify.simulate.Simulator` builds one integrator per
scenario, with the true ``Delta`` fixed in it and its ``x0`` too, and compiles
it: 1000 scenarios would be 1000 builds (timed here on a few and
extrapolated). So the Monte Carlo integrates the same closed loop as that
simulator (the design's controller, reference, cost integrand; the matched
uncertainty ``g A^-1 Delta``; the scenario's RK4 with step 0.01 s, JIT-compiled)
with ``a, b`` as integrator parameters and ``x0`` as its input: one
``casadi.integrator`` mapped over the 1000 scenarios, on both cores with
CasADi's ``map(..., "thread", 2)`` and, alternatively, with two forked
processes. The MES steps all scenarios at once (``mes.step.map``). The exact
linear error dynamics of Case 1 (:class:`benchmarks.law.ExactCase1`) check
every J.
"""

from __future__ import annotations

import importlib
import multiprocessing as mp
import os
import shutil
import tempfile
import time
from typing import Optional

import numpy as np

from . import law
from ._common import Section, Table, fmt_bytes, verdict
from .ccode import design_example

__all__ = ["run", "TARGET_S", "draw"]

TARGET_S = 60.0
ITERATIONS = 100
_STATE = {}  # what forked workers inherit


def draw(n: int, seed: int = 2026):
    """``a`` (n x 2), ``b`` (n x 2) and ``x0`` (n x 4) of n random scenarios."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(0.5, 1.5, (n, 2))
    b = rng.uniform(0.0, 0.3, (n, 2))
    x0 = np.array([0.5, 0.5, 0.25, 0.25]) + rng.uniform(-0.2, 0.2, (n, 4))  # q, q' of the reference at t = 0
    return a, b, x0


def _integrator(res, jit_dir: Optional[str]):
    import casadi as ca

    s = res.system
    x, tau, t0 = s.x, ca.SX.sym("tau"), ca.SX.sym("t0")
    dh, ab = ca.SX.sym("delta_hat", res.controller.n_params), ca.SX.sym("ab", 4)
    yd = res.reference.generator(tau)
    u = res.controller.controller(x, yd, dh)
    t = t0 + tau
    delta = ca.vertcat(ab[0] - ab[2] * ca.sin(0.01 * t), ab[1] - ab[3] * ca.cos(0.01 * t))
    xdot = s.f + ca.mtimes(s.g, u) + ca.mtimes(s.g, ca.solve(res.linearization.A(x), delta))
    acc = ca.SX.sym("J")
    dae = {"x": ca.vertcat(x, acc), "p": ca.vertcat(dh, t0, ab), "t": tau,
           "ode": ca.vertcat(xdot, res.cost_integrand(x, yd))}
    opts = {"method": "rk4", "step_size": 0.01}
    if jit_dir:
        opts.update(jit=True, compiler="shell", jit_cleanup=False,
                    jit_options={"flags": ["-O2"], "compiler": "gcc", "directory": jit_dir + os.sep,
                                 "cleanup": False})
    return ca.integrator("mc_cycle", "erk", dae, 0.0, float(res.cost.t_f), opts)


def _learn(I, step, a, b, x0, parallel: str = "serial"):
    """100 iterations of all scenarios (columns); returns J (iterations x scenarios)."""
    n = a.shape[0]
    Im = I.map(n, "thread", 2) if parallel == "thread" else I.map(n)
    X0 = np.vstack([x0.T, np.zeros((1, n))])
    AB = np.vstack([a.T, b.T])
    S, DH = np.zeros((2, n)), np.zeros((2, n))
    stepm = step.map(n)
    Js = np.empty((ITERATIONS, n))
    for k in range(ITERATIONS):
        P = np.vstack([DH, np.full((1, n), k * law.T_F), AB])
        Js[k] = np.array(Im(x0=X0, p=P)["xf"])[-1]
        S, DH = (np.array(v) for v in stepm(np.full((1, n), float(k)), Js[k][None, :], S))
    return Js


def _worker(bounds):
    lo, hi = bounds
    I, step, a, b, x0 = (_STATE[k] for k in ("I", "step", "a", "b", "x0"))
    return _learn(I, step, a[lo:hi], b[lo:hi], x0[lo:hi])


def _exact(a, b, x0) -> np.ndarray:
    n = a.shape[0]
    Js = np.empty((ITERATIONS, n))
    for j in range(n):
        ex = law.ExactCase1(a=a[j], b=b[j])
        z0 = np.array([x0[j, 0] - 0.5, x0[j, 2] - 0.25, x0[j, 1] - 0.5, x0[j, 3] - 0.25])
        state, dh = np.zeros(2), np.zeros(2)
        for k in range(ITERATIONS):
            Js[k, j] = ex.cost(k, dh, z0)
            state, dh = law.mes_step(k, Js[k, j], state)
    return Js


def _delta(aa, bb):
    import casadi as ca

    return lambda t: ca.vertcat(aa[0] - bb[0] * ca.sin(0.01 * t), aa[1] - bb[1] * ca.cos(0.01 * t))


def _simulator_per_scenario(res, few: int) -> float:
    """Seconds per scenario of helper-2's Simulator (build + 100 iterations), from ``few`` scenarios."""
    import dataclasses

    sim_mod = importlib.import_module("esiac_sym.verify.simulate")
    base = res.spec.scenarios[0]
    a, b, x0 = draw(few, seed=7)
    t = time.perf_counter()
    for j in range(few):
        sc = dataclasses.replace(base, name=f"mc{j}", delta=_delta(a[j], b[j]), x0=tuple(x0[j]))
        sim_mod.Simulator(res, sc).run(ITERATIONS, progress=False)
    return (time.perf_counter() - t) / few


def run(quick: bool = False) -> Section:
    t_start = time.perf_counter()
    n = 200 if quick else 1000
    res = design_example()
    sec = Section(6, f"Monte Carlo verification: {n} scenarios x {ITERATIONS} iterations (time-varying example)",
                  method=__doc__.split("\n\n", 1)[1].replace("\n", " ").strip(),
                  reference=f"Target: under {TARGET_S:g} s for 1000 scenarios x 100 iterations, using both cores.")
    a, b, x0 = draw(n)
    jit_dir = tempfile.mkdtemp(prefix="esiac_bench_mc_")
    try:
        t = time.perf_counter()
        I = _integrator(res, jit_dir)
        build = time.perf_counter() - t
        step = res.mes.step
        import tracemalloc

        tracemalloc.start()
        t = time.perf_counter()
        J_thread = _learn(I, step, a, b, x0, "thread")
        t_thread = time.perf_counter() - t
        traced = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        _STATE.update(I=I, step=step, a=a, b=b, x0=x0)
        t = time.perf_counter()
        with mp.get_context("fork").Pool(2) as pool:
            parts = pool.map(_worker, [(0, n // 2), (n // 2, n)])
        J_proc = np.hstack(parts)
        t_proc = time.perf_counter() - t
        m = max(20, n // 10)
        t = time.perf_counter()
        _learn(I, step, a[:m], b[:m], x0[:m], "serial")
        t_serial = (time.perf_counter() - t) * n / m
        t = time.perf_counter()
        J_exact = _exact(a, b, x0)
        t_exact = time.perf_counter() - t
        few = 2 if quick else 4
        per_sim = _simulator_per_scenario(res, few)
    finally:
        shutil.rmtree(jit_dir, ignore_errors=True)
    err = lambda J: float(np.max(np.abs(J - J_exact) / np.abs(J_exact)))  # noqa: E731
    tab = Table(f"{n} scenarios x {ITERATIONS} iterations", ["how", "wall (s)", "per scenario", "max rel. J error "
                                                              "against the exact solution"])
    tab.rows += [
        ["integrator build + JIT compile (once)", f"{build:.2f}", "", ""],
        ["CasADi `map(n, \"thread\", 2)`", f"{t_thread:.1f}", f"{t_thread / n * 1e3:.1f} ms", f"{err(J_thread):.1e}"],
        ["2 forked processes, `map(n/2)` each", f"{t_proc:.1f}", f"{t_proc / n * 1e3:.1f} ms", f"{err(J_proc):.1e}"],
        [f"one core, `map(n)` (timed on {m}, scaled)", f"{t_serial:.1f}", f"{t_serial / n * 1e3:.1f} ms", ""],
        ["exact linear error dynamics (one core)", f"{t_exact:.1f}", f"{t_exact / n * 1e3:.2f} ms", "(reference)"],
        [f"helper-2's Simulator per scenario (timed on {few}, scaled)", f"{per_sim * n:.0f}",
         f"{per_sim * 1e3:.0f} ms", ""],
    ]
    sec.tables.append(tab)
    J_last = J_exact[-1]
    sec.tables.append(Table("What the scenarios show (exact J)", ["", "min", "median", "max"], [
        ["J at iteration 0", *(f"{v:.3g}" for v in np.percentile(J_exact[0], [0, 50, 100]))],
        ["J at iteration 99", *(f"{v:.3g}" for v in np.percentile(J_last, [0, 50, 100]))],
        ["J(99) / J(0)", *(f"{v:.3g}" for v in np.percentile(J_last / J_exact[0], [0, 50, 100]))],
    ]))
    best = min(t_thread, t_proc)
    scale = 1000 / n
    sec.verdicts.append(f"{n} x {ITERATIONS} in {best:.1f} s on both cores (threads {t_thread:.1f} s, processes "
                        f"{t_proc:.1f} s; one core {t_serial:.1f} s) plus {build:.2f} s to build once"
                        + (f"; scaled to 1000 scenarios {best * scale:.0f} s" if n != 1000 else "")
                        + f"; target < {TARGET_S:g} s: {verdict((best + build) * scale < TARGET_S)}; J within "
                        f"{max(err(J_thread), err(J_proc)):.1e} of the exact solution")
    sec.memory.append([f"Monte Carlo, {n} scenarios (threads)", "tracemalloc peak of the 100 iterations (NumPy "
                       "arrays of all scenarios; CasADi's work memory not traced)", fmt_bytes(traced)])
    sec.data = {"build": build, "thread": t_thread, "process": t_proc, "serial": t_serial, "exact": t_exact,
                "simulator_per_scenario": per_sim, "n": n, "err": [err(J_thread), err(J_proc)]}
    sec.seconds = time.perf_counter() - t_start
    return sec
