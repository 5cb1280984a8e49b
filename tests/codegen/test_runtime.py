"""The generated runtime (``<name>_esiac.c``): sample by sample against its Python semantics, and its contract.

:class:`esiac_sym.codegen.runtime.PyRuntime` evaluates the design's own CasADi functions (reference,
controller, cost integrand, the parametric MES step) with the runtime's rules; the C runs through the replay
driver of :mod:`esiac_sym.verify.targets.replay` (built with the strict flags, and under ASan/UBSan). Tolerances:
double 1e-12 relative to ``max(1, |y_i|)`` per entry, float 1e-5 relative to ``max(1, max |y|)`` per vector
(as the example-program test: single precision cancels inside the controller's vector).

Checked: outputs at every sample (status, u, delta_hat, J, cycles) on a smooth state sequence, double and
float, for a small pendulum (N = 40 samples per cycle, three MES forms, bounds) and the time-varying
manipulator (N = 4000); the MES update exactly once per cycle at its last sample; T_s not dividing t_f
refused (design and init); saturation and rate limit exact; NaN/Inf in x, yd, t at chosen samples handled
as documented (fallback u, cycle discarded, estimator kept); hold and reset; two contexts interleaved give
each one's results alone; the manifest's runtime entry and context size.
"""

from __future__ import annotations

import math
import shutil

import casadi as ca
import numpy as np
import pytest

import esiac_sym as es
from esiac_sym.codegen import runtime as cr
from esiac_sym.codegen.generate import generate
from esiac_sym.errors import DesignError
from esiac_sym.verify.targets import replay as target
from esiac_sym.verify.targets.sampled import config_array

CC = shutil.which("gcc") or shutil.which("clang") or shutil.which("cc")
pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler on PATH")
TOL = {"double": 1e-12, "float": 1e-5}
CODES = {nm: v for nm, v, _ in cr.STATUS}


def _pendulum(mes, reference="symbolic", sample_period=0.05, limits=None):
    x = ca.SX.sym("x", 2)
    system = es.System(name="rtpend", x=x, f=ca.vertcat(x[1], -9.8 * ca.sin(x[0])), g=ca.vertcat(0, 1), h=x[0],
                       domain=([-1.5, -5], [1.5, 5]), input_limits=limits)
    t = ca.SX.sym("t")
    ref = es.Reference.symbolic(t, 0.5 * ca.sin(t)) if reference == "symbolic" else es.Reference.runtime()
    return es.design(system, es.Design(reference=ref, gains=es.PoleGains([[-2, -3]]), uncertainty=es.Case1(),
                                       mes=mes, cost=es.QuadraticCost(weights=(1.0, 1.0)),
                                       sample_period=sample_period))


MES = {
    "esa_gen": es.DiscreteMESGen(alpha=[0.05], kappa=[0.5], omega=[9.9], t_f=2.0),
    "esa": es.DiscreteMES(a=[0.05], omega=[7.4], t_f=2.0),
    "filtered_bounded": es.FilteredMES(a=[0.05], gamma=[3.0], omega=[9.9], t_f=2.0, h=0.8, l=0.5,
                                       bounds=([-0.3], [0.2])),
}


@pytest.fixture(scope="module")
def pend():
    return {k: _pendulum(m) for k, m in MES.items()}


def _states(res, n_samples, seed=0):
    lo, hi = (np.asarray(b, dtype=float) for b in res.system.domain)
    rng = np.random.default_rng(seed)
    ph = rng.uniform(0, 6, lo.size)
    j = np.arange(n_samples)[:, None]
    return (lo + hi) / 2 + 0.3 * (hi - lo) * np.sin(0.07 * j + ph)


def _ops(res, X, yd=None, faults=()):
    lay = cr.runtime_layout(res)
    ops = []
    for j, x in enumerate(X):
        t = (j % lay.samples) * lay.T_s
        x = np.array(x, dtype=float)
        y = None if yd is None else np.array(yd[j], dtype=float)
        for (jj, what, v) in faults:
            if jj == j:
                if what == "x":
                    x[0] = v
                elif what == "yd":
                    y = y.copy()
                    y[0] = v
                elif what == "t":
                    t = v
        ops.append((target.OP_STEP if y is None else target.OP_STEP_YD, t, x, y))
    return ops


