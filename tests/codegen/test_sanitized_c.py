"""The generated C under stress (issue 6): sanitizers, valgrind, non-finite inputs, stack use.

Every function of a generated folder is called by a small C driver (tests/stress_driver.c, its table
written from manifest.json) on random, edge (zeros of both signs, domain corners, huge 1e300 / 1e30f,
tiny and subnormal, the largest finite) and non-finite (NaN, +-Inf) inputs, through the CasADi entry
point with exact-size heap arrays (ASan redzones on every array, work arrays once zeroed and once
NaN-filled), through the plain-array ``_eval`` wrapper, with NULL inputs and with NULL outputs.
Builds: both examples and a generic model whose decoupling matrix becomes singular outside its
domain, double and float, gcc and clang, ``-fsanitize=address,undefined,float-cast-overflow
-fno-sanitize-recover=all``; the same driver and ``example_<name>`` under valgrind.

What the functions return for non-finite inputs is checked against CasADi's own evaluation of the
design (an independent evaluator of the same expressions), and against the structural dependencies
of each output on each input.
"""

from __future__ import annotations

import os
import platform
import shutil
import subprocess
from concurrent.futures import ThreadPoolExecutor

import casadi as ca
import numpy as np
import pytest

import esiac_sym as es
from esiac_sym.codegen import build as cbuild, generate as codegen
from esiac_sym.artifacts import write_folder

import cdriver as cd

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
EXAMPLES = ("manipulator_state_dependent", "manipulator_time_varying")
SINGULAR = "skew"
COMPILERS = tuple(cc for cc in ("gcc", "clang") if cd.need(cc) and cd.sanitizers_work(cc))
if os.environ.get("CI") and COMPILERS != ("gcc", "clang"):
    raise RuntimeError("CI needs gcc and clang with their sanitizer runtimes (clang: libclang-rt-14-dev)")
BUILDS = [(m, real, cc) for m in EXAMPLES for real in codegen.REALS for cc in COMPILERS] + \
         [(SINGULAR, "double", cc) for cc in COMPILERS]
STACK_LIMIT = 4096  # bytes: a sane bound for these small straight-line functions (no arrays, no recursion)

# sanitizer, valgrind and stack builds of both examples: the slow part of the suite
pytestmark = [pytest.mark.skipif(not COMPILERS, reason="no C compiler"), pytest.mark.slow]


def skew_system():
    """x' = f + g u, y = x with A(x) = g = [[1, x1], [x1, 1]]: det 1 - x1^2, singular at |x1| = 1 (outside X)."""
    x = ca.SX.sym("x", 2)
    g = ca.vertcat(ca.horzcat(1, x[0]), ca.horzcat(x[0], 1))
    return es.System(name=SINGULAR, x=x, f=ca.vertcat(x[1], -x[0]), g=g, h=x, domain=([-0.5, -0.5], [0.5, 0.5]))


@pytest.fixture(scope="module")
def models(designs):
    """The examples (designed once per session, conftest) and the singular-at-run-time model."""
    out = {f"manipulator_{key}": res for key, res in designs.items()}
    assert set(out) == set(EXAMPLES)
    out[SINGULAR] = es.design(skew_system(), es.Design())
    return out


@pytest.fixture(scope="module")
def folders(models, tmp_path_factory):
    base = tmp_path_factory.mktemp("gen")
    return {(name, real): write_folder(str(base / real / name), codegen.generate(res, real))
            for name, res in models.items() for real in codegen.REALS}


@pytest.fixture(scope="module")
def sanitized(models, folders, tmp_path_factory):
    """Every build of BUILDS with the sanitizers, run once on its batch: (manifest, batch, process, outcome)."""
    base = tmp_path_factory.mktemp("asan")

    def one(key):
        name, real, cc = key
        out_dir = str(base / f"{name}-{real}-{cc}")
        exe = cd.build_driver(folders[name, real], out_dir, cc, "-O1", cd.SANITIZE)
        man = cd.write_table(folders[name, real], out_dir)
        batch = cd.make_batch(models[name], man)
        proc, outcome = cd.run(exe, man, batch, env=cd.SANITIZER_ENV)
        return key, (man, batch, proc, outcome, exe)

    with ThreadPoolExecutor(max_workers=os.cpu_count() or 2) as pool:
        return dict(pool.map(one, BUILDS))


def _classes(v: np.ndarray) -> np.ndarray:
    return np.where(np.isnan(v), "nan", np.where(np.isinf(v), "inf", "finite"))


