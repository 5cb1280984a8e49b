"""Property-based tests (hypothesis): systems with a known answer, and corrupted model files.

1. **Known answer by construction.** Integrator chains of random lengths with
   random smooth couplings that only look down their own chain,
   ``x_{i,j}' = x_{i,j+1} + phi_ij(x_{i,1..j})``, the input entering the last
   state of each chain through ``B(x)`` (m x p, well conditioned on the box), and
   ``y_i = x_{i,1}``: the vector relative degree is the chain lengths, ``A(x) =
   B(x)`` and ``sum r_i = n``. A random invertible change of coordinates
   ``x = T z`` keeps the relative degree and gives ``A_z(z) = B(T z)``.
   :func:`esiac_sym.linearize` must find exactly that.
2. **Corrupted model files.** A valid model file with one or two random
   corruptions (wrong shapes, stray symbols, non-finite constants, bad
   options, bad scenarios, a model that exits or raises): ``esiac-design``
   must end in exactly one error line ``esiac-design: error: ...`` with the
   documented exit code, never an internal error, and leave the previous
   output folder byte-identical.

Budget: the ``ci`` profile (default) runs in about a minute on 2 cores; set
``ESIAC_FUZZ=long`` for a longer search (``ESIAC_FUZZ=long python -m pytest
tests/e2e/test_fuzz.py``). A failure it finds is kept as a regular test
(``tests/model/test_model_file.py``, ``tests/synthesis/test_assumption_checks.py``, or the
``@example`` list below).
"""

from __future__ import annotations

import os

import casadi as ca
import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, assume, example, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

import esiac_sym as es  # noqa: E402

_HEALTH = [HealthCheck.too_slow, HealthCheck.function_scoped_fixture]
#: ci: a fixed, derandomized budget (about a minute in all); long: ten times more, new examples every run
LONG = os.environ.get("ESIAC_FUZZ", "ci") == "long"


def budget(n: int):
    """Hypothesis settings for ``n`` examples in CI (``10 n`` with ``ESIAC_FUZZ=long``)."""
    if LONG:
        return settings(max_examples=10 * n, deadline=None, suppress_health_check=_HEALTH)
    return settings(max_examples=n, deadline=None, database=None, derandomize=True, suppress_health_check=_HEALTH)

FAST = es.LinearizationOptions(random_points=60, grid_points=64, max_corners=16)


# ------------------------------------------------------------------------------------------ known answer
def _chain_system(rd, p, seed, transform):
    """The system described in the module docstring; returns ``(system, B_of_x, T)``."""
    rng = np.random.default_rng(seed)
    n, m = sum(rd), len(rd)
    xs = ca.SX.sym("x", n)
    f = [None] * n
    start = np.cumsum([0] + list(rd))[:-1]
    for i, r in enumerate(rd):
        chain = [xs[start[i] + j] for j in range(r)]
        for j in range(r):
            own = chain[: j + 1]
            c = rng.uniform(-0.5, 0.5, 3)
            phi = c[0] * ca.sin(own[-1]) + c[1] * ca.tanh(own[0]) + c[2] * own[0] * own[-1]
            f[start[i] + j] = (chain[j + 1] if j < r - 1 else 0) + phi
        # the last state may depend on everything (a_i(x))
        f[start[i] + r - 1] += 0.3 * ca.cos(ca.sum1(xs)) * rng.uniform(-1, 1)
    B0 = np.eye(m, p) + 0.2 * rng.standard_normal((m, p))
    coup = rng.uniform(-0.05, 0.05, (m, p))
    B = ca.SX(B0) + ca.SX(coup) * ca.sin(xs[0])
    g = ca.SX.zeros(n, p)
    for i, r in enumerate(rd):
        g[start[i] + r - 1, :] = B[i, :]
    h = ca.vertcat(*[xs[start[i]] for i in range(m)])
    f = ca.vertcat(*f)
    Bfun = ca.Function("B", [xs], [B])
    T = np.eye(n)
    if transform:
        T = np.eye(n) + 0.3 * rng.standard_normal((n, n))
        while np.linalg.cond(T) > 20:
            T = np.eye(n) + 0.3 * rng.standard_normal((n, n))
    z = ca.SX.sym("z", n)
    Ti = np.linalg.inv(T)
    sub = lambda e: ca.substitute(e, xs, ca.mtimes(ca.DM(T), z))  # noqa: E731
    system = es.System(name="chain", x=z, f=ca.mtimes(ca.DM(Ti), sub(f)), g=ca.mtimes(ca.DM(Ti), sub(g)),
                       h=sub(h), domain=([-1.0] * n, [1.0] * n))
    return system, Bfun, T, float(np.linalg.svd(B0, compute_uv=False)[-1])


