"""Section 7: the stiff loop at its own time scale (issue 13, target 2).

The state-dependent example's eq. ``case2`` with ``L = G`` and the exact ``sign``: 100 learning iterations of
the ``paper`` and ``at_rest`` scenarios with

* fixed-step RK4 below the explicit stability limit (the simulator's choice before issue 13);
* the plain set-valued implicit Euler step (order 1; Acary and Brogliato 2010) at a step that its own
  step-halving shows comparable to RK4's accuracy;
* ``implicit_sign``: that step extrapolated to order 4 over each sample interval (the simulator's default now).

Accuracy is the distance from the limit of vanishing step (the Filippov solution), estimated by
``implicit_sign`` with a quarter of its macro-step and checked against RK4 at an eighth of its step on the
smooth first cycle: the relative ``J`` difference on cycles 0, 1, 8, 50 and 99 of the reference run, each method
run on the reference's estimates. Speed is the full run (MES included) of 100 iterations, median of 3.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import tempfile
import time

import numpy as np

from ._common import Section, Table, median, verdict
from .ccode import design_example

__all__ = ["run", "TARGET_SPEEDUP"]

TARGET_SPEEDUP = 10.0
ITERATIONS = 100
CHECK = (0, 1, 8, 50, 99)


def _stiff_fn(sim, H, order):
    """A cycle function of :mod:`esiac_sym.verify.stiff` on ``sim``'s closed loop (for the order-1 variant)."""
    from esiac_sym.verify import stiff

    cl = sim.cl
    h0 = stiff.H0_FRACTION / sim.info.rho
    fn, steps = stiff.cycle_function(cl.switched, len(cl.x0), sim.result.system.m, cl.n_params, sim.tau, H, h0,
                                     order=order)
    from esiac_sym.codegen import compile_cache as jit

    compiled, _, _ = jit.compile_function(fn, shutil.which("gcc") or "cc")  # as the simulator compiles its loops
    fn = compiled if compiled is not None else fn
    return fn, steps


def run(quick: bool = False) -> Section:
    t0 = time.perf_counter()
    sec = Section(7, "The stiff loop at its own time scale (issue 13, target 2)",
                  "the state-dependent example's `paper` and `at_rest` scenarios (eq. case2, L = G, exact sign), "
                  f"{ITERATIONS} iterations with the design's MES; each method's J on cycles {list(CHECK)} "
                  "recomputed with the reference run's estimates.",
                  "the Filippov solution, estimated by `implicit_sign` at a quarter of its macro-step; RK4 at an "
                  "eighth of its default step on cycle 0 (smooth) as the independent check. Target: 100 iterations "
                  f"at least {TARGET_SPEEDUP:g}x faster than RK4 at equal or better accuracy.")
    cache = tempfile.mkdtemp(prefix="esiac_bench_cache_")  # an empty compile cache: the builds compile
    old_cache = os.environ.get("ESIAC_CACHE_DIR")
    os.environ["ESIAC_CACHE_DIR"] = cache
    try:
        _sections(sec, quick)
    finally:
        if old_cache is None:
            os.environ.pop("ESIAC_CACHE_DIR", None)
        else:
            os.environ["ESIAC_CACHE_DIR"] = old_cache
        shutil.rmtree(cache, ignore_errors=True)
    sec.seconds = time.perf_counter() - t0
    return sec