def _dependencies(f: ca.Function, name: str, j: int) -> np.ndarray:
    """Output entries (all outputs, concatenated) that structurally depend on entry j of input ``name``."""
    i = f.index_in(name)
    return np.concatenate([np.array(ca.DM(f.jac_sparsity(o, i), 1))[:, j] for o in range(f.n_out())]) != 0


def _casadi(f: ca.Function, inputs) -> np.ndarray:
    return np.concatenate([np.array(v, dtype=float).ravel() for v in f.call([ca.DM(a) for a in inputs])])


# --------------------------------------------------------------------------------------------- sanitizers
@pytest.mark.parametrize("key", BUILDS, ids=["-".join(k) for k in BUILDS])
def test_sanitized_build_runs_every_function_cleanly(sanitized, key):
    man, batch, proc, out, _ = sanitized[key]
    assert proc.returncode == 0 and proc.stderr == b"", proc.stderr.decode(errors="replace")[-3000:]
    assert set(batch.index) == set(range(len(man["functions"])))  # every generated function was called
    assert len(batch.index) > 1000
    assert np.all(out.status == 0), "a generated function returned non-zero"
    sentinel = cd.SENTINEL[man["real"]]
    zeros = {}
    for i, lab, bits in zip(batch.index, batch.label, out.bits):
        assert not np.any(bits[:4] == sentinel), f"an output was not written ({lab})"
        # work arrays' content does not matter; the _eval wrapper computes exactly the same
        assert np.array_equal(bits[0], bits[1]) and np.array_equal(bits[0], bits[2]), lab
        if lab == "zeros":
            zeros[i] = bits[0]
    for i, bits in zip(batch.index, out.bits):  # NULL inputs read as zeros
        assert np.array_equal(bits[3], zeros[i])


@pytest.mark.parametrize("key", BUILDS, ids=["-".join(k) for k in BUILDS])
def test_finite_inputs_in_range_give_finite_outputs_equal_to_casadi(models, sanitized, key):
    man, batch, _, out, _ = sanitized[key]
    res = models[key[0]]
    fns = cd.functions(man)
    tiny = {repr(v) for v in cd.EDGE[man["real"]] if abs(v) < 1e-20}
    for i, lab, ins, y in zip(batch.index, batch.label, batch.inputs, out.outputs):
        if lab not in ("random", "zeros", "corner", "base") and not (lab.startswith("edge") and lab.split()[2] in tiny):
            continue
        assert np.all(np.isfinite(y[0])), (fns[i][0], lab)
        if man["real"] == "double" and lab == "random":
            ref = _casadi(cd.reference_function(res, fns[i][1]["role"]), ins)
            assert np.all(np.abs(y[0] - ref) <= 1e-12 * np.maximum(1.0, np.abs(ref))), (fns[i][0], lab)


@pytest.mark.parametrize("key", BUILDS, ids=["-".join(k) for k in BUILDS])
def test_nan_reaches_exactly_the_outputs_that_depend_on_it(models, sanitized, key):
    """A NaN entry makes every output entry that depends on it NaN and leaves the others bit for bit."""
    man, batch, _, out, _ = sanitized[key]
    res, fns = models[key[0]], cd.functions(man)
    checked = 0
    for k, lab in enumerate(batch.label):
        if not lab.startswith("nonfinite") or not lab.endswith(" nan"):
            continue
        sym, e = fns[batch.index[k]]
        name, j = lab.split()[1][:-1].split("[")
        dep = _dependencies(cd.reference_function(res, e["role"]), name, int(j))
        y, y_base = out.outputs[k][0], out.outputs[k - 1][0]
        assert batch.label[k - 1] == "base"
        assert np.all(np.isnan(y[dep])), (sym, lab)
        assert np.array_equal(out.bits[k][0][~dep], out.bits[k - 1][0][~dep]), (sym, lab)
        assert np.all(np.isfinite(y_base))
        checked += 1
    # every input entry, but the runtime's MES constants (mes_update's p: its init refuses non-finite ones)
    assert checked == sum(a["size"] for _, e in fns for a in e["inputs"]
                          if not (e["role"] == "mes_update" and a["name"] == "p"))