def _python(res, ops, real, config=None):
    """PyRuntime on the same inputs, rounded to the build's precision as the C holds them."""
    ft = np.float32 if real == "float" else np.float64
    py = cr.PyRuntime(res, config)
    if real == "float":
        py.cfg["T_s"] = float(np.float32(py.cfg["T_s"]))
    rows = []
    for op, t, x, yd in ops:
        if op == target.OP_RESET:
            py.reset()
            continue
        if op in (target.OP_HOLD, target.OP_LEARN):
            py.hold(op == target.OP_HOLD)
            continue
        st, u = py.step(float(ft(t)), np.asarray(x, dtype=ft).astype(float),
                        None if yd is None else np.asarray(yd, dtype=ft).astype(float))
        rows.append((st, u.copy(), py.delta_hat.copy(), py.last_cost, py.cycles))
    return rows


def _c(res, ops, real, config=None, flags=()):
    lay = cr.runtime_layout(res)
    cfg = cr.default_config(lay)
    cfg.update(config or {})
    return target.run_host(res, target.encode_inputs(lay, config_array(lay, cfg, real), ops, real), real, CC,
                           flags)


def _driver(folder, name, src) -> str:
    """Compile the C driver ``src`` against the generated rtpend files in ``folder`` (-Werror) and run it: stdout."""
    import subprocess

    (folder / f"{name}.c").write_text(src)
    exe = str(folder / f"{name}_run")
    subprocess.run([CC, "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-I", str(folder), "-o", exe,
                    str(folder / f"{name}.c"), str(folder / "rtpend.c"), str(folder / "rtpend_esiac.c"), "-lm"],
                   check=True)
    return subprocess.run([exe], stdout=subprocess.PIPE, text=True, check=True).stdout


