"""Section 11: a 7-joint arm from its URDF (issue 16), against the planar 6-link arm of section 2.

``examples/panda.py`` (``es.library.from_urdf`` of the Franka Panda) and a
model file of the planar 6-link arm with the same design choices (Case 1, the
default MES, LQR gains, a sigmoid reference) are designed by ``esiac-design
MODEL --out TMP --force`` in a child process (wall clock from spawn to exit:
process start to C written); the breakdown by stage comes from the same CLI in
``benchmarks/_driver.py pipeline``. Both generated controllers are compiled
(gcc -O2) and timed in one harness (:mod:`benchmarks.charness`), and their
operation counts are set against the recursive Newton-Euler inverse dynamics
each model carries (``URDFRobot.rnea``; the planar arm's ``_rnea``).
"""

from __future__ import annotations

import json
import math
import os
import shutil
import sys
import tempfile
import time

import numpy as np

from . import charness
from ._common import ROOT, Section, Table, design_once, median, run_child, verdict

__all__ = ["run", "TARGET_DESIGN_S", "TARGET_CALL_S"]

TARGET_DESIGN_S = 5.0
TARGET_CALL_S = 1e-6

_ARM6 = '''\
import casadi as ca
import esiac_sym as es
system = es.library.planar_manipulator(6, name="arm6").system
t = ca.SX.sym("t")
design = es.Design(reference=es.Reference.symbolic(t, ca.vertcat(*[0.2 / (1 + ca.exp(-t))] * 6)),
                   uncertainty=es.Case1(), cost=es.QuadraticCost(weights=[0.325] * 6))
'''


#: Serial chains of the robot-size table: from_urdf designs at most MAX_JOINTS = 64 (README, Trust).
CHAIN_JOINTS = (8, 16, 32, 64)


def _chain_urdf(joints: int) -> str:
    """A spatial serial chain: joint axes alternating z, y, links of 1 kg, 0.1 m apart (a robot of that size)."""
    body = ('<inertial><origin xyz="0.05 0 0"/><mass value="1"/>'
            '<inertia ixx="0.001" ixy="0" ixz="0" iyy="0.002" iyz="0" izz="0.002"/></inertial>')
    parts = ['<robot name="chain"><link name="l0"/>']
    for i in range(1, joints + 1):
        axis = "0 0 1" if i % 2 else "0 1 0"
        parts.append(f'<joint name="j{i}" type="revolute"><parent link="l{i - 1}"/><child link="l{i}"/>'
                     f'<origin xyz="0.1 0 0"/><axis xyz="{axis}"/>'
                     f'<limit lower="-1" upper="1" velocity="2" effort="10"/></joint><link name="l{i}">{body}</link>')
    return "".join(parts) + "</robot>\n"


def _chains(work: str, driver: str) -> Table:
    """The design process (wall) and its peak RSS (the driver's VmHWM) for serial chains of CHAIN_JOINTS joints."""
    tab = Table("Robot size: serial URDF chains, design process against the number of joints",
                ["joints", "design process (s)", "linearization (s)", "code generation (s)", "peak RSS (MiB)"])
    for n in CHAIN_JOINTS:
        urdf = os.path.join(work, f"chain{n}.urdf")
        with open(urdf, "w", encoding="utf-8") as fh:
            fh.write(_chain_urdf(n))
        model = os.path.join(work, f"chain{n}.py")
        with open(model, "w", encoding="utf-8") as fh:
            fh.write(f"import esiac_sym as es\nsystem = es.library.from_urdf({urdf!r}, name='chain{n}')\n")
        wall = design_once(model, os.path.join(work, f"chain{n}_out")).wall
        bd = run_child([sys.executable, driver, "pipeline", model, os.path.join(work, f"chain{n}_bd")])
        if bd.returncode != 0:
            raise RuntimeError(f"driver failed: {bd.stderr.strip()[-500:]}")
        child = json.loads(bd.stdout.strip().splitlines()[-1])
        st = child["stages"]
        tab.rows.append([str(n), f"{wall:.1f}", f"{st.get('linearization', math.nan):.1f}",
                         f"{st.get('code generation', math.nan):.1f}", f"{child['maxrss_kib'] / 1024:.0f}"])
    return tab


def _ops(f) -> int:
    import casadi as ca

    return sum(1 for k in range(f.n_instructions()) if f.instruction_id(k) not in (ca.OP_INPUT, ca.OP_OUTPUT,
                                                                                   ca.OP_CONST))


