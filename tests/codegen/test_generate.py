"""Generated C against the CasADi evaluation of the design (issue 3).

Every generated function is compiled (gcc and clang, strict warnings as
errors) and evaluated through ctypes at >= 1000 random points of its domain;
the reference is the design's own CasADi function (``result.controller.controller``,
``result.mes.step``, ...), not the renamed copy the generator hands to CasADi.

Tolerances:

* double: ``|c - y| <= 1e-12 max(1, |y|)`` per entry (relative, absolute near 0).
  Not bit for bit: the generator rewrites ``sin``/``cos`` of angle sums by the
  angle-sum formulas (:mod:`esiac_sym.codegen.trig`), which changes their rounding
  (by about 1e-16); everything else evaluates exactly as CasADi does;
* float: ``|c - y| <= 1e-5 max(1, |y|, sum_j |dy/dv_j| |v_j|)`` per entry: relative
  to the larger of the value and the first-order effect of rounding the inputs
  ``v`` (where terms cancel, ``|y|`` alone is no measure of single precision);
  the MES is checked for k <= 100 cycles (the dither phase ``omega t_f k`` is
  formed in float, see the generated README).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess

import casadi as ca
import numpy as np
import pytest

import esiac_sym as es
from esiac_sym.codegen import build as cbuild, generate as codegen, c_rewrite as post, trig
from esiac_sym.artifacts import write_folder

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
EXAMPLES = ("manipulator_time_varying", "manipulator_state_dependent")
CASE3 = "arm_case3"  # runtime reference, Case 3, sat boundary layer, continuous MES: the other code paths
MODELS = EXAMPLES + (CASE3,)
COMPILERS = tuple(cc for cc in ("gcc", "clang") if shutil.which(cc))
# In CI every tool is installed by .ci/run: a missing one is a failure there, not a skip.
if os.environ.get("CI") and COMPILERS != ("gcc", "clang"):
    raise RuntimeError("CI needs both gcc and clang (installed by .ci/run)")
N_POINTS = 1000
C_MATH_RUNTIME = post.C99_MATH | {n + "f" for n in post.C99_MATH} | {"sincos", "sincosf"}

pytestmark = pytest.mark.skipif(not COMPILERS, reason="no C compiler")


def _design(name: str):
    if name in EXAMPLES:
        mf = es.load_model_file(os.path.join(ROOT, "examples", name + ".py"))
        return es.design(mf.system, mf.design)
    arm = es.library.two_link_manipulator(name=name)
    spec = es.Design(uncertainty=es.Case3(Q=arm.G, C1=0.5), switching=es.BoundaryLayer(0.1, "sat"),
                     mes=es.ContinuousMES(a=[0.05, 0.04], omega=[7.4, 7.5]),
                     gains=es.ExplicitGains([[1, 1], [1, 1]]))
    return es.design(arm.system, spec)


@pytest.fixture(scope="module")
def designs():
    return {name: _design(name) for name in MODELS}


@pytest.fixture(scope="module")
def folders(designs, tmp_path_factory):
    base = tmp_path_factory.mktemp("generated")
    out = {}
    for name, res in designs.items():
        for real in codegen.REALS:
            out[name, real] = write_folder(str(base / real / name), codegen.generate(res, real))
    return out


@pytest.fixture(scope="module")
def libraries(folders, tmp_path_factory):
    base = tmp_path_factory.mktemp("lib")
    cache = {}

    def get(name, real, cc):
        if (name, real, cc) not in cache:
            folder = folders[name, real]
            path = cbuild.build_shared(folder, cc, out_dir=str(base / f"{name}-{real}"))
            cache[name, real, cc] = cbuild.load_library(path, folder)
        return cache[name, real, cc]

    return get


def _reference(res, role: str) -> ca.Function:
    """The design's function for ``role`` (the independent reference)."""
    from cdriver import reference_function

    return reference_function(res, role)