def _close(a, b, real):
    """Entry by entry (double) or against the vector's scale (float: the controller's entries cancel)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    both_nan = np.isnan(a) & np.isnan(b)
    fin = np.abs(b[np.isfinite(b)])
    scale = np.maximum(1.0, np.abs(b)) if real == "double" else max(1.0, float(fin.max(initial=0.0)))
    return bool(np.all(both_nan | (np.abs(a - b) <= TOL[real] * scale)))


def _assert_same(c, rows, real):
    assert len(c.status) == len(rows)
    for j, (st, u, d, J, cyc) in enumerate(rows):
        assert c.status[j] == st, (j, c.status[j], st)
        assert _close(c.u[j], u, real), (j, c.u[j], u)
        assert _close(c.delta_hat[j], d, real), (j, c.delta_hat[j], d)
        assert _close([c.J[j]], [J], real), (j, c.J[j], J)
        assert c.cycles[j] == cyc


@pytest.mark.parametrize("real", ["double", "float"])
@pytest.mark.parametrize("form", list(MES))
def test_runtime_equals_python_sample_by_sample(pend, form, real):
    res = pend[form]
    lay = cr.runtime_layout(res)
    assert lay.samples == 40
    ops = _ops(res, _states(res, 3 * lay.samples + 7))
    c = _c(res, ops, real)
    _assert_same(c, _python(res, ops, real), real)
    assert int(np.sum(c.status == CODES["UPDATED"])) == 3
    assert np.all(np.isfinite(c.u))


@pytest.mark.slow
def test_the_bounds_hold_and_matter(pend):
    """The box of the filtered ES clips the estimate (its unbounded twin leaves it)."""
    res = pend["filtered_bounded"]
    ops = _ops(res, _states(res, 40 * 12, seed=3))
    c = _c(res, ops, "double")
    assert np.all(c.delta_hat >= -0.3 - 1e-15) and np.all(c.delta_hat <= 0.2 + 1e-15)
    free = _c(res, ops, "double", {"delta_lo": (-math.inf,), "delta_hi": (math.inf,)})
    rows = _python(res, ops, "double", {"delta_lo": (-math.inf,), "delta_hi": (math.inf,)})
    _assert_same(free, rows, "double")


@pytest.mark.slow
@pytest.mark.parametrize("real", ["double", "float"])
def test_manipulator_runtime_over_a_cycle(designs, real):
    res = designs["time_varying"]
    lay = cr.runtime_layout(res)
    ops = _ops(res, _states(res, lay.samples + 25))
    c = _c(res, ops, real)
    _assert_same(c, _python(res, ops, real), real)
    assert list(np.flatnonzero(c.status == CODES["UPDATED"])) == [lay.samples - 1]


def test_update_exactly_once_per_cycle_at_its_last_sample(pend):
    res = pend["esa_gen"]
    N = cr.runtime_layout(res).samples
    ops = _ops(res, _states(res, 5 * N + 3))
    c = _c(res, ops, "double")
    ends = np.flatnonzero(c.status == CODES["UPDATED"])
    assert list(ends) == [k * N + N - 1 for k in range(5)]
    assert list(c.cycles[ends]) == [1, 2, 3, 4, 5] and np.all(np.diff(c.cycles) >= 0)
    changed = np.flatnonzero(np.any(np.diff(c.delta_hat, axis=0) != 0, axis=1)) + 1
    assert set(changed) <= set(ends)  # the estimate changes at the cycle's last sample only
    assert np.all(np.isnan(c.J[:N - 1])) and np.isfinite(c.J[N - 1])


def test_cycle_cost_is_the_stated_quadrature(pend):
    """J = T_s (sum F_j - F_0/2 + F_(N-1)/2), from the cost integrand at the samples (an independent sum)."""
    res = pend["esa"]
    lay = cr.runtime_layout(res)
    X = _states(res, lay.samples)
    c = _c(res, _ops(res, X), "double")
    yd = [np.array(res.reference.generator(j * lay.T_s)).ravel() for j in range(lay.samples)]
    F = np.array([float(res.cost_integrand(x, y)) for x, y in zip(X, yd)])
    want = lay.T_s * (F.sum() - F[0] / 2 + F[-1] / 2)
    assert c.J[-1] == pytest.approx(want, rel=1e-13)


@pytest.mark.slow
def test_sample_period_must_divide_the_cycle(pend):
    with pytest.raises(DesignError, match=r"Design.sample_period = 0.03 does not divide the cycle time t_f = 2"):
        _pendulum(MES["esa"], sample_period=0.03)
    with pytest.raises(DesignError, match="sample_period"):
        es.Design(sample_period=-1.0)
    res = pend["esa"]
    for bad in ({"T_s": 0.03}, {"T_s": -0.05}, {"T_s": math.nan}, {"mes": (-0.05, 7.4)}, {"mes": (0.05, math.inf)},
                {"u_min": (1.0,), "u_max": (0.0,)}, {"du_max": (0.0,)}, {"delta_lo": (1.0,), "delta_hi": (1.0,)},
                {"fault_output_zero": 2}):
        c = _c(res, _ops(res, _states(res, 2)), "double", bad)
        assert list(c.status) == [CODES["E_CONFIG"]], bad
    ok = _c(res, _ops(res, _states(res, 2)), "double", {"T_s": 0.025})  # another divisor of t_f = 2
    assert list(ok.status) == [0, 0]


@pytest.mark.slow
@pytest.mark.parametrize("real", ["double", "float"])
def test_saturation_and_rate_limit_are_exact(real):
    res = _pendulum(MES["esa_gen"], limits=([-3.0], [2.5]))
    lay = cr.runtime_layout(res)
    assert lay.u_min == (-3.0,) and lay.u_max == (2.5,)  # the model's input limits are the default
    X = _states(res, 2 * lay.samples, seed=5) * 1.5
    cfg = {"du_max": (5.0,)}
    ops = _ops(res, X)
    c = _c(res, ops, real, cfg)
    _assert_same(c, _python(res, ops, real, cfg), real)
    u = c.u[:, 0]
    eps = 4e-7 if real == "float" else 1e-12
    assert np.all(u >= -3.0 - eps) and np.all(u <= 2.5 + eps)
    assert np.all(np.abs(np.diff(u)) <= 5.0 * lay.T_s * (1 + 1e-6) + eps)
    assert np.any(np.isclose(u, 2.5, atol=eps)) or np.any(np.isclose(u, -3.0, atol=eps))  # the limits acted
    assert np.any(np.isclose(np.abs(np.diff(u)), 5.0 * lay.T_s, rtol=1e-5))
    raw = _c(res, ops, real, {"u_min": (-math.inf,), "u_max": (math.inf,)})
    assert np.max(np.abs(raw.u)) > 3.0  # without them u leaves the box


@pytest.mark.parametrize("real", ["double", "float"])
@pytest.mark.parametrize("zero", [0, 1])
def test_nonfinite_inputs_never_reach_u_or_the_estimator(pend, real, zero):
    res = pend["esa_gen"]
    N = cr.runtime_layout(res).samples
    faults = [(5, "x", math.nan), (N + 3, "x", math.inf), (N + 9, "t", math.nan), (3 * N - 1, "x", -math.inf)]
    X = _states(res, 4 * N)
    ops = _ops(res, X, faults=faults)
    cfg = {"fault_output_zero": zero}
    c = _c(res, ops, real, cfg)
    _assert_same(c, _python(res, ops, real, cfg), real)
    for j, what, _ in faults:
        assert c.status[j] == (CODES["E_TIME"] if what == "t" else CODES["E_STATE"])
        assert np.all(c.u[j] == 0.0) if zero else np.array_equal(c.u[j], c.u[j - 1])
    # the faulty cycles 0, 1, 2 end with E_COST (the last at the faulty sample itself: the first fault wins)
    assert c.status[N - 1] == CODES["E_COST"] and c.status[2 * N - 1] == CODES["E_COST"]
    assert np.isnan(c.J[N - 1]) and np.array_equal(c.delta_hat[N - 1], c.delta_hat[0])
    assert c.status[4 * N - 1] == CODES["UPDATED"]  # a clean cycle learns again
    assert np.all(np.isfinite(c.u)) and np.all(np.isfinite(c.delta_hat))


@pytest.mark.parametrize("real", ["double", "float"])
def test_a_cost_that_overflows_discards_the_cycle(pend, real):
    """A finite but huge state makes F (and so J) overflow: the cycle ends with E_COST, the estimator kept."""
    res = pend["esa_gen"]
    N = cr.runtime_layout(res).samples
    huge = 1e200 if real == "double" else 1e30  # finite in the build's type; its square is not
    ops = _ops(res, _states(res, 2 * N), faults=[(N + 4, "x", huge)])
    c = _c(res, ops, real)
    if real == "double":  # PyRuntime computes in double: 1e30 squared overflows in float only
        _assert_same(c, _python(res, ops, real), real)
    assert c.status[N - 1] == CODES["UPDATED"]
    assert c.status[N + 4] in (CODES["OK"], CODES["E_CONTROL"])  # x is finite: no state fault
    assert c.status[2 * N - 1] == CODES["E_COST"] and np.isnan(c.J[2 * N - 1])
    assert np.array_equal(c.delta_hat[2 * N - 1], c.delta_hat[N - 1])


@pytest.mark.slow
def test_runtime_reference_needs_yd_and_checks_it():
    res = _pendulum(MES["esa"], reference="runtime")
    lay = cr.runtime_layout(res)
    assert not lay.symbolic_reference
    X = _states(res, lay.samples + 2)
    yd = [np.array([0.5 * math.sin(j * lay.T_s), 0.5 * math.cos(j * lay.T_s), -0.5 * math.sin(j * lay.T_s)])
          for j in range(len(X))]
    ops = _ops(res, X, yd=yd, faults=[(4, "yd", math.nan)])
    c = _c(res, ops, "double")
    _assert_same(c, _python(res, ops, "double"), "double")
    assert c.status[4] == CODES["E_REFERENCE"]
    no_yd = _c(res, _ops(res, X[:1]), "double")
    assert list(no_yd.status) == [CODES["E_ARG"]]


def test_hold_and_reset(pend):
    res = pend["esa_gen"]
    N = cr.runtime_layout(res).samples
    X = _states(res, 3 * N)
    ops = _ops(res, X[:N]) + [(target.OP_HOLD, 0.0, X[0], None)] + _ops(res, X[N:2 * N]) + \
        [(target.OP_LEARN, 0.0, X[0], None), (target.OP_RESET, 0.0, X[0], None)] + _ops(res, X[:N])
    c = _c(res, ops, "double")
    _assert_same(c, _python(res, ops, "double"), "double")
    assert c.status[2 * N - 1] == CODES["HELD"] and np.array_equal(c.delta_hat[2 * N - 1], c.delta_hat[N - 1])
    # after reset the first cycle is the first cycle again, bit for bit
    assert np.array_equal(c.u[2 * N:], c.u[:N]) and np.array_equal(c.delta_hat[2 * N:], c.delta_hat[:N])


def test_two_contexts_interleaved_equal_each_alone(pend, tmp_path):
    """One program, two contexts of two configurations stepped alternately: each as alone."""
    res = pend["esa_gen"]
    lay = cr.runtime_layout(res)
    folder = tmp_path / "two"
    folder.mkdir()
    for k, v in generate(res, "double").items():
        if k.endswith((".c", ".h")) and not k.startswith("example_"):
            (folder / k).write_text(v)
    src = """#include <stdio.h>