@pytest.mark.parametrize("key", [k for k in BUILDS if k[1] == "double"], ids=lambda k: "-".join(k))
def test_nonfinite_and_huge_results_match_casadi(models, sanitized, key):
    """Which outputs are finite, Inf or NaN for NaN/Inf/huge/tiny inputs: what CasADi computes.

    Finite or not always agrees. Inf versus NaN agrees too, except where every input is +-DBL_MAX: there
    intermediate results overflow and the generated code's rewritten trigonometry (angle sums) may reach
    +-Inf where CasADi's expression reaches Inf - Inf = NaN.
    """
    man, batch, _, out, _ = sanitized[key]
    res, fns = models[key[0]], cd.functions(man)
    checked = 0
    for i, lab, ins, y in zip(batch.index, batch.label, batch.inputs, out.outputs):
        if lab.split()[0] in ("edge", "nonfinite", "all"):
            with np.errstate(all="ignore"):
                ref = _casadi(cd.reference_function(res, fns[i][1]["role"]), ins)
            assert np.array_equal(np.isfinite(y[0]), np.isfinite(ref)), (fns[i][0], lab, y[0], ref)
            if not (lab.startswith("all") and abs(float(lab.split()[1])) > 1e300):
                assert np.array_equal(_classes(y[0]), _classes(ref)), (fns[i][0], lab, y[0], ref)
            checked += 1
    assert checked >= 150


@pytest.mark.parametrize("key", [k for k in BUILDS if k[0] in EXAMPLES], ids=lambda k: "-".join(k))
def test_inf_gives_nonfinite_dependents_except_the_saturated_reference(models, sanitized, key):
    """+-Inf: every dependent output is Inf or NaN; the sigmoid reference has finite limits in t."""
    man, batch, _, out, _ = sanitized[key]
    res, fns = models[key[0]], cd.functions(man)
    for k, lab in enumerate(batch.label):
        if not lab.startswith("nonfinite") or lab.endswith(" nan"):
            continue
        sym, e = fns[batch.index[k]]
        name, j = lab.split()[1][:-1].split("[")
        y = out.outputs[k][0]
        if e["role"] == "reference":  # q_d = 1 / (1 + exp(-t)): yd(+inf) = [1, 0, 0] per output, q_d(-inf) = 0
            expect = np.array([1.0, 0.0, 0.0] * 2) if lab.endswith(" inf") else np.array([0.0, np.nan, np.nan] * 2)
            assert np.array_equal(y, expect, equal_nan=True), (sym, lab, y)
            continue
        if e["role"] == "runtime_core" and name == "t":  # the same reference inside: finite limits in t
            continue
        dep = _dependencies(cd.reference_function(res, e["role"]), name, int(j))
        assert not np.any(np.isfinite(y[dep])), (sym, lab, y)


@pytest.mark.parametrize("name", EXAMPLES)
def test_manipulator_controller_is_inverse_free(models, folders, tmp_path, name):
    """u = H (v - rho) + C dq + G divides by nothing that depends on x: finite far outside the domain."""
    cc = COMPILERS[0]
    exe = cd.build_driver(folders[name, "double"], str(tmp_path), cc, "-O1", cd.SANITIZE)
    man = cd.write_table(folders[name, "double"], str(tmp_path))
    ctrl = [i for i, (_, e) in enumerate(cd.functions(man)) if e["role"] == "controller"][0]
    rng = np.random.default_rng(11)
    batch = cd.Batch([], [], [])
    for scale in (1e1, 1e3, 1e6):
        for _ in range(300):
            batch.index.append(ctrl)
            batch.inputs.append([rng.uniform(-scale, scale, 4), rng.uniform(-scale, scale, 6), rng.uniform(-10, 10, 2)])
            batch.label.append(f"far {scale:g}")
    proc, out = cd.run(exe, man, batch, env=cd.SANITIZER_ENV)
    assert proc.returncode == 0 and proc.stderr == b"", proc.stderr.decode(errors="replace")[-2000:]
    assert np.all(out.status == 0)
    assert all(np.all(np.isfinite(y[0])) for y in out.outputs)
    f = models[name].controller.controller
    for ins, y in zip(batch.inputs[:300], out.outputs[:300]):
        ref = _casadi(f, ins)
        assert np.all(np.abs(y[0] - ref) <= 1e-9 * np.maximum(1.0, np.abs(ref)))