@budget(150)
@given(rd=st.lists(st.integers(1, 3), min_size=1, max_size=3), extra=st.integers(0, 1),
       seed=st.integers(0, 2 ** 16), transform=st.booleans())
@pytest.mark.slow
@example(rd=[3], extra=0, seed=0, transform=True)
@example(rd=[1, 2], extra=1, seed=7, transform=False)
def test_linearize_finds_the_constructed_answer(rd, extra, seed, transform):
    m = len(rd)
    system, Bfun, T, smin = _chain_system(rd, m + extra, seed, transform)
    assume(smin >= 0.3)  # B0 far enough from singular for the small coupling to keep A full rank on the box
    lin = es.linearize(system, options=FAST)
    assert tuple(lin.relative_degree) == tuple(rd)
    assert lin.internal_dynamics_dim == 0
    rng = np.random.default_rng(seed + 1)
    for _ in range(5):
        zv = rng.uniform(-1, 1, sum(rd))
        A = np.array(lin.A(zv), dtype=float)
        np.testing.assert_allclose(A, np.array(Bfun(T @ zv), dtype=float), rtol=1e-9, atol=1e-9)


# ---------------------------------------------------------------------------------------- corruptions
VALID = '''import casadi as ca
import numpy as np
import esiac_sym as es

x = ca.SX.sym("x", 2)
F = ca.vertcat(x[1], -9.8 * ca.sin(x[0]))
G = ca.vertcat(0, 1)
H = x[0]
DOMAIN = ([-1.5, -5], [1.5, 5])
NAME = "fuzz"
NAMES = dict(state_names=["theta", "omega"], input_names=["torque"], output_names=["theta"])
OPTIONS = es.LinearizationOptions(random_points=60, grid_points=64, max_corners=16)
GAINS = es.PoleGains([[-2, -2]])
MES = es.DiscreteMESGen(alpha=[0.05], kappa=[0.05], omega=[9.9], t_f=4.0)
SCENARIOS = [es.Scenario("s", delta=[2.0], iterations=1)]
#CORRUPT#
t = ca.SX.sym("t")
system = es.System(name=NAME, x=x, f=F, g=G, h=H, domain=DOMAIN, **NAMES)
design = es.Design(reference=es.Reference.symbolic(t, ca.sin(t)), gains=GAINS, uncertainty=es.Case1(), mes=MES,
                   linearization=OPTIONS, scenarios=SCENARIOS)
'''

#: (label, code inserted at #CORRUPT#, needs --verify to be seen)
CORRUPTIONS = [
    ("g three rows", "G = ca.vertcat(0, 1, 0)", False),
    ("f wrong length", "F = ca.vertcat(x[1])", False),
    ("h a row", "H = ca.horzcat(x[0], x[1])", False),
    ("stray symbol", "k = ca.SX.sym('k')\nH = x[0] + k", False),
    ("nan constant", "F = ca.vertcat(x[1], float('nan') * x[0])", False),
    ("inf constant", "G = ca.vertcat(0, float('inf'))", False),
    ("mx state", "x = ca.MX.sym('x', 2)", False),
    ("domain reversed", "DOMAIN = ([1.5, 5], [-1.5, -5])", False),
    ("domain short", "DOMAIN = ([-1.5], [1.5])", False),
    ("domain nan", "DOMAIN = ([float('nan'), -5], [1.5, 5])", False),
    ("bad name", "NAME = '9lives'", False),
    ("keyword name", "NAME = 'while'", False),
    ("duplicate names", "NAMES = dict(state_names=['a', 'a'])", False),
    ("options nan", "OPTIONS = es.LinearizationOptions(zero_tol=float('nan'))", False),
    ("options negative", "OPTIONS = es.LinearizationOptions(random_points=-1)", False),
    ("options dict", "OPTIONS = {'zero_tol': 1e-9}", False),
    ("poles rhp", "GAINS = es.PoleGains([[2, -2]])", False),
    ("gains non-hurwitz", "GAINS = es.ExplicitGains([[1.0, -1.0]])", False),
    ("gains wrong count", "GAINS = es.ExplicitGains([[1.0]])", False),
    ("mes amplitude", "MES = es.DiscreteMESGen(alpha=[-0.05], kappa=[0.05], omega=[9.9], t_f=4.0)", False),
    ("mes size", "MES = es.DiscreteMESGen(alpha=[0.05, 0.1], kappa=[0.05, 0.1], omega=[9.9, 9.8], t_f=4.0)", False),
    ("mes nan", "MES = es.DiscreteMESGen(alpha=[0.05], kappa=[float('nan')], omega=[9.9], t_f=4.0)", False),
    ("mes tf", "MES = es.DiscreteMESGen(alpha=[0.05], kappa=[0.05], omega=[9.9], t_f=0.0)", False),
    ("singular A", "G = ca.vertcat(0, ca.sin(x[0]))", False),
    ("relative degree jumps", "G = ca.vertcat(0.5 * x[0], 1)", False),
    ("exit", "import sys\nsys.exit(0)", False),
    ("own argparse", "import argparse\nargparse.ArgumentParser().parse_args(['--bogus'])", False),
    ("base exception", "raise BaseException('model broken')", False),
    ("non-smooth h at a kink", "H = ca.fabs(x[0])", False),
    ("sqrt of a negative state", "F = ca.vertcat(x[1], ca.sqrt(x[0]))", False),
    ("repeated state symbol", "x = ca.vertcat(x[0], x[0])", False),
    ("raise", "raise RuntimeError('model broken')", False),
    ("syntax", "def (:", False),
    ("scenario x0 size", "SCENARIOS = [es.Scenario('s', delta=[2.0], x0=(0.0, 0.0, 0.0), iterations=1)]", True),
    ("scenario delta shape", "SCENARIOS = [es.Scenario('s', delta=[2.0, 1.0], iterations=1)]", True),
    ("scenario delta uses state", "SCENARIOS = [es.Scenario('s', delta=lambda t: x[0], iterations=1)]", True),
    ("no scenarios", "SCENARIOS = []", True),
]