#include "rtpend_esiac.h"
int main(void) {
  rtpend_esiac_config a, b;
  rtpend_esiac_ctx ca, cb;
  double x[2], u[1];
  int j, k;
  rtpend_esiac_config_default(&a);
  rtpend_esiac_config_default(&b);
  b.mes[1] = 2.0 * b.mes[1];
  if (rtpend_esiac_init(&ca, &a) || rtpend_esiac_init(&cb, &b)) return 1;
  for (k = 0; k < 2; ++k) {
    for (j = 0; j < 3 * RTPEND_ESIAC_SAMPLES_PER_CYCLE; ++j) {
      x[0] = 0.3 * (j % 7) - 0.9; x[1] = 0.1 * (j % 5);
      if (k == 0 || j % 2 == 0) { rtpend_esiac_step(&ca, 0.05 * (j % 40), x, NULL, u); if (k) printf("a %.17g\\n", u[0]); }
      if (k == 0 || j % 2 == 1) { rtpend_esiac_step(&cb, 0.05 * (j % 40), x, NULL, u); if (k) printf("b %.17g\\n", u[0]); }
    }
    if (k == 0) { rtpend_esiac_reset(&ca); rtpend_esiac_reset(&cb); }
  }
  printf("da %.17g db %.17g\\n", rtpend_esiac_delta_hat(&ca)[0], rtpend_esiac_delta_hat(&cb)[0]);
  return 0;
}
"""
    out = _driver(folder, "two", src).split("\n")
    got_a = [float(s.split()[1]) for s in out if s.startswith("a ")]
    got_b = [float(s.split()[1]) for s in out if s.startswith("b ")]
    # each context alone: its own steps (the even / odd samples of the sequence), by PyRuntime
    for which, got, cfg in (("a", got_a, None), ("b", got_b, {"mes": (lay.mes_values[0], 2 * lay.mes_values[1],
                                                                        lay.mes_values[2])})):
        par = 0 if which == "a" else 1
        ops = []
        for j in range(3 * lay.samples):
            if j % 2 == par:
                ops.append((0, 0.05 * (j % 40), [0.3 * (j % 7) - 0.9, 0.1 * (j % 5)], None))
        rows = _python(res, ops, "double", cfg)
        assert np.allclose(got, [r[1][0] for r in rows], rtol=1e-12, atol=1e-12)
    assert got_a != got_b


def test_a_context_init_did_not_make_is_refused(pend, tmp_path):
    """Garbage memory (every byte 0xAB, or 0xFF), a zeroed context, a context whose sample counter was overwritten:
    E_ARG and nothing written to u; the same memory after init steps (OK), and reset does not revive garbage."""
    res = pend["esa_gen"]
    folder = tmp_path / "garbage"
    folder.mkdir()
    for k, v in generate(res, "double").items():
        if k.endswith((".c", ".h")) and not k.startswith("example_"):
            (folder / k).write_text(v)
    src = """#include <stdio.h>
