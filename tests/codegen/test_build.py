"""``example_<name>`` built with make and with CMake, double and float, for every shape of design.

The example program calls every generated ``<symbol>_eval`` on fixed inputs and prints each call
(``symbol in=[...] ... -> out=[...]``). Its shape of call is what broke once: one-element arguments were
passed by value and declared as scalars, so a design with a one-parameter MES (``state[1]``) did not compile.
Every design here is built with both tools in both precisions, with the Makefile's strict warnings as
errors, run, and each printed line is compared entry by entry (inputs and outputs) with

* :func:`esiac_sym.codegen.folder_files.replay_example`: the same sequence of calls evaluated by CasADi in Python,
  values rounded to the build's precision at every call as the C program holds them, printed with 17 digits;
* the design's own function for that role (:func:`cdriver.reference_function`: ``result.controller.controller``,
  ``result.mes.step`` ..., not the simplified copy handed to the code generator) at the inputs the program
  printed.

Tolerances, per printed vector ``y`` and entry: double ``|c - y| <= 1e-12 max(1, |y|)`` (the generated code
rewrites sin/cos of angle sums, which changes rounding by about 1e-16); float
``|c - y| <= 1e-5 max(1, max |y|)`` (single precision is 6e-8; the slack covers cancellation inside a vector).

Shapes: a SISO Case 1 pendulum with one MES parameter (the README's design, discrete ``esa_gen``; and with the
continuous eq. ``mes``, whose ``mes_rhs`` the example integrates by Euler with a one-entry state), a square MIMO
model that is not mechanical (r = (2, 1)), a p > m model (3 inputs, 1 output, runtime reference), a nominal
design (empty ``delta_hat``, no MES) and both manipulator examples. ``-m "not slow"`` keeps the pendulum in
double built with make.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess

import casadi as ca
import numpy as np
import pytest

import esiac_sym as es
from esiac_sym.artifacts import write_folder
from esiac_sym.codegen import folder_files as cfiles, generate as codegen
from esiac_sym.codegen.runtime import runtime_layout

import systems
from cdriver import need, reference_function

CC = next((cc for cc in ("gcc", "clang", "cc") if shutil.which(cc)), None)
#: CMake builds with the other compiler when both are installed.
CMAKE_CC = "clang" if CC == "gcc" and shutil.which("clang") else CC
TOLERANCE = {"double": 1e-12, "float": 1e-5}

pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler (gcc, clang or cc) on PATH")


def _pendulum(name: str, mes, **extra) -> es.DesignResult:
    """The README's pendulum: x = (theta, omega), theta'' = -9.8 sin(theta) + u, y = theta (r = 2, one parameter)."""
    x = ca.SX.sym("x", 2)
    system = es.System(name=name, x=x, f=ca.vertcat(x[1], -9.8 * ca.sin(x[0])), g=ca.vertcat(0, 1), h=x[0],
                       domain=([-1.5, -5], [1.5, 5]), state_names=["theta", "omega"], input_names=["torque"],
                       output_names=["theta"], **extra)
    t = ca.SX.sym("t")
    return es.design(system, es.Design(reference=es.Reference.symbolic(t, ca.sin(t)), gains=es.PoleGains([[-2, -2]]),
                                       uncertainty=es.Case1(), mes=mes, cost=es.QuadraticCost(weights=(1.0, 1.0))))


def _mimo() -> es.DesignResult:
    """tests/systems.mimo_mixed: 2 x 2, r = (2, 1), A = [[1, 0], [x1, 1]]; units on some entries only."""
    s, _, _, _ = systems.mimo_mixed()
    s = es.System(name="mimo", x=s.x, f=s.f, g=s.g, h=s.h, domain=s.domain, state_units=["m", "m/s", ""],
                  output_units=["m", ""], time_unit="ms")
    t = ca.SX.sym("t")
    return es.design(s, es.Design(reference=es.Reference.symbolic(t, ca.vertcat(0.5 * ca.sin(t), 0.3 * ca.cos(t))),
                                  gains=es.PoleGains([[-2, -2], [-3]]), uncertainty=es.Case1(),
                                  mes=es.DiscreteMESGen(alpha=[0.01, 0.01], kappa=[0.01, 0.01], omega=[9.9, 9.8],
                                                        t_f=4.0)))


def _wide() -> es.DesignResult:
    """tests/systems.wide: p = 3 > m = 1, A = [1, 1, cos x1] (right inverse); yd given at run time."""
    s, _, _, _ = systems.wide()
    return es.design(s, es.Design(reference=es.Reference.runtime(), uncertainty=es.Case1(),
                                  mes=es.DiscreteMES(a=[0.05], omega=[7.4], t_f=4.0)))