def _sample(res, role: str, f: ca.Function, rng, real: str):
    """N_POINTS random points of each input's domain, as (N, size) arrays."""
    lo, hi = (np.asarray(b) for b in res.system.domain)
    out = []
    for i in range(f.n_in()):
        name, size = f.name_in(i), f.numel_in(i)
        if name == "x":
            v = lo + (hi - lo) * rng.random((N_POINTS, size))
        elif name == "yd" and res.reference.generator is not None:
            t = rng.uniform(-5.0, 20.0, (1, N_POINTS))
            v = np.array(res.reference.generator.map(N_POINTS)(t)).T
            v[: N_POINTS // 4] += rng.uniform(-1, 1, (N_POINTS // 4, size))  # off the reference, too
        elif name == "k":
            v = np.floor(rng.uniform(0, 100 if real == "float" else 1000, (N_POINTS, 1)))
        elif name == "t":
            v = rng.uniform(-5.0, 20.0, (N_POINTS, 1)) if role == "reference" else \
                rng.uniform(0.0, 13.0 if real == "float" else 400.0, (N_POINTS, 1))
        elif name == "J":
            v = rng.uniform(0.0, 10.0, (N_POINTS, 1))
        elif name == "p" and role == "mes_update":  # the runtime's MES constants: the design's, within 20 %
            from esiac_sym.synthesis.estimator.mes import parametric_step

            p0 = np.array(parametric_step(res.mes).values)
            # no box: +-1e30 rather than +-inf, whose 0 * inf in the input sensitivity would read as 0 below
            v = np.where(np.isfinite(p0), p0 * rng.uniform(0.8, 1.2, (N_POINTS, size)), np.sign(p0) * 1e30)
        else:  # yd given at run time, delta_hat, state
            v = rng.uniform(-5.0, 5.0, (N_POINTS, size))
        out.append(v.astype(np.float32).astype(float) if real == "float" else v)
    return out


def _evaluate(f: ca.Function, args):
    outs = f.map(N_POINTS)(*[a.T for a in args])
    outs = outs if isinstance(outs, (list, tuple)) else [outs]
    return [np.array(o).T.reshape(N_POINTS, -1) for o in outs]


def _input_sensitivity(f: ca.Function, args):
    """Per output entry ``sum_j |dy/dv_j| |v_j|``: the first-order effect of rounding the inputs."""
    ins = f.sx_in()
    rows = []
    for o in f.call(ins):
        s = ca.SX.zeros(o.numel(), 1)
        for a in ins:
            if a.numel():
                s += ca.mtimes(ca.fabs(ca.jacobian(o, a)), ca.fabs(a))
        rows.append(s)
    # NaN where the function is not differentiable (|delta_hat| at 0): 0 there only tightens the test
    return [np.nan_to_num(v, nan=0.0) for v in _evaluate(ca.Function("sens", ins, rows), args)]


def _roles(folders, name):
    return [g["role"] for g in cbuild.read_manifest(folders[name, "double"])["functions"].values()]


@pytest.mark.slow
@pytest.mark.parametrize("cc", COMPILERS)
@pytest.mark.parametrize("name", MODELS)
def test_double_matches_casadi(designs, libraries, name, cc):
    res, lib = designs[name], libraries(name, "double", cc)
    rng = np.random.default_rng(3)
    assert {f.role for f in lib.functions.values()} >= {"controller", "cost_integrand"}
    for cf in lib.functions.values():
        f = _reference(res, cf.role)
        args = _sample(res, cf.role, f, rng, "double")
        for y, c in zip(_evaluate(f, args), cf.batch(*args)):
            err = np.abs(c - y) / np.maximum(1.0, np.abs(y))
            assert np.all(np.isfinite(y)), cf.symbol
            assert err.max() <= 1e-12, f"{cf.symbol}: max relative error {err.max():.3g}"


@pytest.mark.slow
@pytest.mark.parametrize("cc", COMPILERS)
@pytest.mark.parametrize("name", MODELS)
def test_float_matches_casadi(designs, libraries, name, cc):
    res, lib = designs[name], libraries(name, "float", cc)
    rng = np.random.default_rng(4)
    for cf in lib.functions.values():
        f = _reference(res, cf.role)
        args = _sample(res, cf.role, f, rng, "float")
        deviation = 0.0
        for y, c, s in zip(_evaluate(f, args), cf.batch(*args), _input_sensitivity(f, args)):
            err = np.abs(c - y) / np.maximum(np.maximum(1.0, np.abs(y)), s)
            assert err.max() <= 1e-5, f"{cf.symbol}: max scaled error {err.max():.3g}"
            deviation = max(deviation, np.abs(c - y).max())
        # some outputs are exact copies of an input (mes_rhs's delta_hat = state); all of them cannot be
        assert deviation > 0, f"{cf.symbol}: float outputs equal double exactly (not a float build?)"


def test_angle_sums_are_simplified(designs):
    """The two-link controller needs sin/cos of q1 and q2 only (cos(q1 + q2) by the angle-sum formula)."""
    res = designs["manipulator_time_varying"]
    ctrl = {g.role: g for g in codegen.c_functions(res)}["controller"].function
    plain = {g.role: g for g in codegen.c_functions(res, optimize=False)}["controller"].function
    assert trig.trig_angles(ctrl) == 2 < trig.trig_angles(plain)
    assert trig.trig_angles(plain) == trig.trig_angles(res.controller.controller)


@pytest.mark.parametrize("real", codegen.REALS)
def test_sin_and_cos_of_one_angle_are_adjacent(folders, real):
    """So that gcc merges them into one sincos call (a basic block apart it does not)."""
    for name in MODELS:
        src = open(os.path.join(folders[name, real], f"{name}.c"), encoding="utf-8").read()
        pairs = 0
        for body in re.findall(r"^static int casadi_f\d+\([^)]*\) \{\n(.*?)^\}", src, re.M | re.S):
            lines = body.splitlines()
            where = {}
            for i, line in enumerate(lines):
                m = re.match(r"^  a\d+=(sin|cos)f?\((a\d+)\);$", line)
                if m:
                    where.setdefault(m.group(2), []).append((i, m.group(1)))
            for operand, uses in where.items():
                if {fn for _, fn in uses} == {"sin", "cos"}:
                    assert real == "double", (name, operand, "a float pair left unfused")
                    assert len(uses) == 2 and uses[1][0] == uses[0][0] + 1, (name, operand, uses)
                    pairs += 1
            # float: each pair is one call of the fused helper (its own argument reduction, post.fuse_sincosf)
            pairs += len(re.findall(rf"^  {name}_casadi_sincosf\(a\d+, &a\d+, &a\d+\);$", body, re.M))
        assert pairs >= 2, name


def test_fused_sincosf_is_accurate_and_falls_back(tmp_path):
    """The float helper against double sin/cos: absolute error below 8e-8 on |x| <= 8192, libm beyond and for
    NaN/Inf (an independent reference: the C library's double sin and cos)."""
    import subprocess

    helper = post.fuse_sincosf("#define casadi_int x_int\n  a1=cosf(a0);\n  a2=sinf(a0);\n", "h",
                               "#define casadi_int x_int\n")
    assert "  h(a0, &a2, &a1);" in helper
    src = helper.split("\n  h(a0")[0].replace("#define casadi_int x_int\n", "")
    src = "#include <math.h>\n#include <stdio.h>\n" + src + """
int main(void) {
  double worst = 0.0;
  long i;
  float s, c;
  for (i = -2000000; i <= 2000000; ++i) {
    float x = (float)i * 0.0041f;
    h(x, &s, &c);
    worst = fmax(worst, fmax(fabs(s - sin((double)x)), fabs(c - cos((double)x))));
  }
  {
    int big, nan_in, inf_in;
    h(1e6f, &s, &c);
    big = s == sinf(1e6f) && c == cosf(1e6f);
    h(NAN, &s, &c);
    nan_in = isnan(s) && isnan(c);
    h(INFINITY, &s, &c);
    inf_in = isnan(s) && isnan(c);
    printf("%.3g %d %d %d\\n", worst, big, nan_in, inf_in);
  }
  return 0;
}
"""
    (tmp_path / "h.c").write_text(src)
    cc = COMPILERS[0]
    subprocess.run([cc, "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-o",
                    str(tmp_path / "h"), str(tmp_path / "h.c"), "-lm"], check=True)
    out = subprocess.run([str(tmp_path / "h")], stdout=subprocess.PIPE, text=True, check=True).stdout.split()
    assert float(out[0]) < 8e-8 and out[1:] == ["1", "1", "1"], out


def test_pair_sincos_moves_only_single_assignments():
    ssa = "static int casadi_f0(void) {\n  a0=x;\n  a1=cos(a0);\n  a2=a1*a1;\n  a3=sin(a0);\n  return 0;\n}\n"
    assert post.pair_sincos(ssa) == ("static int casadi_f0(void) {\n  a0=x;\n  a1=cos(a0);\n  a3=sin(a0);\n"
                                     "  a2=a1*a1;\n  return 0;\n}\n")
    reused = ssa.replace("a3=sin(a0)", "a2=sin(a0)")  # a2 assigned twice: moving would change a2*a1's operand
    assert post.pair_sincos(reused) == reused


def test_generated_controller_matches_hand_derivation(designs, libraries, tmp_path):
    """Against benchmarks/hand_case1.c: the Case 1 law of the time-varying example derived by hand (Table 1, K = 1,
    P solved by hand), the reference of the benchmark of the generated C."""
    import ctypes

    hand = os.path.join(ROOT, "benchmarks", "hand_case1.c")
    so = cbuild.compile_sources([hand], str(tmp_path / "libhand.so"), COMPILERS[0], ["-O2"], shared=True)
    lib = ctypes.CDLL(so)
    dp = ctypes.POINTER(ctypes.c_double)
    lib.hand_controller.argtypes = [dp, dp, dp, dp]
    lib.hand_mes_step.argtypes = [ctypes.c_double, ctypes.c_double, dp, dp, dp]
    res = designs["manipulator_time_varying"]
    gen = libraries("manipulator_time_varying", "double", COMPILERS[0])
    rng = np.random.default_rng(8)
    args = _sample(res, "controller", res.controller.controller, rng, "double")
    want = gen.role("controller").batch(*args)[0]
    got = np.empty_like(want)
    for k in range(N_POINTS):
        ins = [np.ascontiguousarray(a[k]) for a in args]
        out = np.zeros(2)
        lib.hand_controller(*[v.ctypes.data_as(dp) for v in ins], out.ctypes.data_as(dp))
        got[k] = out
    assert (np.abs(got - want) / np.maximum(1.0, np.abs(want))).max() <= 1e-12
    k, J, state = _sample(res, "mes_step", res.mes.step, rng, "double")
    s_want, d_want = gen.role("mes_step").batch(k, J, state)
    for i in range(N_POINTS):
        st, nxt, dh = np.ascontiguousarray(state[i]), np.zeros(2), np.zeros(2)
        lib.hand_mes_step(k[i, 0], J[i, 0], st.ctypes.data_as(dp), nxt.ctypes.data_as(dp), dh.ctypes.data_as(dp))
        assert np.allclose(nxt, s_want[i], rtol=1e-12, atol=1e-12)
        assert np.allclose(dh, d_want[i], rtol=1e-12, atol=1e-12)


def test_float_tolerance_is_not_vacuous(designs, libraries):
    """Scaled as in the float test, a 1e-4 relative perturbation of the result must fail it."""
    res, lib = designs["manipulator_time_varying"], libraries("manipulator_time_varying", "float", COMPILERS[0])
    f = res.controller.controller
    args = _sample(res, "controller", f, np.random.default_rng(5), "float")
    y, s = _evaluate(f, args)[0], _input_sensitivity(f, args)[0]
    c = lib.role("controller").batch(*args)[0] * (1 + 1e-4)
    assert (np.abs(c - y) / np.maximum(np.maximum(1.0, np.abs(y)), s)).max() > 1e-5


@pytest.mark.parametrize("real", codegen.REALS)
def test_sign_is_zero_at_zero_and_nan_at_nan(designs, libraries, real):
    """State-dependent controller at zero tracking error: sign(w = 0) = 0, so u = u_n exactly."""
    res = designs["manipulator_state_dependent"]
    lib = libraries("manipulator_state_dependent", real, COMPILERS[0])
    yd = np.array(res.reference.generator(0.7)).ravel()
    yd = yd.astype(np.float32).astype(float) if real == "float" else yd
    x = np.array([yd[0], yd[3], yd[1], yd[4]])  # q = y_d, q' = y_d': z = 0, w = 0
    dh = np.array([-1.0, -3.0])
    u_c = lib.role("controller")(x, yd, dh)[0]
    u_n = np.array(res.controller.nominal(x, yd)).ravel()
    assert np.allclose(u_c, np.array(res.controller.controller(x, yd, dh)).ravel(), rtol=1e-6, atol=0)
    assert np.allclose(u_c, u_n, rtol=1e-12 if real == "double" else 1e-6, atol=0)
    x_nan = x.copy()
    x_nan[2] = np.nan
    assert np.all(np.isnan(lib.role("controller")(x_nan, yd, dh)[0]))


@pytest.mark.parametrize("real", codegen.REALS)
def test_sign_helper_semantics(tmp_path, real):
    x = ca.SX.sym("x")
    f = ca.Function("sgn_sign", [x], [ca.sign(x)], ["x"], ["s"])
    src, _, decls = codegen.generate_source("sgn", [f], real)
    ctype = "float" if real == "float" else "double"
    (tmp_path / "sgn.h").write_text(f"typedef {ctype} sgn_real;\ntypedef long long int sgn_int;\n{decls}")
    (tmp_path / "sgn.c").write_text(src)
    so = cbuild.compile_sources([str(tmp_path / "sgn.c")], str(tmp_path / "libsgn.so"), COMPILERS[0],
                                cbuild.compiler_flags(real), [str(tmp_path)], shared=True)
    lib = cbuild.CLibrary(so, {"real": real, "int": "long long int", "functions": {
        "sgn_sign": {"role": "test", "inputs": [{"name": "x", "size": 1}], "outputs": [{"name": "s", "size": 1}]}}})

    def sgn(v):
        return lib.functions["sgn_sign"](v)[0][0]

    assert sgn(0.0) == 0.0 and not np.signbit(sgn(0.0))
    assert sgn(-0.0) == 0.0
    assert sgn(1e-30) == 1.0 and sgn(-1e-30) == -1.0
    assert sgn(np.inf) == 1.0 and sgn(-np.inf) == -1.0
    assert np.isnan(sgn(np.nan))
    assert np.isnan(float(ca.sign(ca.DM(np.nan))))  # CasADi in Python agrees


@pytest.mark.parametrize("name", MODELS)
def test_manifest_drives_every_function(designs, libraries, folders, name):
    res = designs[name]
    man = cbuild.read_manifest(folders[name, "double"])
    assert man["model"] == name
    assert man["relative_degree"] == list(res.linearization.relative_degree)
    assert man["units"] == {"state": list(res.system.state_units), "input": list(res.system.input_units),
                            "output": list(res.system.output_units), "time": res.system.time_unit,
                            "input_limits": None}
    assert man["gains"] == res.gains.to_dict()
    assert np.allclose(man["P"], res.certificate.P, rtol=0, atol=0)
    roles = {e["role"] for e in man["functions"].values()}
    expected = {"controller", "cost_integrand"} | ({"reference"} if res.reference.generator is not None else set())
    expected |= {"mes_step", "runtime_core", "mes_update", "mes_rhs"} if res.mes.kind == "discrete" else {"mes_rhs"}
    # the exact-sign laws (eq. case2 here) also give u = u_c + U sign(s) in parts; Case 1 has no switching term
    expected |= {"switching_parts"} if res.controller.switched is not None else set()
    assert roles == expected
    assert ("switching_parts" in roles) == (name == "manipulator_state_dependent")
    lib = libraries(name, "double", COMPILERS[0])
    for sym, entry in man["functions"].items():
        assert sym.startswith(name + "_")
        f = _reference(res, entry["role"])
        assert [(a["name"], a["size"]) for a in entry["inputs"]] == [(f.name_in(i), f.numel_in(i))
                                                                     for i in range(f.n_in())]
        assert [a["size"] for a in entry["outputs"]] == [f.numel_out(i) for i in range(f.n_out())]
        assert lib.functions[sym].work == entry["work"]  # SYMBOL_work agrees with the manifest


def test_expected_files_and_determinism(designs, folders):
    res = designs["manipulator_time_varying"]
    name = res.name
    first, second = codegen.generate(res), codegen.generate(_design(name))
    assert first == second
    assert sorted(first) == sorted([f"{name}.c", f"{name}.h", f"example_{name}.c", "Makefile", "CMakeLists.txt",
                                    "manifest.json", "README.md", f"{name}_esiac.c", f"{name}_esiac.h"])
    for text in first.values():
        assert ROOT not in text and "/tmp" not in text and os.path.expanduser("~") + "/" not in text
        assert not re.search(r"\b20\d\d-\d\d-\d\d\b|\d\d:\d\d:\d\d", text)
    float_files = codegen.generate(res, "float")
    assert float_files == codegen.generate(res, "float") and float_files[f"{name}.c"] != first[f"{name}.c"]


def test_float_source_has_no_double_literal_or_call(folders):
    for name, suffix in ((m, s) for m in MODELS for s in ("", "_esiac")):  # the functions, then the runtime
        path = os.path.join(folders[name, "float"], f"{name}{suffix}.c")
        if suffix and not os.path.exists(path):  # no discrete MES: no runtime
            continue
        src = open(path, encoding="utf-8").read()
        code = "".join(text for is_code, text in post.split_code(src) if is_code)
        assert not re.search(r"(?<![\w.])(\d+\.\d*|\.\d+)([eE][+-]?\d+)?(?![\w.])", code)
        calls = set(re.findall(r"(?<![\w.])([a-z][a-z0-9]*)\s*\(", code))
        assert not calls & post.C99_MATH, calls & post.C99_MATH


@pytest.mark.parametrize("real", codegen.REALS)
@pytest.mark.parametrize("cc", COMPILERS)
def test_symbols_prefixed_no_globals_no_heap(folders, tmp_path, cc, real):
    for name in MODELS:
        folder = folders[name, real]
        obj = cbuild.compile_sources([os.path.join(folder, f"{name}.c")], str(tmp_path / f"{name}.o"), cc,
                                     cbuild.compiler_flags(real), [folder], compile_only=True)
        out = subprocess.run(["nm", "-P", obj], stdout=subprocess.PIPE, text=True, check=True).stdout
        header = open(os.path.join(folder, f"{name}.h"), encoding="utf-8").read()
        public = set(re.findall(rf"\b({name}_\w+)\(", header))
        for sym, kind in (line.split()[:2] for line in out.splitlines() if line.strip()):
            if kind == "U":
                assert sym in C_MATH_RUNTIME or sym.startswith("__"), f"{name} needs {sym} (heap? I/O?)"
                continue
            assert kind not in "DdBbCGgSsVv", f"{name}: writable data symbol {sym} ({kind})"
            assert sym.startswith(name + "_") or sym.startswith("."), f"{name}: symbol {sym} lacks the prefix"
            if kind.isupper():
                assert sym in public, f"{name}: global symbol {sym} is not declared in {name}.h"


# example_<name> built with make and CMake, double and float, for every shape of design: tests/codegen/test_build.py


def _pendulum_design(name, **units):
    """y = q of q'' = -sin q + tau (r = 2), Case 1 with a one-parameter discrete MES: every scalar argument."""
    x = ca.SX.sym("x", 2)
    system = es.System(name=name, x=x, f=ca.vertcat(x[1], -ca.sin(x[0])), g=ca.vertcat(0, 1), h=x[0],
                       domain=([-1, -1], [1, 1]), state_names=["q", "dq"], input_names=["tau"], output_names=["q"],
                       **units)
    t = ca.SX.sym("t")
    return es.design(system, es.Design(reference=es.Reference.symbolic(t, 0.5 * ca.sin(t)), uncertainty=es.Case1(),
                                       mes=es.DiscreteMESGen(alpha=[0.01], kappa=[0.01], omega=[9.9], t_f=4.0)))


def _argument_docs(header):
    """``{(function, argument): comment}`` from the header's per-argument lines."""
    docs, func = {}, None
    for line in header.splitlines():
        m = re.match(r"^ \* (\w+) \(role \w+\)", line)
        func = m.group(1) if m else func
        m = re.match(r"^ \*   (?:inputs |outputs|       )  (?:arg|res)\[\d+\]  (\w+)\[\d+\]\s+(.*)$", line)
        if m:
            docs[func, m.group(1)] = m.group(2)
    return docs


def test_header_states_the_units_of_every_entry():
    """Hand-written expectations: yd's derivatives in unit/s^k, Case 1's delta_hat in the unit of y^(r)."""
    res = _pendulum_design("units", state_units=["rad", "rad/s"], input_units=["N m"], output_units=["rad"],
                           input_limits=([-2.0], [np.inf]))
    files = codegen.generate(res)
    docs = _argument_docs(files["units.h"])
    assert docs["units_controller", "x"] == "state [q (rad), dq (rad/s)]"
    assert docs["units_controller", "yd"].endswith(": [q (rad), q' (rad/s), q'' (rad/s^2)]")
    assert docs["units_controller", "delta_hat"] == (
        "estimate of Delta(t), one entry per output [q (rad/s^2)] (eq. case1, each in the unit of y_i^(r_i))")
    assert docs["units_controller", "u"] == (
        "control input u = u_n + u_r [tau (N m)]; limits tau [-2, inf] N m (the controller does not saturate)")
    assert docs["units_reference", "t"] == docs["units_mes_rhs", "t"] == "time (s)"
    assert docs["units_reference", "yd"] == docs["units_controller", "yd"]
    man = json.loads(files["manifest.json"])
    assert man["units"] == {"state": ["rad", "rad/s"], "input": ["N m"], "output": ["rad"], "time": "s",
                            "input_limits": {"lower": [-2.0], "upper": ["inf"]}}


def test_header_without_units_reads_well():
    res = _pendulum_design("plain")
    files = codegen.generate(res)
    header = files["plain.h"]
    docs = _argument_docs(header)
    assert docs["plain_controller", "x"] == "state [q, dq]"
    assert docs["plain_controller", "yd"].endswith(": [q, q', q'']")
    assert docs["plain_controller", "u"] == "control input u = u_n + u_r [tau]"
    assert docs["plain_controller", "delta_hat"] == "estimate of Delta(t), one entry per output [q] (eq. case1)"
    assert docs["plain_reference", "t"] == "time (s)"  # the default time unit
    assert not re.search(r"\(\s*\)|\[\s*\]|limits", "\n".join(docs.values()))
    assert json.loads(files["manifest.json"])["units"] == {"state": ["", ""], "input": [""], "output": [""],
                                                           "time": "s", "input_limits": None}


def test_units_cannot_open_or_close_a_comment(tmp_path):
    """A unit may end in '*' or start with '/': next to the '/' of a derivative it must not form a delimiter."""
    res = _pendulum_design("odd", state_units=["*", "/"], input_units=["/"], output_units=["m*"], time_unit="*s")
    header = codegen.generate(res)["odd.h"]
    docs = _argument_docs(header)
    assert docs["odd_controller", "yd"].endswith(": [q (m*), q' ((m*)/(*s)), q'' ((m*)/(*s)^2)]")
    code = re.sub(r"/\*.*?\*/", "", header, flags=re.S)
    assert "/*" not in code and "*/" not in code  # every comment closes where it should
    probe = tmp_path / "probe.c"
    probe.write_text('#include "odd.h"\nint main(void) { return 0; }\n')
    (tmp_path / "odd.h").write_text(header)
    cbuild.compile_sources([str(probe)], str(tmp_path / "probe"), COMPILERS[0],
                           cbuild.compiler_flags("double") + ["-Wcomment"], [str(tmp_path)], libs=())


_TWO_MODELS_MAIN = """#include <stdio.h>
#include "manipulator_time_varying.h"
#include "manipulator_state_dependent.h"
int main(void) {
  const manipulator_time_varying_real x1[4] = {0.1, 0.2, 0.3, 0.4}, yd1[6] = {0.5, 0.25, 0.0, 0.5, 0.25, 0.0};
  const manipulator_time_varying_real d1[2] = {0.5, -0.5};
  const manipulator_state_dependent_real x2[4] = {0.1f, 0.2f, 0.3f, 0.45f}; /* w off the switching surface */
  const manipulator_state_dependent_real yd2[6] = {0.5f, 0.25f, 0.0f, 0.5f, 0.25f, 0.0f}, d2[2] = {-1.0f, -3.0f};
  manipulator_time_varying_real u1[2];
  manipulator_state_dependent_real u2[2];
  int s = manipulator_time_varying_controller_eval(x1, yd1, d1, u1);
  s |= manipulator_state_dependent_controller_eval(x2, yd2, d2, u2);
  printf("%.17g %.17g %.9g %.9g\\n", u1[0], u1[1], (double)u2[0], (double)u2[1]);
  return s;
}
"""


@pytest.mark.parametrize("cc", COMPILERS)
def test_two_models_link_into_one_program(designs, folders, tmp_path, cc):
    """Both manipulators, one double and one float build, in one executable: no clash of symbols or types."""
    a, b = folders["manipulator_time_varying", "double"], folders["manipulator_state_dependent", "float"]
    main = tmp_path / "main.c"
    main.write_text(_TWO_MODELS_MAIN)
    exe = cbuild.compile_sources([str(main), os.path.join(a, "manipulator_time_varying.c"),
                                  os.path.join(b, "manipulator_state_dependent.c")], str(tmp_path / "both"), cc,
                                 cbuild.compiler_flags("float"), [a, b])
    u = [float(v) for v in subprocess.run([exe], stdout=subprocess.PIPE, text=True, check=True).stdout.split()]

    def f32(v):
        return np.array(v, dtype=np.float32).astype(float)

    u1 = np.array(designs["manipulator_time_varying"].controller.controller(
        [0.1, 0.2, 0.3, 0.4], [0.5, 0.25, 0.0, 0.5, 0.25, 0.0], [0.5, -0.5])).ravel()
    u2 = np.array(designs["manipulator_state_dependent"].controller.controller(
        f32([0.1, 0.2, 0.3, 0.45]), f32([0.5, 0.25, 0.0, 0.5, 0.25, 0.0]), f32([-1.0, -3.0]))).ravel()
    assert np.allclose(u[:2], u1, rtol=1e-12, atol=0)
    assert np.allclose(u[2:], u2, rtol=1e-5, atol=0)


@pytest.mark.parametrize("cc", COMPILERS)
def test_header_alone_compiles_twice_in_c_and_cxx(folders, tmp_path, cc):
    cxx = {"gcc": "g++", "clang": "clang++"}[cc]
    for name in EXAMPLES:
        probe = tmp_path / f"probe_{name}.c"
        probe.write_text(f'#include "{name}.h"\n#include "{name}.h"\nint main(void) {{ return 0; }}\n')
        cbuild.compile_sources([str(probe)], str(tmp_path / f"probe_{name}"), cc,
                               cbuild.compiler_flags("double"), [folders[name, "double"]], libs=())
        if shutil.which(cxx):
            cbuild.compile_sources([str(probe)], str(tmp_path / f"probe_{name}_cxx"), cxx,
                                   ["-x", "c++", "-std=c++11", "-Wall", "-Wextra", "-Wpedantic", "-Werror"],
                                   [folders[name, "double"]], libs=())


def test_to_single_rewrites_code_only():
    src = ('/* 3.8.2. sin(x) */ a=2.5000000000000000e+00; b=5.; c=.5; d=1e-3; i=arr[2]; s="1.5 cos(";\n'
           "e=sin(a)+casadi_fmin(a,b)+fmax(a,b)+sqrt(c); f=x.sin; g=1.0000000000000001e-01;\n")
    out = post.to_single(src)
    assert out.startswith("/* 3.8.2. sin(x) */ a=2.5e+00f; b=5.e+00f; c=5.e-01f; d=1.e-03f; i=arr[2]; s=\"1.5 cos(\";")
    assert "e=sinf(a)+casadi_fmin(a,b)+fmaxf(a,b)+sqrtf(c); f=x.sin; g=1.e-01f;" in out
    with pytest.raises(es.CodegenError, match="does not fit in single precision"):
        post.to_single("a=1.0000000000000000e+39;")
    with pytest.raises(es.CodegenError, match="does not fit in single precision"):
        post.to_single("a=1.0000000000000000e-300;")


def test_unportable_call_is_refused():
    x = ca.SX.sym("x")
    f = ca.Function("bad_f", [x], [ca.erfinv(x)])
    with pytest.raises(es.CodegenError, match=r"erfinv\(\)"):
        codegen.generate_source("bad", [f])


def test_bad_real_is_refused(designs):
    with pytest.raises(es.CodegenError, match="real must be one of double, float"):
        codegen.generate(designs["manipulator_time_varying"], "half")


def _committed(rel_path):
    """A file as committed (git HEAD) when this is a git checkout, else as on disk.

    CI first runs the README's main job, which regenerates generated/ in place;
    comparing with HEAD keeps this check honest after that.
    """
    import subprocess

    try:
        r = subprocess.run(["git", "-C", ROOT, "show", f"HEAD:{rel_path}"], capture_output=True, timeout=30)
        if r.returncode == 0:
            return r.stdout.decode("utf-8")
        inside = subprocess.run(["git", "-C", ROOT, "rev-parse", "--is-inside-work-tree"], capture_output=True)
        if inside.returncode == 0:
            return None  # a git checkout where the file is not committed
    except (OSError, subprocess.SubprocessError):
        pass
    path = os.path.join(ROOT, rel_path)
    if not os.path.exists(path):
        return None
    with open(path, encoding="utf-8") as fh:
        return fh.read()


@pytest.mark.parametrize("name", EXAMPLES)
def test_committed_generated_folder_is_current(name, tmp_path):
    """The committed folder is what this machine makes, rounding of the last written digit apart.

    (Another CPU or BLAS may cross a rounding boundary of a 6-digit diagnostic;
    :func:`esiac_sym.artifacts.compare_files` tells that from a real change.)
    """
    from esiac_sym.artifacts import compare_files
    from esiac_sym.workflow.stages import output_files

    path = os.path.join(ROOT, "examples", f"{name}.py")
    mf = es.load_model_file(path)
    files = output_files(es.design(mf.system, mf.design), os.path.basename(path))
    assert "design.json" in files and f"{name}.c" in files
    for rel in files:
        committed = _committed(f"generated/{name}/{rel}")
        assert committed is not None, f"generated/{name}/{rel} is not committed: run esiac-design examples/{name}.py"
        (tmp_path / rel).write_text(committed, encoding="utf-8")
    stale = compare_files(files, str(tmp_path))
    assert not stale, f"generated/{name} is stale (regenerate with esiac-design examples/{name}.py): {stale}"