def _sections(sec: Section, quick: bool) -> None:
    from esiac_sym.verify.scenario import IntegratorSpec
    from esiac_sym.verify.simulate import Simulator

    res = design_example("manipulator_state_dependent")
    reps = 1 if quick else 3
    for name in ("paper", "at_rest"):
        scen = next(s for s in res.spec.scenarios if s.name == name)
        t = time.perf_counter()
        default = Simulator(res, scen)  # the first build of this loop: compiled (the cache is empty)
        imp_build = time.perf_counter() - t
        dt = float(default.tau[1] - default.tau[0])
        ref_sim = Simulator(res, scen, step=dt / 4)
        ref = ref_sim.run(ITERATIONS, progress=False)
        dh = ref.delta_hat
        Jref = {k: ref.J[k] for k in CHECK}
        rk4_spec = dataclasses.replace(scen, integrator=IntegratorSpec(method="rk4"))
        t = time.perf_counter()
        rk4 = Simulator(res, rk4_spec)
        rk4_build = time.perf_counter() - t
        fine = Simulator(res, rk4_spec, step=rk4.info.step / 8)
        J_fine0 = fine.cycle(0, dh[0])[1]
        rows = []

        def measure(label, how, cycle, full_run, build):
            times = []
            for _ in range(reps):
                t = time.perf_counter()
                full_run()
                times.append(time.perf_counter() - t)
            err = max(abs(cycle(k, dh[k]) - Jref[k]) / abs(Jref[k]) for k in CHECK)
            rows.append((label, how, build, median(times), err))

        measure("rk4 (before issue 13)", f"fixed step {rk4.info.step:.3g} s, compiled",
                lambda k, d: rk4.cycle(k, d)[1], lambda: rk4.run(ITERATIONS, progress=False), rk4_build)
        for H in (2.5e-4, 1e-4):
            t = time.perf_counter()
            fn, steps = _stiff_fn(default, H, 1)
            b = time.perf_counter() - t
            x0 = np.concatenate([default.cl.x0, [0.0, 0.0]])

            def cyc(k, d, fn=fn):
                return float(np.array(fn(x0, np.zeros(0), np.concatenate([d, [k * default.cl.t_f, 0.0]])))[-2, -1])

            measure(f"implicit Euler, set-valued sign (order 1), step {H:g} s", f"{steps} steps per cycle, compiled",
                    cyc, lambda cyc=cyc: [cyc(k, dh[k]) for k in range(ITERATIONS)], b)
        imp = default
        measure("implicit_sign (default now)", f"order {dict(imp.info.options)['order']}, macro-step "
                f"{imp.info.step:g} s, {dict(imp.info.options)['steps_per_cycle']} macro-steps, compiled",
                lambda k, d: imp.cycle(k, d)[1], lambda: imp.run(ITERATIONS, progress=False), imp_build)
        base = rows[0]
        tab = Table(f"manipulator_state_dependent `{name}`: {ITERATIONS} iterations",
                    ["method", "how", "build (s)", f"{ITERATIONS} iterations (s)", "x faster than RK4",
                     "max rel. J distance from the Filippov limit"])
        for label, how, b, s, err in rows:
            tab.rows.append([label, how, f"{b:.2f}", f"{s:.3f}", f"{base[3] / s:.1f}", f"{err:.1e}"])
        sec.tables.append(tab)
        best = rows[-1]
        speed = base[3] / best[3]
        sec.verdicts.append(f"manipulator_state_dependent `{name}`: implicit_sign {best[3]:.3f} s for "
                            f"{ITERATIONS} iterations against RK4's {base[3]:.2f} s, {speed:.1f}x (target >= "
                            f"{TARGET_SPEEDUP:g}x): {verdict(speed >= TARGET_SPEEDUP)}; J within {best[4]:.1e} of "
                            f"the Filippov limit against RK4's {base[4]:.1e}: "
                            f"{verdict(best[4] <= base[4])}")
        sec.notes.append(f"`{name}`: cycle 0 (estimate 0, no switching term) by RK4 at {rk4.info.step / 8:.3g} s: "
                         f"J = {J_fine0:.10g}, the reference {Jref[0]:.10g} (relative "
                         f"{abs(J_fine0 - Jref[0]) / abs(J_fine0):.1e}).")
        sec.data[name] = {lbl: {"build": b, "run": s, "err": e} for lbl, _, b, s, e in rows}
    sec.notes.append("The plain implicit Euler converges to the same limit but only at first order: at the steps "
                     "shown it is either less accurate or slower than the extrapolated step; the extrapolation is "
                     "what lets the step follow the loop's slow time scale (the sample interval) instead of the "
                     "stiff mode's. Builds are measured with an empty compile cache (each compiles its loop once).")