#include <string.h>
#include "rtpend_esiac.h"
static int step(rtpend_esiac_ctx* c) {
  double x[2] = {0.1, 0.2}, u[1] = {-7.0};
  int s = rtpend_esiac_step(c, 0.0, x, NULL, u);
  return s == RTPEND_ESIAC_E_ARG && u[0] != -7.0 ? 99 : s;  /* refused but u written: a failure */
}
int main(void) {
  rtpend_esiac_config cfg;
  rtpend_esiac_ctx c;
  int fill[3] = {0xAB, 0xFF, 0x00}, k;
  rtpend_esiac_config_default(&cfg);
  for (k = 0; k < 3; ++k) {
    memset(&c, fill[k], sizeof c);
    rtpend_esiac_reset(&c);
    printf("garbage%d %d\\n", k, step(&c));
  }
  if (rtpend_esiac_init(&c, &cfg) != RTPEND_ESIAC_OK) return 1;
  printf("init %d\\n", step(&c));
  memset(&c.sample, 0xFF, sizeof c.sample);
  printf("counter %d\\n", step(&c));
  if (rtpend_esiac_init(&c, &cfg) != RTPEND_ESIAC_OK) return 1;
  cfg.T_s = -1.0;
  k = rtpend_esiac_init(&c, &cfg);
  printf("bad_init %d %d\\n", k, step(&c));
  return 0;
}
"""
    out = dict(line.split(" ", 1) for line in _driver(folder, "garbage", src).strip().splitlines())
    e_arg = str(CODES["E_ARG"])
    assert out == {"garbage0": e_arg, "garbage1": e_arg, "garbage2": e_arg, "init": str(CODES["OK"]),
                   "counter": e_arg, "bad_init": f"{CODES['E_CONFIG']} {e_arg}"}, out


@pytest.mark.slow
def test_sanitizers_find_nothing(pend):
    cc = shutil.which("clang") or shutil.which("gcc")
    res = pend["filtered_bounded"]
    N = cr.runtime_layout(res).samples
    ops = _ops(res, _states(res, 3 * N), faults=[(7, "x", math.nan), (N + 1, "t", math.inf)])
    ops += [(target.OP_HOLD, 0, [0, 0], None), (target.OP_RESET, 0, [0, 0], None)] + _ops(res, _states(res, N))
    flags = ["-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-fno-omit-frame-pointer", "-g"]
    try:
        c = target.run_host(res, target.encode_inputs(cr.runtime_layout(res), config_array(
            cr.runtime_layout(res), cr.default_config(cr.runtime_layout(res))), ops, "double"), "double", cc, flags)
    except es.errors.CodegenError as exc:
        if "sanitize" in str(exc) and "cannot find" in str(exc):
            pytest.skip(f"{cc} has no sanitizer runtime here: {exc}")
        raise
    _assert_same(c, _python(res, ops, "double"), "double")


def test_manifest_runtime_entry_drives_the_runtime(designs):
    """manifest.json alone: names, sizes, T_s, samples, status codes; the context size as the C's sizeof."""
    import json

    for key in ("time_varying", "state_dependent"):
        res = designs[key]
        for real in ("double", "float"):
            files = generate(res, real)
            man = json.loads(files["manifest.json"])
            rt = man["runtime"]
            assert rt["available"] and rt["header"] in files and rt["sources"][0] in files
            assert rt["sources"][0] in man["sources"]
            assert rt["T_s"] == res.sample_period and rt["samples_per_cycle"] == res.samples_per_cycle
            assert rt["status"]["E_STATE"]["value"] == -4 and rt["status"]["UPDATED"]["value"] == 1
            name = res.system.name
            assert f"#define {name.upper()}_ESIAC_CONTEXT_BYTES {rt['context_bytes']} " in files[rt["header"]]
            for fn in rt["functions"].values():
                assert f" {fn}(" in files[rt["header"]]
    assert designs["state_dependent"].sample_period == pytest.approx(1e-4)
    assert designs["time_varying"].sample_period == pytest.approx(1e-3)


def test_no_runtime_without_a_discrete_mes():
    res = _pendulum(es.ContinuousMES(a=[0.01], omega=[9.9]), sample_period=None)
    import json

    man = json.loads(generate(res)["manifest.json"])
    assert man["runtime"]["available"] is False and "discrete MES" in man["runtime"]["reason"]
    assert "rtpend_esiac.c" not in generate(res)