def _snapshot(folder):
    out = {}
    for root, _, files in os.walk(folder):
        for f in files:
            p = os.path.join(root, f)
            with open(p, "rb") as fh:
                out[os.path.relpath(p, folder)] = fh.read()
    return out


def _restore(folder, snap):
    """``folder`` as in ``snap`` again (an earlier failing example must not spoil the next one)."""
    import shutil

    if _snapshot(folder) == snap:
        return
    if os.path.isdir(folder):
        shutil.rmtree(folder)
    for rel, data in snap.items():
        os.makedirs(os.path.dirname(os.path.join(folder, rel)), exist_ok=True)
        with open(os.path.join(folder, rel), "wb") as fh:
            fh.write(data)


@pytest.fixture(scope="module")
def previous(tmp_path_factory):
    """A valid model's output folders, written once; every corrupted run must leave them as they are."""
    from esiac_cli.main import main

    d = tmp_path_factory.mktemp("fuzz")
    (d / "fuzz.py").write_text(VALID, encoding="utf-8")
    code = main([str(d / "fuzz.py"), "--out", str(d / "out"), "--verify", "--reports", str(d / "rep"), "--no-sil"])
    assert code == 0
    return d, _snapshot(d / "out"), _snapshot(d / "rep")


def _run_corrupted(previous, capsys, picks):
    from esiac_cli.main import main

    d, out_before, rep_before = previous
    _restore(str(d / "out"), out_before)
    _restore(str(d / "rep"), rep_before)
    code = "\n".join(CORRUPTIONS[i][1] for i in picks)
    verify = any(CORRUPTIONS[i][2] for i in picks)
    path = d / "bad.py"
    path.write_text(VALID.replace("#CORRUPT#", code), encoding="utf-8")
    capsys.readouterr()
    args = [str(path), "--out", str(d / "out")]
    if verify:
        args += ["--verify", "--reports", str(d / "rep"), "--no-sil"]
    try:
        rc = main(args)
    except SystemExit as exc:  # the model's own sys.exit must not end the tool
        rc = f"SystemExit({exc.code}) escaped"
    err = capsys.readouterr().err
    labels = [CORRUPTIONS[i][0] for i in picks]
    lines = [line for line in err.splitlines() if line.strip()]
    assert rc == 1, f"{labels}: exit {rc}, stderr {err!r}"
    assert len(lines) == 1 and lines[0].startswith("esiac-design: error: "), f"{labels}: {err!r}"
    assert "internal error" not in lines[0], f"{labels}: {lines[0]}"
    assert str(path) in lines[0], f"{labels}: the error must name the file: {lines[0]}"
    assert _snapshot(d / "out") == out_before, f"{labels}: the previous output folder changed"
    assert _snapshot(d / "rep") == rep_before, f"{labels}: the previous report folder changed"


@pytest.mark.parametrize("pick", range(len(CORRUPTIONS)), ids=[c[0] for c in CORRUPTIONS])
def test_each_corruption_gives_one_error_line_and_keeps_the_previous_output(previous, capsys, pick):
    _run_corrupted(previous, capsys, [pick])


@budget(40)
@given(picks=st.lists(st.integers(0, len(CORRUPTIONS) - 1), min_size=2, max_size=3, unique=True))
def test_combined_corruptions_give_one_error_line_and_keep_the_previous_output(previous, capsys, picks):
    _run_corrupted(previous, capsys, picks)