def _inputs(system, points: int, rng) -> np.ndarray:
    lo, up = (np.array(b) for b in system.domain)
    n = system.n // 2
    x = rng.uniform(lo, up, (points, 2 * n))
    yd = rng.uniform(-1.0, 1.0, (points, 3 * n))
    dh = rng.uniform(-1.0, 1.0, (points, n))
    return np.hstack([x, yd, dh])


def run(quick: bool = False) -> Section:
    import esiac_sym as es
    from esiac_sym.codegen import build as cbuild, generate as codegen
    from esiac_sym.library import nlink
    from esiac_sym.library.urdf import load_urdf

    t0 = time.perf_counter()
    reps = 2 if quick else 5
    points, calls, runs = 500, (50_000 if quick else 200_000), (3 if quick else 5)
    sec = Section(11, "A 7-joint arm from its URDF: the Franka Panda against the planar 6-link arm",
                  method=("`esiac-design MODEL --out TMP --force` in a child process, wall clock from spawn to exit "
                          f"(process start to C written), median of {reps}, for `examples/panda.py` "
                          "(`es.library.from_urdf(\"urdf/panda.urdf\", tip=\"panda_hand\")`: 7 joints, the fingers "
                          "locked) and for a model file of `es.library.planar_manipulator(6)` with the same design "
                          "choices (Case 1, default MES, LQR gains, sigmoid reference); the stages from "
                          "`benchmarks/_driver.py pipeline`. Both generated controllers compiled with gcc -O2 and "
                          f"timed in one harness: {calls:.0e} calls per run, {runs} runs, inputs cycling through "
                          f"{points} random points of each domain; medians. Operations: CasADi instructions other "
                          "than inputs, outputs and constants, of the generated controller and of each model's "
                          "recursive Newton-Euler tau(q, q', q''). Robot size: `esiac-design` (one run, wall "
                          "clock) and the driver's stages and peak RSS for spatial serial chains of "
                          f"{', '.join(map(str, CHAIN_JOINTS))} joints (axes alternating z and y, 1 kg links "
                          "0.1 m apart; Case 1 and every default), the largest being from_urdf's limit "
                          "(`MAX_JOINTS`)."),
                  reference=(f"Targets (issue 16): the URDF arm designed in at most {TARGET_DESIGN_S:g} s, its "
                             f"controller at most {TARGET_CALL_S * 1e9:.0f} ns per call (gcc -O2)."))
    work = tempfile.mkdtemp(prefix="esiac_bench_urdf_")
    driver = os.path.join(os.path.dirname(os.path.abspath(__file__)), "_driver.py")
    rng = np.random.default_rng(16)
    try:
        arm6_model = os.path.join(work, "arm6.py")
        with open(arm6_model, "w", encoding="utf-8") as fh:
            fh.write(_ARM6)
        models = {"panda": os.path.join(ROOT, "examples", "panda.py"), "arm6": arm6_model}
        rec = {}
        for name, model in models.items():
            out = os.path.join(work, name)
            walls = []
            for _ in range(reps):
                walls.append(design_once(model, out).wall)
            bd = run_child([sys.executable, driver, "pipeline", model, os.path.join(work, name + "_bd")])
            if bd.returncode != 0:
                raise RuntimeError(f"driver failed: {bd.stderr.strip()[-500:]}")
            child_rec = json.loads(bd.stdout.strip().splitlines()[-1])
            stages = child_rec["stages"]
            mf = es.load_model_file(model)
            res = es.design(mf.system, mf.design)
            gen = {g.role: g.function for g in codegen.c_functions(res)}["controller"]
            # peak RSS from the driver's own VmHWM: wait4's ru_maxrss of a child forked from this (by now large)
            # process counts the parent's memory copied before the exec
            rec[name] = {"wall": median(walls), "walls": walls, "rss": child_rec["maxrss_kib"], "stages": stages,
                         "out": out,
                         "system": mf.system, "ops": _ops(gen), "n": mf.system.n // 2}
        panda = load_urdf(os.path.join(ROOT, "examples", "urdf", "panda.urdf"), tip="panda_hand")
        rec["panda"]["rnea_ops"] = _ops(panda.rnea)
        import casadi as ca

        q, dq, w = (ca.SX.sym(s, 6) for s in ("q", "dq", "w"))
        rod = np.full(6, 1.0)
        tau6 = nlink._rnea(q, dq, w, rod, rod, rod / 2, rod / 12, 9.8)  # planar_manipulator(6)'s uniform rods
        rec["arm6"]["rnea_ops"] = _ops(ca.Function("rnea6", [q, dq, w], [tau6]))
        variants, srcs, incs, inputs = [], [], [], {}
        for name in ("panda", "arm6"):
            n, out = rec[name]["n"], rec[name]["out"]
            variants.append(charness.generated_variant(name, name, f"{name}_controller", f"{name}.h",
                                                       (2 * n, 3 * n, n), (n,)))
            srcs.append(os.path.join(out, f"{name}.c"))
            incs.append(out)
            inputs[name] = _inputs(rec[name]["system"], points, rng)
        variants.insert(0, charness.copy_variant("panda", 6 * rec["panda"]["n"]))
        times, _ = charness.run_harness(os.path.join(work, "harness"), variants, inputs, srcs, incs, "gcc", ["-O2"],
                                        points, calls, runs)
        for name in ("panda", "arm6"):
            rec[name]["ns"] = median(times[name])
            t = time.perf_counter()
            cbuild.compile_sources([srcs[0 if name == "panda" else 1]], os.path.join(work, f"{name}.o"), "gcc",
                                   ["-O2"], [rec[name]["out"]], compile_only=True)
            rec[name]["compile_s"] = time.perf_counter() - t
        loop_ns = median(times["loop"])
        chains = _chains(work, driver)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    tab = Table("Design and controller", ["model", "joints", "design process (s)", "model file (s)",
                                          "linearization (s)", "code generation (s)", "peak RSS (MiB)",
                                          "controller ops", "RNEA ops", "controller / RNEA", "compile -O2 (s)",
                                          "controller ns/call"])
    for name, label in (("panda", "Panda (URDF, `examples/panda.py`)"), ("arm6", "planar 6-link (section 2)")):
        r = rec[name]
        st = r["stages"]
        tab.rows.append([label, str(r["n"]), f"{r['wall']:.2f}", f"{st.get('model file', math.nan):.2f}",
                         f"{st.get('linearization', math.nan):.2f}", f"{st.get('code generation', math.nan):.2f}",
                         f"{r['rss'] / 1024:.0f}", str(r["ops"]), str(r["rnea_ops"]),
                         f"{r['ops'] / r['rnea_ops']:.2f}", f"{r['compile_s']:.2f}", f"{r['ns']:.0f}"])
    sec.tables.append(tab)
    sec.tables.append(chains)
    p, a = rec["panda"], rec["arm6"]
    sec.notes.append(f"The harness loop alone (copying an input) takes {loop_ns:.1f} ns per call. The controller is "
                     "u = H (v - rho) + C q' + G evaluated by one recursive Newton-Euler pass with w = v - rho "
                     "(Case 1: rho = delta_hat), so its operations are the RNEA's plus the reference error, the "
                     "gains and the robust term. The Panda's RNEA is larger per joint than the planar arm's: "
                     "3-D spatial transforms with full 3 x 3 link inertias and joint frames rotated by rpy, where "
                     "the planar arm needs one sin/cos pair and a 2-D cross product per link.")
    sec.verdicts.append(f"Panda (7 joints, URDF) designed (process start to C written) in {p['wall']:.2f} s; target "
                        f"<= {TARGET_DESIGN_S:g} s: {verdict(p['wall'] <= TARGET_DESIGN_S)} (planar 6-link: "
                        f"{a['wall']:.2f} s)")
    sec.verdicts.append(f"Panda controller {p['ns']:.0f} ns per call (gcc -O2); target <= {TARGET_CALL_S * 1e9:.0f} "
                        f"ns: {verdict(p['ns'] * 1e-9 <= TARGET_CALL_S)} (planar 6-link: {a['ns']:.0f} ns; "
                        f"{p['ops']} operations against its RNEA's {p['rnea_ops']}, {a['ops']} against "
                        f"{a['rnea_ops']})")
    sec.memory.append(["panda: design process", "peak RSS (VmHWM of the design process)", f"{p['rss'] / 1024:.0f} MiB"])
    sec.data = {k: {kk: vv for kk, vv in v.items() if kk not in ("system", "out")} for k, v in rec.items()}
    sec.seconds = time.perf_counter() - t0
    return sec
