"""Section 3: the generated C against hand-written C, CasADi from Python and NumPy.

The time-varying example's Case 1 controller and MES step, each timed as

* the generated C (``esiac_sym.codegen.generate``, trigonometry simplified), and
  CasADi's plain code generation of the same graphs (``optimize=False``);
* the hand-written C of ``benchmarks/hand_case1.c``;
* at ``-O2`` and ``-O3 -march=native``, with gcc and clang, through the harness
  of :mod:`benchmarks.charness`;
* the design's ``casadi.Function`` called from Python with each argument type;
* :mod:`benchmarks.law` in NumPy, one call per point and vectorized over points.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from typing import Dict, List, Tuple

import numpy as np

from . import charness
from ._common import ROOT, Section, Table, fmt_time, median, timeit, verdict

__all__ = ["run", "design_example", "example_inputs", "write_generated", "OPTS"]

#: Optimization flag sets of the section.
OPTS = (("-O2", ["-O2"]), ("-O3 -march=native", ["-O3", "-march=native"]))
_NAME = "manipulator_time_varying"
_PLAIN = "plain_tv"
TARGET_RATIO = 1.3
#: Issue 13's target at gcc -O2.
TARGET_RATIO_13 = 1.05


def design_example(name: str = _NAME):
    import esiac_sym as es

    mf = es.load_model_file(os.path.join(ROOT, "examples", name + ".py"))
    return es.design(mf.system, mf.design)


def example_inputs(res, points: int, seed: int = 11) -> Dict[str, np.ndarray]:
    """Varied inputs: states over the domain, the reference at random times (a quarter off it), estimates."""
    rng = np.random.default_rng(seed)
    lo, hi = (np.asarray(b) for b in res.system.domain)
    x = lo + (hi - lo) * rng.random((points, lo.size))
    t = rng.uniform(0.0, 4.0, (1, points))
    yd = np.array(res.reference.generator.map(points)(t)).T
    yd[: points // 4] += rng.uniform(-0.5, 0.5, (points // 4, yd.shape[1]))
    dh = rng.uniform(-2.0, 2.0, (points, res.controller.n_params))
    k = np.floor(rng.uniform(0, 1000, (points, 1)))
    J = rng.uniform(0.0, 2.0, (points, 1))
    state = rng.uniform(-2.0, 2.0, (points, res.controller.n_params))
    return {"controller": np.hstack([x, yd, dh]), "mes_step": np.hstack([k, J, state]),
            "_x": x, "_yd": yd, "_dh": dh, "_k": k, "_J": J, "_state": state}


def write_generated(res, folder: str, optimize: bool, rename: str = None) -> str:
    """Generate ``res``'s C into ``folder`` (model name optionally replaced by ``rename`` everywhere)."""
    from esiac_sym.codegen import generate as codegen

    files = codegen.generate(res, "double", optimize=optimize)
    name = res.system.name
    os.makedirs(folder, exist_ok=True)
    for rel, text in files.items():
        if rename:
            rel, text = rel.replace(name, rename), text.replace(name, rename)
        with open(os.path.join(folder, rel), "w", encoding="utf-8") as fh:
            fh.write(text)
    return folder


def _variants(name_opt: str, name_plain: str) -> List[charness.Variant]:
    hand = ("void hand_controller(const double*, const double*, const double*, double*);\n"
            "void hand_mes_step(double, double, const double*, double*, double*);\n"
            "void hand_two_sincos(const double*, double*);\n")
    gv = charness.generated_variant
    return [
        charness.copy_variant("controller", 12),
        charness.Variant("hand", "controller", 12, 2, "hand_controller(in, in + 4, in + 10, out);", hand),
        charness.Variant("sincos", "controller", 12, 2, "hand_two_sincos(in, out);", hand),
        gv("generated", "controller", f"{name_opt}_controller", f"{name_opt}.h", (4, 6, 2), (2,)),
        gv("casadi_plain", "controller", f"{name_plain}_controller", f"{name_plain}.h", (4, 6, 2), (2,)),
        charness.Variant("mes_loop", "mes_step", 4, 1, "copy_input(in, out);"),
        charness.Variant("mes_hand", "mes_step", 4, 4, "hand_mes_step(in[0], in[1], in + 2, out, out + 2);", hand),
        gv("mes_generated", "mes_step", f"{name_opt}_mes_step", f"{name_opt}.h", (1, 1, 2), (2, 2)),
        gv("mes_casadi_plain", "mes_step", f"{name_plain}_mes_step", f"{name_plain}.h", (1, 1, 2), (2, 2)),
    ]