def _nominal() -> es.DesignResult:
    """tests/systems.siso_rd3, nominal: delta_hat has no entry, there is no MES."""
    s, _, _, _ = systems.siso_rd3()
    t = ca.SX.sym("t")
    return es.design(s, es.Design(reference=es.Reference.symbolic(t, 0.2 * ca.sin(t)), uncertainty=None, mes=None))


DESIGNS = {
    "pendulum": lambda: _pendulum("pendulum", es.DiscreteMESGen(alpha=[0.01], kappa=[0.01], omega=[9.9], t_f=4.0)),
    "pendulum_continuous": lambda: _pendulum(
        "pendulum_continuous", es.ContinuousMES(a=[0.01], omega=[9.9]), state_units=["rad", "rad/s"],
        input_units=["N m"], output_units=["rad"], input_limits=([-20.0], [float("inf")])),
    "mimo": _mimo,
    "wide": _wide,
    "nominal": _nominal,
    "manipulator_state_dependent": None,  # tests/conftest.py's session fixture `designs`
    "manipulator_time_varying": None,
}
FAST = {("pendulum", "double", "make")}
CASES = [pytest.param(key, real, tool, id=f"{key}-{real}-{tool}",
                      marks=() if (key, real, tool) in FAST else pytest.mark.slow)
         for key in DESIGNS for real in codegen.REALS for tool in ("make", "cmake")]


@pytest.fixture(scope="module")
def result(request):
    """``result(key)``: the design, built once per module (the manipulators from the session fixture)."""
    cache = {}

    def get(key):
        if key not in cache:
            if DESIGNS[key] is None:
                cache[key] = request.getfixturevalue("designs")[key.replace("manipulator_", "")]
            else:
                cache[key] = DESIGNS[key]()
        return cache[key]

    return get


@pytest.fixture(scope="module")
def folder(result, tmp_path_factory):
    """``folder(key, real)``: the generated folder, written once per module."""
    base = tmp_path_factory.mktemp("examples")
    cache = {}

    def get(key, real):
        if (key, real) not in cache:
            cache[key, real] = write_folder(str(base / real / key), codegen.generate(result(key), real))
        return cache[key, real]

    return get


def _run(argv, cwd=None) -> str:
    proc = subprocess.run(argv, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, check=False,
                          timeout=300)
    if proc.returncode != 0:
        pytest.fail(f"{' '.join(map(str, argv))} exited with {proc.returncode}:\n{proc.stdout[-4000:]}")
    return proc.stdout


def _build(tool: str, src: str, work, name: str) -> str:
    """Build ``example_<name>`` from the folder ``src`` with ``tool``, warnings as errors; its path."""
    if need(tool) is None:
        pytest.skip(f"{tool} not installed (needed to build example_{name} with {tool})")
    if tool == "make":  # in a copy: make builds in place
        shutil.copytree(src, work)
        with open(os.path.join(src, "Makefile"), encoding="utf-8") as fh:
            flags = re.search(r"^CFLAGS \?= (.*)$", fh.read(), re.M).group(1)
        _run(["make", "-j2", f"CC={CC}", f"CFLAGS={flags} -Werror"], cwd=work)
        return str(work / f"example_{name}")
    build = work / "build"
    _run(["cmake", "-S", src, "-B", str(build), f"-DCMAKE_C_COMPILER={CMAKE_CC}", "-DCMAKE_C_FLAGS=-Werror",
          "-DCMAKE_BUILD_TYPE=Release"])
    _run(["cmake", "--build", str(build), "-j", "2"])
    return str(build / f"example_{name}")


_VECTOR = re.compile(r"(\w+)=\[([^\]]*)\]")


def _vectors(text):
    return [(m.group(1), np.array([float(v) for v in m.group(2).split(",") if v.strip()]))
            for m in _VECTOR.finditer(text)]


def _parse(lines):
    """``[(symbol, [(name, values)...] inputs, [(name, values)...] outputs)]`` of printed lines."""
    calls = []
    for line in lines:
        sym, _, rest = line.strip().partition(" ")
        ins, sep, outs = rest.partition(" -> ")
        assert sep, f"no ' -> ' in {line!r}"
        calls.append((sym, _vectors(ins), _vectors(outs)))
    return calls