@pytest.mark.parametrize("cc", COMPILERS)
def test_singular_decoupling_matrix_at_run_time(models, folders, tmp_path, cc):
    """Generic model (no mechanical form): u = A(x)^-1 (...) by CasADi's symbolic solve, divisions by 1 - x1^2.

    At the singular set (x1 = +-1, outside the design domain) the controller returns 0 with non-finite u;
    next to it u is finite and of the order of 1 / (1 - x1^2); no sanitizer report.
    """
    res = models[SINGULAR]
    checks = res.linearization.checks  # the design checked A on its domain |x1| <= 0.5: sigma_min = 1 - 0.5
    assert abs(checks.min_sigma - 0.5) < 1e-9 and res.linearization.mechanical is None
    folder = folders[SINGULAR, "double"]
    exe = cd.build_driver(folder, str(tmp_path), cc, "-O1", cd.SANITIZE)
    man = cd.write_table(folder, str(tmp_path))
    ctrl = [i for i, (_, e) in enumerate(cd.functions(man)) if e["role"] == "controller"][0]
    yd, dh = np.array([0.1, 0.2, 0.3, 0.4]), np.array([0.1, 0.2])
    x1s = [0.0, 0.5, 1.0, -1.0, 1 - 1e-12, 1 + 1e-12, -1 + 1e-12, 1 - 1e-8, 2.0]
    batch = cd.Batch([ctrl] * len(x1s), [[np.array([v, 0.3]), yd, dh] for v in x1s], [repr(v) for v in x1s])
    proc, out = cd.run(exe, man, batch, env=cd.SANITIZER_ENV)
    assert proc.returncode == 0 and proc.stderr == b"", proc.stderr.decode(errors="replace")[-2000:]
    assert np.all(out.status == 0)
    u = {v: y[0] for v, y in zip(x1s, out.outputs)}
    f = res.controller.controller
    for v in x1s:
        ref = _casadi(f, [np.array([v, 0.3]), yd, dh])
        assert np.array_equal(_classes(u[v]), _classes(ref)), (v, u[v], ref)
    assert not np.any(np.isfinite(u[1.0])) and not np.any(np.isfinite(u[-1.0]))
    assert np.all(np.isinf(u[1.0])) and np.all(np.isnan(u[-1.0]))  # +-inf where the numerator is not 0, else NaN
    for v in (1 - 1e-12, 1 + 1e-12, -1 + 1e-12):
        assert np.all(np.isfinite(u[v])) and np.all(np.abs(u[v]) > 1e10), (v, u[v])
    assert np.all(np.sign(u[1 - 1e-12]) == -np.sign(u[1 + 1e-12]))  # the pivot changes sign across x1 = 1
    assert 1e6 < np.max(np.abs(u[1 - 1e-8])) < 1e9
    assert np.max(np.abs(u[0.5])) < 10 and np.all(np.isfinite(u[2.0]))


def _planted(folder: str, tmp_path, edit) -> str:
    """A copy of ``folder`` with the controller's C source changed by ``edit`` (must change it)."""
    dst = str(tmp_path / "planted" / os.path.basename(folder))
    shutil.copytree(folder, dst)
    man = cbuild.read_manifest(dst)
    path = os.path.join(dst, man["sources"][0])
    src = open(path, encoding="utf-8").read()
    new = edit(src)
    assert new != src
    open(path, "w", encoding="utf-8").write(new)
    return dst


def test_sanitizers_and_valgrind_catch_planted_bugs(models, folders, tmp_path):
    """The harness is not vacuous: an out-of-bounds read and a float-to-int overflow are reported."""
    name = "manipulator_time_varying"
    import re

    def oob(src):  # read x[4] (one past the end of the 4-entry state)
        out = re.sub(r"arg0\[3\]", "arg0[4]", src, count=1)
        assert out != src
        return out

    def cast(src):  # convert the first state entry to int: undefined for |x| >= 2^31
        out = re.sub(r"(a\d+)=arg0\[0\];", r"\1=(casadi_real)(int)(arg0[0]);", src, count=1)
        assert out != src
        return out

    for edit, needle in ((oob, b"heap-buffer-overflow"), (cast, b"runtime error")):
        folder = _planted(folders[name, "double"], tmp_path / edit.__name__, edit)
        out_dir = str(tmp_path / edit.__name__ / "build")
        exe = cd.build_driver(folder, out_dir, COMPILERS[0], "-O1", cd.SANITIZE)
        man = cd.write_table(folder, out_dir)
        proc, outcome = cd.run(exe, man, cd.make_batch(models[name], man, n_random=5), env=cd.SANITIZER_ENV)
        assert proc.returncode != 0 and outcome is None and needle in proc.stderr, proc.stderr[-2000:]
    if cd.need("valgrind"):
        folder = _planted(folders[name, "double"], tmp_path / "vg", oob)
        out_dir = str(tmp_path / "vg" / "build")
        exe = cd.build_driver(folder, out_dir, COMPILERS[0], "-O1", ("-g",))
        man = cd.write_table(folder, out_dir)
        proc, _ = cd.run(exe, man, cd.make_batch(models[name], man, n_random=2), wrapper=cd.VALGRIND)
        assert proc.returncode == 1 and b"Invalid read" in proc.stderr, proc.stderr[-2000:]