def _ops(res) -> Dict[str, int]:
    """Arithmetic operations (CasADi instructions other than input, output, constant) of each controller graph."""
    import casadi as ca

    from esiac_sym.codegen import generate as codegen, trig

    def count(f):
        return sum(1 for k in range(f.n_instructions())
                   if f.instruction_id(k) not in (ca.OP_INPUT, ca.OP_OUTPUT, ca.OP_CONST))

    opt = {g.role: g.function for g in codegen.c_functions(res)}
    plain = {g.role: g.function for g in codegen.c_functions(res, optimize=False)}
    return {"generated": count(opt["controller"]), "casadi_plain": count(plain["controller"]),
            "angles_generated": trig.trig_angles(opt["controller"]),
            "angles_plain": trig.trig_angles(plain["controller"]),
            "mes_generated": count(opt["mes_step"]), "mes_casadi_plain": count(plain["mes_step"])}


def _python_timings(res, inp, quick: bool) -> List[Tuple[str, float, str]]:
    """Per-call seconds of the CasADi Function from Python (each argument type) and of NumPy."""
    import casadi as ca

    from . import law

    f = res.controller.controller
    x, yd, dh = inp["_x"], inp["_yd"], inp["_dh"]
    P = x.shape[0]
    calls = 2000 if quick else 10000
    rows = []
    idx = iter(range(10 ** 9))

    def pick():
        j = next(idx) % P
        return x[j], yd[j], dh[j]

    def numpy_args():
        a, b, c = pick()
        return f(a, b, c)

    dms = [(ca.DM(x[j]), ca.DM(yd[j]), ca.DM(dh[j])) for j in range(min(P, 1000))]

    def dm_args():
        a, b, c = dms[next(idx) % len(dms)]
        return f(a, b, c)

    lists = [(x[j].tolist(), yd[j].tolist(), dh[j].tolist()) for j in range(min(P, 1000))]

    def list_args():
        a, b, c = lists[next(idx) % len(lists)]
        return f(a, b, c)

    def call_dm():
        a, b, c = dms[next(idx) % len(dms)]
        return f.call([a, b, c])

    buf, ev = f.buffer()
    ax, ayd, adh, au = np.zeros(4), np.zeros(6), np.zeros(2), np.zeros(2)
    for i, a in enumerate((ax, ayd, adh)):
        buf.set_arg(i, memoryview(a))
    buf.set_res(0, memoryview(au))

    def buffer_eval():
        a, b, c = pick()
        ax[:], ayd[:], adh[:] = a, b, c
        ev()
        return au

    def numpy_law():
        a, b, c = pick()
        return law.controller(a, b, c)

    for label, fn, how in (("CasADi Function, NumPy arrays", numpy_args, "f(x, yd, dh) -> DM"),
                           ("CasADi Function, DM", dm_args, "f(DM, DM, DM) -> DM"),
                           ("CasADi Function, lists", list_args, "f(list, list, list) -> DM"),
                           ("CasADi Function.call, DM", call_dm, "f.call([DM, DM, DM]) -> [DM]"),
                           ("CasADi Function.buffer", buffer_eval, "f.buffer(): memoryviews of NumPy arrays, in place"),
                           ("NumPy, one point per call", numpy_law, "benchmarks.law.controller")):
        fn()
        t, _ = timeit(fn, calls, 5)
        rows.append((label, t, how))
    # vectorized over the points: seconds per point
    n_batch = 100_000 if quick else 1_000_000
    reps = -(-n_batch // P)
    X, YD, DH = (np.tile(a.T, (1, reps))[:, :n_batch] for a in (x, yd, dh))
    fm = f.map(n_batch)
    t_map = median([_once(lambda: fm(X, YD, DH)) for _ in range(3)]) / n_batch
    t_np = median([_once(lambda: law.controller_batch(X, YD, DH)) for _ in range(3)]) / n_batch
    rows.append(("CasADi f.map(N), per point", t_map, f"one call over N = {n_batch:.0e} points (VM, serial)"))
    rows.append(("NumPy vectorized, per point", t_np, f"benchmarks.law.controller_batch over N = {n_batch:.0e} points"))
    return rows


def _once(fn) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def run(quick: bool = False) -> Section:
    """Run section 3 (and the code-size and stack figures of section 5 for the example)."""
    t_start = time.perf_counter()
    from esiac_sym.codegen import build as cbuild

    from . import law

    res = design_example()
    points = 1000
    calls = 200_000 if quick else 1_000_000
    runs = 3 if quick else 7
    inp = example_inputs(res, points)
    work = tempfile.mkdtemp(prefix="esiac_bench_c_")
    sec = Section(3, "Generated C: ns per call against hand-written C, CasADi from Python and NumPy",
                  method=(f"`benchmarks/charness.py`: {calls:.0e} calls per run, {runs} runs interleaved, "
                          f"inputs cycling through {points} random points (states over the domain, the reference at "
                          "random times, a quarter off it; k, J, MES states for the MES step); each function called "
                          "from another translation unit (no inlining, no LTO). Figures are medians of the runs, the "
                          "loop's own cost included (row `loop`) and also subtracted (`net`)."),
                  reference=("Issue 5 measured here: hand C about 21 ns per call, plain CasADi code generation about "
                             "32 ns (1.5x); CasADi from Python 8 to 36 us. Target: generated controller at most "
                             f"{TARGET_RATIO}x the hand-written C."))
    try:
        opt_dir = write_generated(res, os.path.join(work, "opt"), optimize=True)
        plain_dir = write_generated(res, os.path.join(work, "plain"), optimize=False, rename=_PLAIN)
        hand = os.path.join(os.path.dirname(os.path.abspath(__file__)), "hand_case1.c")
        sources = [os.path.join(opt_dir, f"{_NAME}.c"), os.path.join(plain_dir, f"{_PLAIN}.c"), hand]
        variants = _variants(_NAME, _PLAIN)
        builds = [(cc, olabel, flags) for cc in ("gcc", "clang") if shutil.which(cc) for olabel, flags in OPTS]
        if shutil.which("clang"):  # clang fuses sin and cos into sincos only when errno need not be set
            builds.append(("clang", "-O2 -fno-math-errno", ["-O2", "-fno-math-errno"]))
        table = Table("Controller and MES step, ns per call (median of runs; net = minus the loop's own cost)",
                      ["compiler", "flags", "hand C", "generated", "CasADi plain", "generated / hand",
                       "plain / hand", "loop", "2 sincos alone", "MES hand", "MES generated", "MES plain"])
        ratios = []
        max_diff = {}
        for cc, olabel, flags in builds:
            times, outs = charness.run_harness(os.path.join(work, f"{cc}{len(table.rows)}"), variants,
                                               {g: inp[g] for g in ("controller", "mes_step")}, sources,
                                               [opt_dir, plain_dir], cc, flags, points, calls, runs)
            m = {k: median(v) for k, v in times.items()}
            net = lambda k, loop="loop": m[k] - m[loop]  # noqa: E731
            r_gen, r_plain = m["generated"] / m["hand"], m["casadi_plain"] / m["hand"]
            r_gen_net = net("generated") / net("hand")
            ratios.append((cc, olabel, r_gen, r_gen_net))
            table.rows.append([cc, f"`{olabel}`", f"{m['hand']:.1f}", f"{m['generated']:.1f}",
                               f"{m['casadi_plain']:.1f}", f"{r_gen:.2f} (net {r_gen_net:.2f})",
                               f"{r_plain:.2f} (net {net('casadi_plain') / net('hand'):.2f})", f"{m['loop']:.1f}",
                               f"{m['sincos']:.1f}",
                               f"{m['mes_hand']:.1f}", f"{m['mes_generated']:.1f}", f"{m['mes_casadi_plain']:.1f}"])
            for a, b in (("generated", "hand"), ("casadi_plain", "hand"), ("mes_generated", "mes_hand"),
                         ("mes_casadi_plain", "mes_hand")):
                d = np.abs(outs[a] - outs[b]) / np.maximum(1.0, np.abs(outs[b]))
                max_diff[a] = max(max_diff.get(a, 0.0), float(d.max()))
        sec.tables.append(table)
        sc = [float(row[8]) / float(row[2]) for row in table.rows]
        sec.notes.append(f"Two libm sincos calls alone take {min(sc):.0%} to {max(sc):.0%} of the hand controller's "
                         "time here (column `2 sincos alone`): glibc's sincos dominates both codes, so the number of "
                         "angles decides the ratio, and the hand C costs more here than the issue's 21 ns reference "
                         "mostly through those two calls.")
        # against CasADi in Python and NumPy, at the same points
        f = res.controller.controller
        ref = np.array(f.map(points)(inp["_x"].T, inp["_yd"].T, inp["_dh"].T)).T
        npy = law.controller_batch(inp["_x"].T, inp["_yd"].T, inp["_dh"].T).T
        agree = Table("Agreement at the timed points (max |a - b| / max(1, |b|))",
                      ["a", "b", "controller", "MES step"])
        agree.rows.append(["generated C", "hand C", f"{max_diff['generated']:.1e}", f"{max_diff['mes_generated']:.1e}"])
        agree.rows.append(["CasADi plain C", "hand C", f"{max_diff['casadi_plain']:.1e}",
                           f"{max_diff['mes_casadi_plain']:.1e}"])
        agree.rows.append(["hand C", "CasADi Function", f"{_rel(outs['hand'], ref):.1e}", ""])
        agree.rows.append(["NumPy", "CasADi Function", f"{_rel(npy, ref):.1e}", ""])
        sec.tables.append(agree)
        ops = _ops(res)
        sec.tables.append(Table("What each controller computes", ["", "generated", "CasADi plain"], [
            ["arithmetic operations (CasADi instructions)", str(ops["generated"]), str(ops["casadi_plain"])],
            ["distinct sin/cos arguments (one sincos each)", str(ops["angles_generated"]), str(ops["angles_plain"])],
            ["MES step operations", str(ops["mes_generated"]), str(ops["mes_casadi_plain"])],
        ]))
        py = _python_timings(res, inp, quick)
        gcc_o2 = next((table.rows[i] for i, b in enumerate(builds) if b[0] == "gcc" and b[1] == "-O2"), None)
        hand_ns = float(gcc_o2[2]) * 1e-9 if gcc_o2 else float("nan")
        sec.tables.append(Table("The same controller from Python (per call) and vectorized (per point)",
                                ["implementation", "time", "x hand C (gcc -O2)", "how"],
                                [[lbl, fmt_time(t), f"{t / hand_ns:,.0f}", how] for lbl, t, how in py]))
        # section 5: memory of the generated code
        man = cbuild.read_manifest(opt_dir)
        su = charness.stack_usage(os.path.join(opt_dir, f"{_NAME}.c"), os.path.join(work, "su"), "gcc", ["-O2"],
                                  [opt_dir])
        su_hand = charness.stack_usage(hand, os.path.join(work, "su_hand"), "gcc", ["-O2"], [])
        import re

        from esiac_sym.codegen import generate as codegen

        for i, g in enumerate(codegen.c_functions(res)):  # the i-th function is CasADi's static casadi_f<i>
            sym, w = g.symbol, man["functions"][g.symbol]["work"]
            inner = sum(v for k, v in su.items() if re.search(rf"_casadi_f{i}(\.|$)", k))
            sec.memory.append([f"generated `{sym}`", "work arrays (sz_arg, sz_res pointers; sz_iw, sz_w)",
                               f"{w['sz_arg']}, {w['sz_res']}; {w['sz_iw']}, {w['sz_w']} "
                               f"({8 * (w['sz_arg'] + w['sz_res'] + w['sz_iw'] + w['sz_w'])} B)"])
            sec.memory.append([f"generated `{sym}`", "stack, gcc -O2 -fstack-usage (wrapper + casadi_f"
                               f"{i})", f"{su.get(sym, 0) + inner} B"])
        for sym in ("hand_controller", "hand_mes_step"):
            sec.memory.append([f"hand `{sym}`", "stack, gcc -O2 -fstack-usage", f"{su_hand.get(sym, 0)} B"])
        # verdicts
        for cc, olabel, r, rn in ratios:
            cause = ""
            if cc == "clang" and "math-errno" not in olabel and r > TARGET_RATIO:
                cause = (" (cause: with errno semantics clang calls sin and cos of each angle separately, 4 libm "
                         "calls where the hand code makes 2 sincos; `-fno-math-errno`, which the generated Makefile "
                         "and CMakeLists pass by default, lets it fuse them: see that row)")
            sec.verdicts.append(f"{cc} `{olabel}`: generated controller {r:.2f}x hand C (net of the loop "
                                f"{rn:.2f}x); target <= {TARGET_RATIO}x: {verdict(r <= TARGET_RATIO)}{cause}")
            if cc == "gcc" and olabel == "-O2":
                sec.verdicts.append(f"gcc `-O2`: generated controller {r:.2f}x hand C; issue 13 target <= "
                                    f"{TARGET_RATIO_13}x: {verdict(r <= TARGET_RATIO_13)} (two libm sincos calls are "
                                    "most of both; the ratio moves by a few per cent from run to run on this "
                                    "shared machine)")
        sec.data = {"ratios": ratios, "ops": ops, "python": [(a, b) for a, b, _ in py], "max_diff": max_diff}
    finally:
        shutil.rmtree(work, ignore_errors=True)
    sec.seconds = time.perf_counter() - t_start
    return sec


def _rel(a, b) -> float:
    return float((np.abs(a - b) / np.maximum(1.0, np.abs(b))).max())