def _close(got: np.ndarray, want: np.ndarray, real: str) -> bool:
    if got.shape != want.shape:
        return False
    finite = np.abs(want[np.isfinite(want)])
    scale = np.maximum(1.0, np.abs(want)) if real == "double" else max(1.0, float(finite.max(initial=0.0)))
    both_nan = np.isnan(got) & np.isnan(want)  # the runtime's J before its first cycle ends
    return bool(np.all((np.abs(got - want) <= TOLERANCE[real] * scale) | both_nan))  # any other NaN fails


def _expected(res, real: str):
    funcs = codegen.c_functions(res)
    ctx = cfiles.Context(name=res.system.name, real=real, funcs=funcs, work={}, registers={}, tool_version="",
                         casadi_version="", result=res, runtime=runtime_layout(res))
    return ctx, cfiles.replay_example(ctx, digits=17)


def check_output(res, real: str, text: str) -> None:
    """The program's lines against :func:`replay_example` and against the design's own functions."""
    ctx, want_lines = _expected(res, real)
    got, want = _parse(text.strip().splitlines()), _parse(want_lines)
    assert [c[0] for c in got] == [c[0] for c in want], "the program makes other calls than the replay"
    roles = {g.symbol: g.role for g in ctx.funcs}
    for n, ((sym, g_in, g_out), (_, w_in, w_out)) in enumerate(zip(got, want)):
        for (a, c), (b, y) in zip(g_in + g_out, w_in + w_out):
            assert a == b and _close(c, y, real), f"call {n} {sym}: {a}={c.tolist()}, the design gives {y.tolist()}"
        if sym == f"{res.system.name}_esiac_step":  # the runtime: compared with PyRuntime above
            continue
        f = reference_function(res, roles[sym])  # the design's function at the inputs the program printed
        outs = f(*[ca.DM(v.reshape(-1, 1)) for _, v in g_in])
        outs = [outs] if f.n_out() == 1 else outs
        for (a, c), y in zip(g_out, outs):
            y = np.array(y, dtype=float).ravel()
            assert _close(c, y, real), f"call {n} {sym}: {a}={c.tolist()}, {roles[sym]} of the design gives {y}"


@pytest.mark.parametrize("key, real, tool", CASES)
def test_example_builds_runs_and_prints_the_design(result, folder, tmp_path, key, real, tool):
    res, src = result(key), folder(key, real)
    name = res.system.name
    before = sorted(os.listdir(src))
    exe = _build(tool, src, tmp_path / "work", name)
    proc = subprocess.run([exe], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, timeout=60, check=False)
    assert proc.returncode == 0 and proc.stderr == "", (proc.returncode, proc.stderr)
    check_output(res, real, proc.stdout)
    assert sorted(os.listdir(src)) == before, "the build wrote into the generated folder"


def test_check_output_is_not_vacuous(result):
    """A perturbed entry (by the tolerance times 10) or a missing call fails the comparison."""
    res = result("pendulum")
    for real in codegen.REALS:
        _, lines = _expected(res, real)
        check_output(res, real, "\n".join(lines))
        sym, _, outs = _parse(lines[1:2])[0]  # the controller: u[1]
        u = float(outs[0][1][0]) * (1 + 10 * TOLERANCE[real]) + 10 * TOLERANCE[real]
        bad = f"{lines[1].partition(' -> ')[0]} -> {outs[0][0]}=[{u!r}]"
        with pytest.raises(AssertionError, match=f"call 1 {sym}"):
            check_output(res, real, "\n".join([lines[0], bad] + lines[2:]))
        with pytest.raises(AssertionError, match="other calls"):
            check_output(res, real, "\n".join(lines[:-1]))


@pytest.mark.parametrize("key", list(DESIGNS))
def test_every_eval_argument_is_an_array(result, folder, key):
    """The header's ``_eval`` prototypes: every argument an array of its length, size 1 included."""
    res = result(key)
    name = res.system.name
    with open(os.path.join(folder(key, "double"), f"{name}.h"), encoding="utf-8") as fh:
        header = fh.read()
    protos = dict(re.findall(rf"^int ({name}_\w+)_eval\(([^)]*)\);$", header, re.M))
    funcs = codegen.c_functions(res)
    assert sorted(protos) == sorted(g.symbol for g in funcs)
    rt = f"{name}_real"
    for g in funcs:
        want = [f"const {rt}* {a}" if s == 0 else f"const {rt} {a}[{s}]" for a, s, _ in g.inputs]
        want += [f"{rt}* {a}" if s == 0 else f"{rt} {a}[{s}]" for a, s, _ in g.outputs]
        assert protos[g.symbol].split(", ") == want
    assert "by value" not in header
    if any(s == 1 for g in funcs for _, s, _ in g.inputs + g.outputs):
        assert re.search(rf"\b{rt} \w+\[1\]", header)
