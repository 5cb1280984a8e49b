"""Section 4: closed-loop verification speed, 100 MES iterations of each manipulator example.

* helper-2's simulator (:mod:`esiac_sym.verify.simulate`) on the example's ``paper``
  scenario, with the integrator the scenario chooses, and with CVODES at the
  IntegratorSpec's default tolerances;
* ``scipy.integrate.solve_ivp`` LSODA and RK45 with the NumPy right-hand side
  of :mod:`benchmarks.law` at the same tolerances, the same MES loop around it;
* for the time-varying example, the exact solution (:class:`benchmarks.law.ExactCase1`):
  the accuracy reference of every J sequence and the lower bound on time.

The state-dependent example's sign law has no closed form: its reference is
the simulator's own run, and the scipy methods, which chatter on the sign,
run as many cycles as fit in a wall-time budget (per-cycle time extrapolated
to 100, and said so).
"""

from __future__ import annotations

import dataclasses
import importlib
import time
import tracemalloc
from typing import Callable, List, Tuple

import numpy as np

from . import law
from ._common import EXAMPLES, Section, Table, fmt_bytes, median, verdict
from .ccode import design_example

__all__ = ["run", "TARGET_S", "TARGET_SPEEDUP", "RTOL_J"]

TARGET_S = 0.1
TARGET_SPEEDUP = 10.0
RTOL_J = 1e-6
#: Issue 13: the time-varying example's 100 iterations within this factor of the exact solution's time.
TARGET_EXACT_RATIO = 15.0
ITERATIONS = 100


def _simulator(res, scenario, runs: int, iterations: int = ITERATIONS, **options) -> dict:
    sim_mod = importlib.import_module("esiac_sym.verify.simulate")
    t = time.perf_counter()
    sim = sim_mod.Simulator(res, scenario, **options)
    build = time.perf_counter() - t
    times, J = [], None
    peak = 0
    for i in range(runs):  # timed without tracemalloc (it slows every allocation: 2.5x on this loop)
        t = time.perf_counter()
        r = sim.run(iterations, progress=False)
        times.append(time.perf_counter() - t)
        if r.fault is not None:
            raise RuntimeError(f"simulator fault: {r.fault}")
        J = r.J
    tracemalloc.start()  # one more run for the peak memory
    sim.run(iterations, progress=False)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    info = sim.info
    how = f"{info.method} ({info.plugin})" + (f", step {info.step:.3g} s" if info.step else "") + \
        (f", rtol {scenario.integrator.rtol:g}, atol {scenario.integrator.atol:g}"
         if info.method in ("cvodes", "rk45") else "") + \
        (", JIT-compiled" if info.jit else ", CasADi VM")
    return {"build": build, "run": median(times), "runs": times, "J": J, "peak": peak, "how": how,
            "info_step": info.step, "iterations": iterations}


def _cycle_floor(res, scenario, calls: int = 300) -> float:
    """Seconds per call of the scenario's compiled cycle alone (evaluated in place: no MES, no Python work)."""
    sim = importlib.import_module("esiac_sym.verify.simulate").Simulator(res, scenario)
    sim.cycle(0, np.zeros(sim.cl.n_params))  # binds the buffers
    best = float("inf")
    for _ in range(5):
        t = time.perf_counter()
        for _ in range(calls):
            sim._eval()
        best = min(best, (time.perf_counter() - t) / calls)
    return best


class _OverBudget(Exception):
    """The wall-time budget of a scipy run ran out inside a cycle."""