# --------------------------------------------------------------------------------------------- valgrind
@pytest.mark.parametrize("name", EXAMPLES)
def test_valgrind_clean_on_example_and_driver(models, folders, tmp_path, name):
    if not cd.need("valgrind"):
        pytest.skip("valgrind not installed")
    for real in codegen.REALS:
        folder = folders[name, real]
        man = cbuild.read_manifest(folder)
        exe = cbuild.compile_sources([os.path.join(folder, f"example_{name}.c")] + [os.path.join(folder, s)
                                     for s in man["sources"]], str(tmp_path / f"example_{name}_{real}"), "gcc",
                                     cbuild.compiler_flags(real, "-O2") + ["-g"], [folder])
        proc = subprocess.run([*cd.VALGRIND, exe], capture_output=True, timeout=120, check=False)
        assert proc.returncode == 0 and proc.stderr == b"", proc.stderr.decode(errors="replace")[-3000:]
        assert proc.stdout.count(b"\n") >= 10 and proc.stdout.startswith(f"{name}_".encode())
        if real != "double":
            continue  # the driver's float build differs only in type: sanitizers cover it
        drv = cd.build_driver(folder, str(tmp_path / f"drv_{real}"), "gcc", "-O1", ("-g",))
        proc, out = cd.run(drv, man, cd.make_batch(models[name], man, n_random=10), wrapper=cd.VALGRIND)
        assert proc.returncode == 0 and proc.stderr == b"", proc.stderr.decode(errors="replace")[-3000:]
        assert np.all(out.status == 0)


# --------------------------------------------------------------------------------------------- stack
@pytest.mark.parametrize("name", EXAMPLES)
def test_stack_use_is_static_small_and_reported(models, folders, tmp_path, name):
    """gcc -fstack-usage / -fcallgraph-info: frames summed along the calls (libm excluded), at -O0 and -O2.

    On x86-64 the stack actually touched (painted, glibc's libm included, no lazy binding) is measured
    too. Printed with ``pytest -s``; README.md of the generated folder has an estimate column.
    """
    if not cd.need("gcc"):
        pytest.skip("gcc not installed")
    for real in codegen.REALS:
        folder = folders[name, real]
        man = cbuild.read_manifest(folder)
        readme = cd.readme_stack_column(folder)
        assert set(readme) == set(man["functions"]) and all(v > 0 for v in readme.values())
        for opt in ("-O0", "-O2"):
            use = cd.stack_usage(folder, str(tmp_path / f"su{real}{opt}"), opt)
            painted = {}
            if platform.machine() in ("x86_64", "AMD64"):
                exe = cd.build_driver(folder, str(tmp_path / f"paint{real}{opt}"), "gcc", opt)
                painted = cd.stack_painted(exe, man, cd.make_batch(models[name], man, n_random=50))
            for sym, u in sorted(use.items()):
                assert u.qualifiers == ("static",), (sym, u.qualifiers)  # no VLA, no alloca
                assert 0 < u.entry <= u.eval < STACK_LIMIT, (sym, u)
                assert set(u.external) <= set(cbuild_math()), (sym, u.external)
                if painted:  # an independent measure: the frames gcc sums are (mostly) written
                    assert u.entry // 2 <= painted[sym] < 2 * STACK_LIMIT, (sym, painted[sym], u.entry)
                print(f"stack {name} {real} {opt} {sym}: entry {u.entry} B, _eval {u.eval} B (own frames, "
                      f"libm {', '.join(u.external) or 'none'} excluded); touched {painted.get(sym, 'n/a')} B "
                      f"(glibc libm included); README estimate {readme[sym]} B")


def cbuild_math():
    from esiac_sym.codegen import c_rewrite as post

    return post.C99_MATH | {n + "f" for n in post.C99_MATH} | {"sincos", "sincosf"}