def _scipy(rhs_of: Callable, mes_step: Callable, x0: np.ndarray, method: str, rtol: float, atol: float,
           budget_s: float) -> dict:
    from scipy.integrate import solve_ivp

    state, dh = np.zeros(2), np.zeros(2)
    Js, t_start = [], time.perf_counter()
    t_done = t_start
    deadline = t_start + budget_s
    calls = [0]

    def guarded(f):
        def rhs(t, y):
            calls[0] += 1
            if calls[0] % 2000 == 0 and time.perf_counter() > deadline:
                raise _OverBudget
            return f(t, y)
        return rhs

    cut = False
    tracemalloc.start()
    try:
        for k in range(ITERATIONS):
            s = solve_ivp(guarded(rhs_of(dh, k)), (0.0, law.T_F), np.r_[x0, 0.0], method=method, rtol=rtol,
                          atol=atol)
            if s.status != 0:
                raise RuntimeError(f"solve_ivp {method} failed at cycle {k}: {s.message}")
            Js.append(float(s.y[4, -1]))
            t_done = time.perf_counter()
            state, dh = mes_step(k, Js[-1], state)
            if t_done > deadline:
                break
    except _OverBudget:
        cut = True
    wall = time.perf_counter() - t_start
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    done = len(Js)
    # per cycle from the completed cycles; none completed: the budget itself, a lower bound
    per_cycle = (t_done - t_start) / done if done else wall
    return {"run": per_cycle * ITERATIONS, "measured": wall, "cycles": done, "cut": cut, "J": np.array(Js),
            "peak": peak, "nfev": calls[0], "how": f"solve_ivp {method}, NumPy RHS, rtol {rtol:g}, atol {atol:g}"}


def _per_call(fn, n: int) -> float:
    t = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t) / n


def _x0(res, scenario) -> np.ndarray:
    """The cycle's initial state as the simulator computes it (``x0='reference'``)."""
    sim_mod = importlib.import_module("esiac_sym.verify.simulate")
    return np.asarray(sim_mod.build_closed_loop(res, scenario).x0, dtype=float)


def _rel(J, ref) -> float:
    n = min(len(J), len(ref))
    return float(np.max(np.abs(J[:n] - ref[:n]) / np.abs(ref[:n])))


def run(quick: bool = False) -> Section:
    t0 = time.perf_counter()
    from esiac_sym.verify.scenario import IntegratorSpec

    runs = 2 if quick else 3
    budget = 8.0 if quick else 25.0
    sec = Section(4, "Closed-loop verification: 100 MES iterations, the full loop",
                  method=("The example's `paper` scenario (true Delta as stated in the example file, x0 on the "
                          "reference), 100 iterations of t_f = 4 s: helper-2's `Simulator` (build once: closed loop, "
                          f"integrator, JIT compile; then `run(100)`, median of {runs}) with the scenario's integrator "
                          "and with CVODES at the IntegratorSpec defaults (rtol 1e-8, atol 1e-10); "
                          "`scipy.integrate.solve_ivp` LSODA and RK45 with the NumPy right-hand side of "
                          "`benchmarks/law.py` at the same tolerances, the same MES around it. Peak memory: "
                          "tracemalloc over the run (Python and NumPy allocations; CasADi's C++ heap is not traced)."),
                  reference=("Issue 5 measured here for the time-varying example: CVODES through CasADi 0.05 s, "
                             "LSODA with NumPy 0.58 s, RK45 1.6 s, the matrix exponential about 6 ms. Target: at most "
                             f"{TARGET_S:g} s for the time-varying example and at least {TARGET_SPEEDUP:g}x faster "
                             f"than LSODA; J sequences agree to {RTOL_J:g} relative."))
    for name in EXAMPLES:
        mf_res = design_example(name)

        scenario = mf_res.spec.scenarios[0]
        x0 = _x0(mf_res, scenario)
        rows: List[Tuple[str, dict]] = []
        sim = _simulator(mf_res, scenario, runs)
        rows.append(("simulator, scenario's integrator", sim))
        if sim["how"].endswith("JIT-compiled"):
            few = ITERATIONS if (sim["info_step"] or 1.0) >= 1e-3 else 3
            vm = _simulator(mf_res, scenario, 1, iterations=few, jit=False)
            if few < ITERATIONS:
                vm.update(cycles=few, measured=vm["run"], run=vm["run"] * ITERATIONS / few)
            rows.append(("simulator, same, not compiled", vm))
        spec = scenario.integrator
        cv = dataclasses.replace(scenario, integrator=IntegratorSpec(method="cvodes", samples=spec.samples))
        try:
            rows.append(("simulator, CVODES", _simulator(mf_res, cv, runs)))
        except RuntimeError as exc:  # the exact sign stalls CVODES: reported, not fatal
            sec.notes.append(f"{name}: the simulator with CVODES failed ({exc}); the sign law needs fixed steps.")
        if name == "manipulator_time_varying":
            rhs_of, step = (lambda dh, k: law.closed_loop_rhs(dh, k * law.T_F)), law.mes_step
        else:
            rhs_of, step = (lambda dh, k: law.sd_closed_loop_rhs(dh)), law.sd_mes_step
        for method in ("LSODA", "RK45"):
            rows.append((f"scipy {method}", _scipy(rhs_of, step, x0, method, 1e-8, 1e-10, budget)))
        if name == "manipulator_time_varying":
            ex_times = []
            for _ in range(5):
                t = time.perf_counter()
                ex = law.ExactCase1()
                J_ex, _ = law.learning_run(lambda k, dh: ex.cost(k, dh), ITERATIONS)
                ex_times.append(time.perf_counter() - t)
            ref, ref_name = J_ex, "exact (matrix exponential)"
            rows.append(("exact: matrix exponential", {"run": median(ex_times), "build": 0.0, "J": J_ex, "peak": 0,
                                                        "how": "benchmarks.law.ExactCase1: one expm, 100 quadratic "
                                                               "forms"}))
        else:
            ref, ref_name = sim["J"], "the simulator's own run"
        lsoda = next(r for lbl, r in rows if lbl == "scipy LSODA")
        lsoda_s = lsoda["measured"] if lsoda.get("cut") else lsoda["run"]
        tab = Table(f"{name}: 100 iterations (J compared with {ref_name})",
                    ["method", "how", "build (s)", "100 iterations (s)", "x faster than LSODA",
                     f"max rel. J error", "peak traced memory"])
        for label, r in rows:
            cycles, cut = r.get("cycles", ITERATIONS), r.get("cut", False)
            run_s = r["measured"] if cut else r["run"]
            note = "" if cycles == ITERATIONS else \
                (f" (cycle {cycles} unfinished after {r['measured']:.1f} s in all, {r['nfev']} RHS calls; "
                 f"{cycles} done)") if cut else f" (extrapolated from {cycles} cycles in {r['measured']:.1f} s)"

            err = _rel(r["J"], ref)
            tab.rows.append([label, r["how"], f"{r.get('build', 0.0):.3f}" if "build" in r else "",
                             ("> " if cut else "") + f"{run_s:.3f}{note}",
                             ("> " if lsoda.get("cut") and not cut else "") + f"{lsoda_s / run_s:.1f}"
                             if not (cut and lsoda.get("cut")) else "",
                             f"{err:.1e}" + ("" if err <= RTOL_J or label.startswith("exact") else " (**> 1e-6**)"),
                             fmt_bytes(r["peak"]) if r["peak"] else ""])
            if r["peak"]:
                done = r.get("iterations", r.get("cycles", ITERATIONS))
                sec.memory.append([f"{name}: {label}", f"tracemalloc peak of the {done} iterations run",
                                   fmt_bytes(r["peak"])])
        sec.tables.append(tab)
        sec.data[name] = {lbl: {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in r.items()}
                          for lbl, r in rows}
        if name == "manipulator_time_varying":
            f = rhs_of(np.zeros(2), 0)
            y = np.r_[x0, 0.0]
            t_rhs = min(_per_call(lambda: f(0.3, y), 5000) for _ in range(3))
            sec.notes.append(f"{name}: LSODA made {lsoda['nfev']:,} right-hand-side calls of {t_rhs * 1e6:.1f} us "
                             f"each ({lsoda['nfev'] * t_rhs:.2f} s of its {lsoda_s:.2f} s); the rest is solve_ivp's "
                             "per-step Python overhead. Against the issue's LSODA reference of 0.58 s (measured "
                             f"elsewhere, tolerances not stated) the simulator's {sim['run']:.3f} s would be "
                             f"{0.58 / sim['run']:.1f}x.")
            ok_t, speed = sim["run"] <= TARGET_S, lsoda_s / sim["run"]
            sec.verdicts.append(f"{name}: simulator {sim['run']:.3f} s for 100 iterations (plus {sim['build']:.2f} s "
                                f"to build and compile once); target <= {TARGET_S:g} s: {verdict(ok_t)}; "
                                f"{speed:.1f}x faster than LSODA (target >= {TARGET_SPEEDUP:g}x): "
                                f"{verdict(speed >= TARGET_SPEEDUP)}; J within {_rel(sim['J'], ref):.1e} of the exact "
                                f"solution: {verdict(_rel(sim['J'], ref) <= RTOL_J)}; the exact solution itself "
                                f"takes {rows[-1][1]['run'] * 1e3:.1f} ms")
            exact_s = rows[-1][1]["run"]
            floor = _cycle_floor(mf_res, scenario)
            ok = sim["run"] <= TARGET_EXACT_RATIO * exact_s
            sec.verdicts.append(f"{name}: simulator {sim['run']:.3f} s for 100 iterations, {sim['run'] / exact_s:.1f}x "
                                f"the exact solution's {exact_s * 1e3:.1f} ms; issue 13 target within "
                                f"{TARGET_EXACT_RATIO:g}x: {verdict(ok)}"
                                + ("" if ok else f" (cause: the compiled cycle alone, 400 RK4 steps of the closed "
                                   f"loop at the scenario's step 0.01 s with no MES and no Python, takes "
                                   f"{floor * 1e3:.3f} ms per iteration, {100 * floor / exact_s:.1f}x the exact "
                                   "solution's whole run per iteration: the target is below the integrator's own "
                                   "floor at this step)"))
            cv_row = next((r for lbl, r in rows if lbl == "simulator, CVODES"), None)
            sec.verdicts.append(f"{name}: counting the one-time build, {sim['build'] + sim['run']:.2f} s against the "
                                f"{TARGET_S:g} s target: {verdict(sim['build'] + sim['run'] <= TARGET_S)} (the build "
                                "compiles the closed loop with gcc, once per scenario"
                                + (f"; CVODES without compiling takes {cv_row['build'] + cv_row['run']:.2f} s "
                                   "build included" if cv_row else "") + ")")
        else:
            speed = lsoda_s / sim["run"]
            if sim["info_step"] and sim["info_step"] < 1e-3:
                steps = law.T_F / sim["info_step"]
                sec.notes.append(f"Speed problem of the simulator (reported to helper-2 and the lead): {name} takes "
                                 f"{sim['run']:.1f} s for 100 iterations because its fixed RK4 step is "
                                 f"{sim['info_step']:.3g} s ({steps:,.0f} steps per cycle), half the explicit "
                                 "stability limit of the robust term's |G|^2 gain; the loop is stiff only through "
                                 "that term, which is linear in z, so a linearly implicit fixed step (Rosenbrock "
                                 "or IMEX on w |G|^2) could take steps set by accuracy instead.")
            if lsoda.get("cut"):
                sec.verdicts.append(f"{name}: simulator {sim['run']:.2f} s for 100 iterations ({sim['how']}); LSODA "
                                    f"did not finish cycle {lsoda['cycles']} within {lsoda['measured']:.0f} s (the "
                                    "exact sign chatters once delta_hat != 0), so the simulator is more than "
                                    f"{speed:.1f}x faster: the 10x target can be neither met nor missed on this "
                                    "budget")
            else:
                sec.verdicts.append(f"{name}: simulator {sim['run']:.2f} s for 100 iterations ({sim['how']}); "
                                    f"{speed:.1f}x faster than LSODA (target >= {TARGET_SPEEDUP:g}x): "
                                    f"{verdict(speed >= TARGET_SPEEDUP)}")
    sec.seconds = time.perf_counter() - t0
    return sec
