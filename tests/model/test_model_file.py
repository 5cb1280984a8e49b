"""The model file's boundary and the user's objects: what a model file can do to the tool, and what it can hand it.

1. **The boundary** (the real ``esiac-design`` in a subprocess): a model that calls
   ``sys.exit``, runs its own ``argparse`` or raises a ``BaseException`` ends in
   exactly one error line ``esiac-design: error: FILE:LINE: ...``, exit 1, nothing
   written; the model sees ``sys.argv == [path]``; the process state it changes is
   restored (in-process, through :func:`esiac_sym.load_model_file`).
2. **Expressions**: lists, nested lists, NumPy float and object arrays, DM and
   numbers are accepted where a column or matrix is expected (checked against the
   hand-written SX by evaluation); MX, None, strings, complex numbers, ragged rows
   and a state with a repeated symbol are refused by name, with no CasADi warning.
3. **Options validated when built**: every spec object refuses wrong types,
   NaN/inf, wrong signs where the sign does not depend on the system, bad counts
   and empty sequences in its constructor, naming the class and field.
4. **Default MES frequencies**: for n = 1..80 (and several ``t_f``) they satisfy
   the lemma's conditions and the discrete aliasing conditions, checked by an
   independent brute-force test here (which the old default ``9.9 - 0.1 i`` fails),
   and the vectorized :func:`check_frequencies` reports the same first violation as
   the plain triple loop it replaced.
"""

from __future__ import annotations

import logging
import math
import os
import re
import signal
import subprocess
import sys
import warnings

import casadi as ca
import numpy as np
import pytest

import esiac_sym as es
from esiac_sym.synthesis.estimator.mes import check_frequencies, default_frequencies
from esiac_sym.synthesis.pipeline import DEFAULT_T_F, default_mes

CMD = [sys.executable, "-m", "esiac_cli.main"]
HEAD = "import sys\nimport casadi as ca\nimport esiac_sym as es\nx = ca.SX.sym('x', 2)\n"
SYSTEM = ("system = es.System(name='bnd', x=x, f=ca.vertcat(x[1], -x[0]), g=ca.vertcat(0, 1), h=x[0], "
          "domain=([-1, -1], [1, 1]))\n")


def _cli(tmp_path, source, *args):
    """Write ``model.py`` into an empty folder, run esiac-design there; (result, model path)."""
    model = tmp_path / "model.py"
    model.write_text(source)
    r = subprocess.run(CMD + [str(model), *args], capture_output=True, text=True, cwd=tmp_path, timeout=120)
    return r, str(model)


def _one_error_line(r, path) -> tuple:
    """The (line, rest) of the single error line; fails unless stderr is exactly that line."""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert "Traceback" not in r.stderr and "internal error" not in r.stderr, r.stderr
    m = re.match(r"^esiac-design: error: (?P<file>[^:]+):(?P<line>\d+): (?P<rest>.+)$", lines[0])
    assert m and m.group("file") == path, lines[0]
    return int(m.group("line")), m.group("rest")


def _written(tmp_path) -> list:
    return sorted(p.name for p in tmp_path.iterdir() if p.name != "model.py")


# ------------------------------------------------------------------------------------------- 1. the boundary
# (id, source, line of the culprit, pattern of the reason)
BOUNDARY = [
    ("exit0", HEAD + SYSTEM + "sys.exit(0)\n", 6, r"^model file called sys\.exit\(0\); a model file must run to its end"),
    ("exit_none", HEAD + "raise SystemExit\n", 5, r"^model file called sys\.exit\(\)"),
    ("exit_str_in_function", HEAD + "def main():\n    sys.exit('bye')\n\n\nmain()\n", 6,
     r"^model file called sys\.exit\('bye'\)"),
    ("builtin_exit", HEAD + "exit(3)\n", 5, r"^model file called sys\.exit\(3\)"),
    ("argparse_required", HEAD + "import argparse\np = argparse.ArgumentParser()\np.add_argument('--n', required=True)\n"
                                 "args = p.parse_args()\n", 8,
     r"^model file called sys\.exit\(2\) \(its last line on stderr: 'model\.py: error: the following arguments "
     r"are required: --n'\)"),
    ("argparse_bogus", HEAD + "import argparse\nargparse.ArgumentParser().parse_args(['--bogus'])\n", 6,
     r"^model file called sys\.exit\(2\) \(its last line on stderr: 'model\.py: error: unrecognized arguments: "
     r"--bogus'\)"),
    ("base_exception", HEAD + "\n\nraise BaseException('model broken')\n", 7,
     r"^model file raised BaseException: model broken$"),
    ("generator_exit", HEAD + "raise GeneratorExit('odd')\n", 5, r"^model file raised GeneratorExit: odd$"),
    ("design_linearization_dict", HEAD + SYSTEM + "design = es.Design(linearization={'zero_tol': 1e-9})\n", 6,
     r"^Design\.linearization must be an es\.LinearizationOptions, got dict$"),
    ("repeated_state", HEAD + "x = ca.vertcat(x[0], x[1], x[0])\n"
                              "system = es.System(name='r', x=x, f=[x[1], -x[0], 0], g=[0, 1, 0], h=x[0], "
                              "domain=([-1] * 3, [1] * 3))\n", 6,
     r"^x\[2\] repeats the symbol x_0 of x\[0\]; every state must be its own symbol"),
    ("object_array_refused_value", HEAD + "import numpy as np\nsystem = es.System(name='o', x=x, "
                                          "f=np.array([x[1], None]), g=[0, 1], h=x[0], domain=([-1, -1], [1, 1]))\n",
     6, r"^f\[1\] must be a number or a casadi\.SX expression, got None$"),
]


@pytest.mark.parametrize("case", BOUNDARY, ids=[c[0] for c in BOUNDARY])
def test_boundary_is_one_error_line_exit_1_nothing_written(tmp_path, case):
    _id, source, line, pattern = case
    r, path = _cli(tmp_path, source)
    assert r.returncode == 1, (r.returncode, r.stderr)
    got_line, rest = _one_error_line(r, path)
    assert got_line == line, (got_line, rest)
    assert re.search(pattern, rest), rest
    assert r.stdout == "" and _written(tmp_path) == []


def test_keyboard_interrupt_in_a_model_is_still_an_interrupt(tmp_path):
    r, path = _cli(tmp_path, HEAD + "raise KeyboardInterrupt\n")
    assert r.returncode == 130, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"esiac-design: error: {path}: interrupted"), r.stderr


@pytest.mark.slow
def test_model_with_own_argparse_sees_only_its_path_and_designs(tmp_path):
    """The tool's own options (--no-codegen, --out) are not the model's: its argparse gets defaults; its stderr is kept."""
    model = tmp_path / "model.py"
    source = (HEAD + "import argparse\np = argparse.ArgumentParser()\np.add_argument('--k', type=float, default=2.0)\n"
              f"args = p.parse_args()\nif sys.argv != [{str(model)!r}]:\n    raise RuntimeError(f'argv {{sys.argv}}')\n"
              "print('model note: k =', args.k, file=sys.stderr)\n" + SYSTEM)
    r, path = _cli(tmp_path, source, "--no-codegen", "--out", str(tmp_path / "out"))
    assert r.returncode == 0, r.stderr
    assert r.stderr.strip() == "model note: k = 2.0"  # replayed once the model ran to its end
    assert (tmp_path / "out" / "design.json").exists()


@pytest.mark.slow
def test_model_that_changes_directory_still_writes_where_the_user_ran_it(tmp_path):
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    r, _ = _cli(tmp_path, HEAD + f"import os\nos.chdir({str(elsewhere)!r})\n" + SYSTEM, "--no-codegen")
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "generated" / "bnd" / "design.json").exists()
    assert list(elsewhere.iterdir()) == []


def _load(tmp_path, source):
    p = tmp_path / "m.py"
    p.write_text(source)
    return str(p)


def test_process_state_is_restored_after_the_model_ran(tmp_path):
    """argv, path, streams, cwd, warning filters, NumPy error state, root logger, SIGINT: as before, pass or fail."""
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    disturb = (f"import os, io, signal, logging, warnings\nimport numpy as np\nos.chdir({str(elsewhere)!r})\n"
               "sys.argv.append('--extra')\nsys.path.append('/nonexistent')\nsys.stdout = io.StringIO()\n"
               "warnings.simplefilter('error')\nnp.seterr(all='raise')\nlogging.disable(logging.CRITICAL)\n"
               "logging.getLogger().setLevel(logging.DEBUG)\nsignal.signal(signal.SIGINT, signal.SIG_IGN)\n")
    before = (list(sys.argv), os.getcwd(), sys.stdout, sys.stderr, np.geterr(), list(warnings.filters),
              logging.getLogger().level, logging.root.manager.disable, signal.getsignal(signal.SIGINT))
    path_before = list(sys.path)
    ok = es.load_model_file(_load(tmp_path, HEAD + disturb + SYSTEM))
    assert ok.system.name == "bnd"
    with pytest.raises(es.ModelError, match=r"m\.py:\d+: model file called sys\.exit\(1\)"):
        es.load_model_file(_load(tmp_path, HEAD + disturb + "sys.exit(1)\n"))
    after = (list(sys.argv), os.getcwd(), sys.stdout, sys.stderr, np.geterr(), list(warnings.filters),
             logging.getLogger().level, logging.root.manager.disable, signal.getsignal(signal.SIGINT))
    assert after == before
    # sys.path: only what the model appended itself stays (a lazily imported helper may need it); its folder is gone
    assert [p for p in sys.path if p != "/nonexistent"] == path_before
    while "/nonexistent" in sys.path:
        sys.path.remove("/nonexistent")


def test_model_sees_argv_of_its_path_only(tmp_path):
    p = _load(tmp_path, HEAD + "if sys.argv != [__file__]:\n    raise RuntimeError(f'argv {sys.argv}')\n" + SYSTEM)
    saved = sys.argv
    sys.argv = ["esiac-design", "--verify", "--out", "o", p]
    try:
        os.chdir(tmp_path)  # __file__ is absolute; argv[0] is the path as given: give it absolute here
        assert es.load_model_file(p).system.name == "bnd"
        assert sys.argv == ["esiac-design", "--verify", "--out", "o", p]
    finally:
        sys.argv = saved


def test_model_stderr_on_failure_is_kept_from_the_error_line_but_logged(tmp_path, caplog, capsys):
    p = _load(tmp_path, HEAD + "print('diagnostic from the model', file=sys.stderr)\nraise ValueError('bad')\n")
    with caplog.at_level(logging.INFO, logger="esiac_sym.modelfile"):
        with pytest.raises(es.ModelError, match=r"m\.py:6: model file raised ValueError: bad"):
            es.load_model_file(p)
    assert "diagnostic from the model" not in capsys.readouterr().err
    assert "diagnostic from the model" in caplog.text


# ------------------------------------------------------------------------------------------ 2. expressions
def _eval(expr, x, v):
    return np.array(ca.Function("e", [x], [ca.SX(expr) if not isinstance(expr, ca.SX) else expr])(v), dtype=float)


@pytest.mark.parametrize("form", ["sx", "object_array", "list", "tuple", "nested_list", "object_column"])
def test_f_in_every_accepted_form_is_the_same_column(form):
    x = ca.SX.sym("x", 2)
    hand = ca.vertcat(x[1], -x[0] + 0.5)
    f = {"sx": hand, "object_array": np.array([x[1], -x[0] + 0.5]), "list": [x[1], -x[0] + 0.5],
         "tuple": (x[1], -x[0] + 0.5), "nested_list": [[x[1]], [-x[0] + 0.5]],
         "object_column": np.array([[x[1]], [-x[0] + 0.5]], dtype=object)}[form]
    s = es.System(name="forms", x=x, f=f, g=ca.vertcat(0, 1), h=x[0], domain=([-1, -1], [1, 1]))
    assert s.f.shape == (2, 1)
    for v in ([0.3, -0.7], [1.0, 2.0]):
        np.testing.assert_array_equal(_eval(s.f, x, v), [[v[1]], [-v[0] + 0.5]])


@pytest.mark.parametrize("g", [[0, 1], (0.0, 1.0), [[0], [1]], np.array([0.0, 1.0]), np.array([[0.0], [1.0]]),
                               ca.DM([0, 1]), np.array([0, 1], dtype=object)], ids=lambda g: type(g).__name__)
def test_numeric_g_in_every_form(g):
    x = ca.SX.sym("x", 2)
    s = es.System(name="forms", x=x, f=ca.vertcat(x[1], 0), g=g, h=x[0], domain=([-1, -1], [1, 1]))
    np.testing.assert_array_equal(_eval(s.g, x, [0.1, 0.2]), [[0.0], [1.0]])


def test_matrix_forms_and_numbers():
    x = ca.SX.sym("x", 2)
    hand = [[1.0, 0.25], [0.0, 1.0]]
    for g in ([[1, x[0]], [0, 1]], np.array([[1, x[0]], [0, 1]], dtype=object), [np.array([1, x[0]]), [0, 1]]):
        s = es.System(name="mat", x=x, f=[0, 0], g=g, h=x, domain=([-1, -1], [1, 1]))
        np.testing.assert_array_equal(_eval(s.g, x, [0.25, 0.0]), hand)
    s = es.System(name="num", x=x[0], f=-2, g=1.5, h=x[0], domain=([-1], [1]))  # python numbers, a 1-state system
    assert float(ca.evalf(s.f)) == -2.0 and float(ca.evalf(s.g)) == 1.5


@pytest.mark.parametrize("f, msg", [
    (None, r"^f must be a casadi\.SX expression or numbers, got None$"),
    ("x[1]", r"^f must be a casadi\.SX expression or numbers, got str$"),
    (1j, r"^f must be a casadi\.SX expression or numbers, got complex$"),
    ([1j, 0], r"^f holds complex numbers; it must be real$"),
    (np.array(["a", "b"]), r"^f must be a casadi\.SX expression or numbers, got an array of strings$"),
    ({"a": 1}, r"^f must be a casadi\.SX expression or numbers, got dict$"),
    (np.zeros((2, 1, 1)), r"^f must be a matrix, got an array with 3 dimensions$"),
    ([[1, 2], [3]], r"^f: its rows have different lengths$"),
    (lambda x: [[x[0], x[1]], [x[0]]], r"^f: its rows have different widths \(1 x 2, 1 x 1\)"),
    (lambda x: np.array([x[1], None]), r"^f\[1\] must be a number or a casadi\.SX expression, got None$"),
    (lambda x: [x[1], "0"], r"^f\[1\] must be a number or a casadi\.SX expression, got str$"),
    (lambda x: [x[1], ca.MX.sym("m")], r"^f is a casadi\.MX expression; esiac_sym needs SX"),
    (lambda x: ca.vertcat(x[1], ca.SX.sym("x", 2)[0]),
     r"^f uses symbol\(s\) x_0 that are not elements of the state x \(x_0 is another symbol with the name of x\[0\]"),
    (lambda x: ca.vertcat(x[1], ca.SX.sym("k")), r"^f uses symbol\(s\) k that are not elements of the state x$"),
])
def test_bad_expressions_are_one_model_error_each(f, msg):
    x = ca.SX.sym("x", 2)
    with pytest.raises(es.ModelError, match=msg):
        es.System(name="bad", x=x, f=f(x) if callable(f) else f, g=[0, 1], h=x[0], domain=([-1, -1], [1, 1]))


@pytest.mark.parametrize("make, msg", [
    (lambda a, b: ca.vertcat(a, b, a), r"^x\[2\] repeats the symbol a of x\[0\]"),
    (lambda a, b: ca.vertcat(b, a, b), r"^x\[2\] repeats the symbol b of x\[0\]"),
    (lambda a, b: ca.vertcat(a, 2 * b, b), r"^x\[1\] is \(2\.\*b\), not a symbol"),
    (lambda a, b: ca.vertcat(a, ca.SX(1, 1), b), r"^x\[1\] is a structural zero, not a symbol"),
    (lambda a, b: ca.vertcat(a, 1, b), r"^x\[1\] is 1, not a symbol"),
    (lambda a, b: "x", r"^x must be a casadi\.SX symbol vector, got str$"),
    (lambda a, b: ca.horzcat(ca.vertcat(a, b), ca.vertcat(b, a)), r"^x must be a column vector, got 2 x 2$"),
])
def test_bad_state_names_the_entry_and_casadi_stays_silent(capfd, make, msg):
    a, b = ca.SX.sym("a"), ca.SX.sym("b")
    x = make(a, b)
    n = 3
    with pytest.raises(es.ModelError, match=msg):
        es.System(name="st", x=x, f=[0] * n, g=[0, 0, 1], h=a, domain=([-1] * n, [1] * n))
    err = capfd.readouterr().err
    assert "WARNING" not in err and "CasADi" not in err, err


def test_state_as_a_list_of_symbols():
    a, b = ca.SX.sym("a"), ca.SX.sym("b")
    s = es.System(name="lst", x=[a, b], f=[b, -a], g=[0, 1], h=a, domain=([-1, -1], [1, 1]))
    assert s.n == 2 and ca.is_equal(s.x[1], b)


@pytest.mark.parametrize("kw, msg", [
    ({"state_names": 5}, r"^state_names must be a list of 2 strings, got int$"),
    ({"state_units": 3}, r"^state_units must be a list of 2 strings \(one unit per entry\), got int$"),
    ({"domain": ([None, 0], [1, 1])}, r"^domain bounds must be numbers"),
    ({"domain": ([1j, 0], [1, 1])}, r"^domain bounds must be numbers"),
    ({"input_limits": ([None], [1.0])}, r"^input_limits must be a pair"),
])
def test_other_system_fields_of_the_wrong_type(kw, msg):
    x = ca.SX.sym("x", 2)
    with pytest.raises(es.ModelError, match=msg):
        es.System(**{**dict(name="t", x=x, f=[x[1], 0], g=[0, 1], h=x[0], domain=([-1, -1], [1, 1])), **kw})


# ------------------------------------------------------------------------------- 3. options validated when built
NAN, INF = float("nan"), float("inf")
_t = ca.SX.sym("t")
_x = ca.SX.sym("x", 2)
OPTIONS = [
    # MES specs: numbers, finiteness, lengths, types (signs and frequencies: per design, by build_mes)
    (lambda: es.DiscreteMES(a=[0.1, NAN], omega=[7.4, 7.5], t_f=4), r"^DiscreteMES\.a must be finite, got nan"),
    (lambda: es.DiscreteMES(a=[0.1], omega=[INF], t_f=4), r"^DiscreteMES\.omega must be finite, got inf"),
    (lambda: es.DiscreteMES(a=[0.1], omega=[7.4], t_f=NAN), r"^DiscreteMES\.t_f \(cycle time\) must be a positive"),
    (lambda: es.DiscreteMES(a=[0.1], omega=[7.4], t_f="4"), r"^DiscreteMES\.t_f \(cycle time\) must be a positive"),
    (lambda: es.DiscreteMES(a=[0.1], omega=[7.4], t_f=None), r"^DiscreteMES\.t_f \(cycle time\) must be a positive"),
    (lambda: es.DiscreteMES(a=[], omega=[], t_f=4), r"^DiscreteMES\.a is empty$"),
    (lambda: es.DiscreteMES(a=[0.1, 0.2], omega=[7.4], t_f=4),
     r"^DiscreteMES\.omega has 1 entries but DiscreteMES\.a has 2"),
    (lambda: es.DiscreteMES(a=[0.1], omega=[7.4], t_f=4, x0=[0, 0]),
     r"^DiscreteMES\.x0 has 2 entries but DiscreteMES\.a has 1"),
    (lambda: es.DiscreteMES(a=[0.1], omega=[7.4], t_f=4, check_aliasing="no"),
     r"^DiscreteMES\.check_aliasing must be True or False"),
    (lambda: es.DiscreteMESGen(alpha=[0.1], kappa=[True], omega=[9.9], t_f=4),
     r"^DiscreteMESGen\.kappa must hold real numbers, got True"),
    (lambda: es.DiscreteMESGen(alpha="0.1", kappa=[0.1], omega=[9.9], t_f=4),
     r"^DiscreteMESGen\.alpha must be a list of numbers, got str"),
    (lambda: es.DiscreteMESGen(alpha=[0.1], kappa=[0.1], omega=[9.9], t_f=4, delta0=[NAN]),
     r"^DiscreteMESGen\.delta0 must be finite"),
    (lambda: es.ContinuousMES(a=0.1, omega=[1.0]), r"^ContinuousMES\.a must be a list of numbers, got float"),
    (lambda: es.ContinuousMES(a=[0.1], omega=[1.0], t_f=INF), r"^ContinuousMES\.t_f \(cycle time\)"),
    (lambda: es.ContinuousMESGen(a=[0.1], k=[None], omega=[1.0]), r"^ContinuousMESGen\.k must hold real numbers"),
    # gains
    (lambda: es.ExplicitGains([1, 1]), r"^ExplicitGains K must be a list with one list of gains per output"),
    (lambda: es.ExplicitGains([]), r"^ExplicitGains K is empty"),
    (lambda: es.ExplicitGains([[]]), r"^ExplicitGains K\[0\] is empty"),
    (lambda: es.ExplicitGains([[1, NAN]]), r"^ExplicitGains K\[0\] must be finite, got nan"),
    (lambda: es.ExplicitGains(None), r"^ExplicitGains K must be a list with one list of gains per output"),
    (lambda: es.PoleGains([[-1, "a"]]), r"^PoleGains poles\[0\] must hold finite numbers, got 'a'"),
    (lambda: es.PoleGains([[complex(NAN, 0)]]), r"^PoleGains poles\[0\] must hold finite numbers"),
    (lambda: es.PoleGains([[-1, -2]], method="lqr"), r"^PoleGains method must be 'acker' or 'place', got 'lqr'"),
    (lambda: es.LQRGains(R=NAN), r"^LQRGains R must be a positive number, got nan"),
    (lambda: es.LQRGains(R="1"), r"^LQRGains R \(a number, or one per output\) must be a list of numbers, got str"),
    (lambda: es.LQRGains(R=[]), r"^LQRGains R \(a number, or one per output\) is empty"),
    (lambda: es.LQRGains(Q=[[1, INF]]), r"^LQRGains Q\[0\] must be finite, got inf"),
    (lambda: es.LQRGains(Q=[np.ones((2, 3))]), r"^LQRGains Q\[0\] must be r diagonal entries or an r x r matrix"),
    (lambda: es.LQRGains(Q={"q": 1}), r"^LQRGains Q must be a list with one list of weights per output"),
    # cost
    (lambda: es.QuadraticCost(weights=1.0), r"^QuadraticCost weights \(one per derivative order\) must be a list"),
    (lambda: es.QuadraticCost(weights=(1.0, NAN)), r"^QuadraticCost weights .* must be finite, got nan"),
    (lambda: es.QuadraticCost(weights=(1.0, -1.0)), r"^QuadraticCost weights must be finite and non-negative"),
    (lambda: es.CustomCost(F=3.0), r"^CustomCost F must be a callable z -> scalar SX, got float"),
    (lambda: es.CustomCost(F=ca.sumsqr, description="two\nlines"), r"^CustomCost description must be a non-empty"),
    # reference
    (lambda: es.Reference(t=_t), r"^reference: t given without yd$"),
    (lambda: es.Reference.symbolic(ca.MX.sym("t"), 1), r"^reference: t and yd must be casadi\.SX, not MX$"),
    (lambda: es.Reference.symbolic(2 * _t, ca.sin(_t)), r"^reference: t must be a scalar symbol"),
    (lambda: es.Reference.symbolic(_t, "sin(t)"), r"^reference: yd must be a casadi\.SX expression or numbers"),
    (lambda: es.Reference.symbolic(_t, ca.sin(_t) * NAN), r"^reference: yd contains a non-finite constant$"),
    (lambda: es.Reference.symbolic(_t, [ca.sin(_t), _x[0]]), r"^reference: yd uses symbol\(s\) x_0 other than t$"),
    (lambda: es.Reference.symbolic(_t, ca.sin(ca.SX.sym("t"))),
     r"^reference: yd uses symbol\(s\) t other than t \(t is another symbol of that name"),
    # uncertainty
    (lambda: es.StateDependent(L=None), r"^state_dependent L is missing"),
    (lambda: es.StateDependent(L=ca.MX.sym("L")), r"^state_dependent L is a casadi\.MX expression"),
    (lambda: es.StateDependent(L="G"), r"^state_dependent L must be a casadi\.SX expression or numbers, got str"),
    (lambda: es.StateDependent(L=_x, structure="banded"), r"^state_dependent: structure must be one of diagonal"),
    (lambda: es.StateDependent(L=_x, structure=lambda th: th), r"^state_dependent: a custom structure needs n_params"),
    (lambda: es.StateDependent(L=_x, structure=lambda th: th, n_params=-1),
     r"^state_dependent: n_params must be a positive int, got -1"),
    (lambda: es.StateDependent(L=_x, structure=lambda th: th, n_params=True),
     r"^state_dependent: n_params must be a positive int, got True"),
    (lambda: es.StateDependent(L=_x, n_params=2), r"^state_dependent: n_params is for a custom \(callable\) structure"),
    (lambda: es.Case2(L=ca.SX(0, 1)), r"^case2 L is empty$"),
    (lambda: es.Case3(Q=_x, C1=NAN), r"^Case 3 C1 \(bound on \|eta\|\) must be a positive number, got nan"),
    (lambda: es.Case3(Q=_x, C1=-1.0), r"^Case 3 C1 \(bound on \|eta\|\) must be a positive number, got -1.0"),
    (lambda: es.Case3(Q=_x, C1=True), r"^Case 3 C1 \(bound on \|eta\|\) must be a positive number, got True"),
    (lambda: es.BoundaryLayer(NAN), r"^BoundaryLayer eps must be a positive number, got nan"),
    (lambda: es.BoundaryLayer(True), r"^BoundaryLayer eps must be a positive number, got True"),
    (lambda: es.BoundaryLayer(0.1, kind=["tanh"]), r"^BoundaryLayer kind must be 'tanh' or 'sat'"),
    # Design fields
    (lambda: es.Design(linearization={"zero_tol": 1e-9}),
     r"^Design\.linearization must be an es\.LinearizationOptions, got dict$"),
    (lambda: es.Design(reference=None), r"^Design\.reference must be an es\.Reference"),
    (lambda: es.Design(gains=[[1, 1]]), r"^Design\.gains must be es\.ExplicitGains, es\.PoleGains, es\.LQRGains or None"),
    (lambda: es.Design(uncertainty="case1"), r"^Design\.uncertainty must be es\.StateDependent, .*got str$"),
    (lambda: es.Design(switching="sign"), r"^Design\.switching must be es\.Sign\(\) or es\.BoundaryLayer\(eps\), got str"),
    (lambda: es.Design(mes={"omega": [1.0]}), r"^Design\.mes must be es\.DiscreteMES, .*got dict$"),
    (lambda: es.Design(cost=(1.0, 1.0)), r"^Design\.cost must be es\.QuadraticCost, es\.CustomCost or None, got tuple"),
    (lambda: es.Design(t_f=NAN), r"^Design\.t_f \(cycle time\) must be a positive number, got nan"),
    (lambda: es.Design(t_f=-4), r"^Design\.t_f \(cycle time\) must be a positive number, got -4"),
    (lambda: es.Design(t_f=True), r"^Design\.t_f \(cycle time\) must be a positive number, got True"),
    (lambda: es.Design(allow_internal_dynamics="yes"), r"^Design\.allow_internal_dynamics must be True or False"),
    (lambda: es.Design(scenarios="s1"), r"^Design\.scenarios must be a list of es\.Scenario, got str"),
    (lambda: es.Design(scenarios=es.Scenario("s1")), r"^Design\.scenarios must be a list of es\.Scenario, got Scenario"),
    (lambda: es.Design(uncertainty=None, mes=es.ContinuousMES(a=[0.1], omega=[1.0])),
     r"^Design\.mes given but Design\.uncertainty is None"),
    (lambda: es.Design(t_f=2.0, mes=es.DiscreteMESGen(alpha=[0.1], kappa=[0.1], omega=[9.9], t_f=4.0)),
     r"^Design\.t_f = 2 differs from the MES cycle time t_f = 4"),
    # scenario criteria, claims, integrator
    (lambda: es.ISSMargin(atol=NAN), r"^ISSMargin atol must be a non-negative number, got nan"),
    (lambda: es.ISSMargin(rtol=-1e-9), r"^ISSMargin rtol must be a non-negative number"),
    (lambda: es.InitialCost(NAN), r"^InitialCost value must be a positive number, got nan"),
    (lambda: es.InitialCost(7.0, rtol=0), r"^InitialCost rtol must be a positive number, got 0"),
    (lambda: es.CostBelow(INF), r"^CostBelow value must be a positive number, got inf"),
    (lambda: es.CostBelow(-1.0), r"^CostBelow value must be a positive number, got -1.0"),
    (lambda: es.CostBelow(1.0, within=0), r"^CostBelow within \(iterations\) must be a positive int, got 0"),
    (lambda: es.CostBelow(1.0, within=2.5), r"^CostBelow within \(iterations\) must be a positive int, got 2.5"),
    (lambda: es.CostBounded(NAN), r"^CostBounded factor must be a number >= 1, got nan"),
    (lambda: es.CostBounded(0.5), r"^CostBounded factor must be a number >= 1, got 0.5"),
    (lambda: es.EstimateError("0.3"), r"^EstimateError value must be a positive number, got '0.3'"),
    (lambda: es.EstimateError(0.3, window=-2), r"^EstimateError window \(iterations\) must be a positive int, got -2"),
    (lambda: es.TrackingErrorBelow(NAN), r"^TrackingErrorBelow value must be a positive number, got nan"),
    (lambda: es.CostDecrease(factor=NAN), r"^CostDecrease factor must be a positive number, got nan"),
    (lambda: es.Claim("J falls", check="J < 1"), r"^Claim check must be an es criterion"),
    (lambda: es.Claim("", check=es.CostBelow(1.0)), r"^Claim text must be a non-empty string"),
    (lambda: es.IntegratorSpec(max_num_steps=True), r"^integrator max_num_steps must be a positive int, got True"),
    (lambda: es.IntegratorSpec(jit="yes"), r"^integrator jit must be True, False or None"),
    (lambda: es.Scenario("s", delta=_x), r"^scenario s: delta uses x_0, x_1, but may depend on nothing"),
    (lambda: es.Scenario("s", delta=[None]), r"^scenario s: delta must be numbers or a callable t -> SX, got \[None\]"),
    (lambda: es.Scenario("s", x0=[0.0, None]), r"^scenario s: x0 must be 'reference' or a vector"),
    (lambda: es.Scenario("s", description=3), r"^scenario s: description must be a string, got int"),
]


@pytest.mark.parametrize("make, msg", OPTIONS, ids=[f"{i:02d}" for i in range(len(OPTIONS))])
def test_options_are_validated_when_built(make, msg):
    with pytest.raises(es.DesignError, match=msg):
        make()


def test_valid_options_are_normalized_not_refused():
    assert es.DiscreteMES(a=np.array([0.1, 0.2]), omega=(7.4, 7.5), t_f=4).a == (0.1, 0.2)
    assert es.ExplicitGains(np.array([[1, 2]])).K == ((1.0, 2.0),)
    assert es.PoleGains([[-1, -1 + 1j, -1 - 1j]]).poles == ((-1.0, -1 + 1j, -1 - 1j),)
    assert es.LQRGains(Q=[np.diag([2.0, 1.0]), None], R=np.float32(2)).Q == (((2.0, 0.0), (0.0, 1.0)), None)
    assert es.QuadraticCost(weights=[3, 1]).weights == (3.0, 1.0) and es.QuadraticCost().weights == ()
    assert es.BoundaryLayer(np.float64(1e-3)).eps == 1e-3
    assert es.CostBelow(1, within=np.int64(20)).within == 20
    assert es.Scenario("s", delta=ca.DM([1.0, 2.0])).delta == (1.0, 2.0)
    assert es.Reference.symbolic(_t, [ca.sin(_t), 1.0]).yd.shape == (2, 1)
    assert es.Design(t_f=4, mes=es.DiscreteMESGen(alpha=[0.1], kappa=[0.1], omega=[9.9], t_f=4.0)).t_f == 4


def test_option_errors_are_one_line_from_the_cli(tmp_path):
    source = HEAD + SYSTEM + "design = es.Design(\n    cost=es.QuadraticCost(weights=(1.0, float('nan'))))\n"
    r, path = _cli(tmp_path, source)
    assert r.returncode == 1
    line, rest = _one_error_line(r, path)
    assert line == 7 and rest.startswith("QuadraticCost weights (one per derivative order) must be finite, got nan")


# ------------------------------------------------------------------------------- 4. default MES frequencies
def _violations(w, t_f, margin=1e-6):
    """Every checked condition by brute force over all index triples, independent of check_frequencies.

    Continuous: ``w_i != w_j`` (i < j), ``w_i + w_j != w_k`` (i <= j). Sampled at ``t_f`` (the
    discrete ``esa_gen``): ``theta = w t_f mod 2 pi`` folded into [0, pi] not 0 or pi, distinct,
    and ``theta_i + theta_j != +-theta_k mod 2 pi``. ``margin``: how far from equality counts as
    unequal. Returns the sorted list of what fails.
    """
    w = np.asarray(w, dtype=float)
    n = w.size
    two_pi = 2 * math.pi
    theta = np.fmod(w * t_f, two_pi)
    folded = np.minimum(theta, two_pi - theta)

    def circ(a):  # distance to 0 on the circle
        a = np.fmod(np.abs(a), two_pi)
        return np.minimum(a, two_pi - a)
    i, j, k = np.meshgrid(np.arange(n), np.arange(n), np.arange(n), indexing="ij")
    bad = [("constant sampled dither", int(a)) for a in np.flatnonzero((folded < margin)
                                                                       | (np.abs(folded - math.pi) < margin))]
    pairs = (i[..., 0] < j[..., 0]) & ((np.abs(w[:, None] - w[None, :]) < margin)
                                       | (np.abs(folded[:, None] - folded[None, :]) < margin))
    bad += [("equal", int(a), int(b)) for a, b in zip(*np.nonzero(pairs))]
    tri = i <= j
    s = theta[i] + theta[j]
    for name, hit in (("sum", np.abs(w[i] + w[j] - w[k]) < margin),
                      ("sampled sum", (circ(s - theta[k]) < margin) | (circ(s + theta[k]) < margin))):
        bad += [(name, int(a), int(b), int(c)) for a, b, c in zip(*np.nonzero(tri & hit))]
    return sorted(bad)


def test_the_independent_checker_catches_the_old_default():
    """The brute force above can fail: the former default 9.9 - 0.1 i breaks w_i + w_j != w_k at 64 parameters."""
    old = [round(9.9 - 0.1 * i, 10) for i in range(64)]
    assert any(v[0] == "sum" for v in _violations(old, DEFAULT_T_F))
    assert _violations([1.0, 1.0 + 2 * math.pi / 4], 4.0) == [("equal", 0, 1)]
    with pytest.raises(es.DesignError, match=r"omega_37 \+ omega_64 = omega_1 \(6\.3 \+ 3\.6 = 9\.9\)"):
        check_frequencies(old)


@pytest.mark.slow
def test_default_frequencies_meet_every_condition_for_1_to_80_parameters():
    for n in range(1, 81):
        spec = default_mes(n)
        assert spec.t_f == DEFAULT_T_F and len(spec.omega) == n
        assert _violations(spec.omega, DEFAULT_T_F, margin=1e-4) == [], n
        assert es.build_mes(spec, n).n_params == n  # the tool's own checks, the aliasing of esa_gen included


@pytest.mark.parametrize("t_f", [0.05, 0.5, 1.0, math.pi, 10.0, 250.0])
def test_default_frequencies_meet_every_condition_for_other_cycle_times(t_f):
    for n in (1, 2, 3, 7, 20, 41, 80):
        w = default_frequencies(n, t_f)
        assert _violations(w, t_f, margin=1e-7) == [], (n, t_f)
        check_frequencies(w, t_f, aliasing=True, gen=True)
        check_frequencies(w, t_f, aliasing=True, gen=False)


def test_default_frequencies_are_table_3_where_table_3_applies():
    assert default_frequencies(2, 4.0) == (9.9, 9.8)
    assert default_frequencies(3, 4.0) == (9.9, 9.8, 9.7)
    w = default_frequencies(64, 4.0)
    assert w[0] == pytest.approx(9.9, abs=1e-3) and w[-1] == pytest.approx(9.7, abs=1e-3)
    assert all(a > b for a, b in zip(w, w[1:]))


@pytest.mark.slow
def test_design_with_64_parameters_and_no_mes_uses_valid_defaults():
    x = ca.SX.sym("x", 2)
    system = es.System(name="many", x=x, f=ca.vertcat(x[1], -x[0]), g=ca.vertcat(0, 1), h=x[0],
                       domain=([-1, -1], [1, 1]))
    unc = es.StateDependent(L=ca.SX(1), structure=lambda th: ca.reshape(ca.sum1(th), 1, 1), n_params=64)
    res = es.design(system, es.Design(uncertainty=unc))
    assert res.mes.n_params == 64 and res.mes.variant == "esa_gen_discrete"
    assert any(re.fullmatch(r"mes: discrete eq\. esa_gen with Table 3 amplitudes, omega = 9\.89\d*, 9\.89\d*, "
                            r"9\.89\d*, \.\.\.", d) for d in res.defaults_used), res.defaults_used


def test_default_frequencies_that_cannot_be_met_say_so_and_name_the_field():
    x = ca.SX.sym("x", 2)
    system = es.System(name="huge", x=x, f=ca.vertcat(x[1], -x[0]), g=ca.vertcat(0, 1), h=x[0],
                       domain=([-1, -1], [1, 1]))
    with pytest.raises(es.DesignError, match=r"^mes: the default MES \(Design\.mes not given\) for 1 parameters at "
                                             r"t_f = 1e\+15 fails a check: .*; set Design\.mes"):
        es.design(system, es.Design(t_f=1e15))  # the sampled phase w t_f is beyond double precision


def _loop_reference(omega, t_f=None, aliasing=True, gen=False):
    """The triple loop check_frequencies was before it was vectorized: its first violation, as a message."""
    w = np.asarray(omega, dtype=float)
    tol = 1e-9 * max(1.0, float(np.max(np.abs(w))))
    n = w.size
    for i in range(n):
        for j in range(i + 1, n):
            if abs(w[i] - w[j]) <= tol:
                return f"omega_{i + 1} = omega_{j + 1}"
    for i in range(n):
        for j in range(i, n):
            for k in range(n):
                if abs(w[i] + w[j] - w[k]) <= tol:
                    return f"omega_{i + 1} + omega_{j + 1} = omega_{k + 1}"
    if t_f is None or not aliasing:
        return None
    two_pi = 2 * math.pi
    theta = np.mod(w * t_f, two_pi)
    folded = np.minimum(theta, two_pi - theta)
    atol = 1e-9 * max(1.0, float(np.max(w)) * t_f)
    for i in range(n):
        if folded[i] <= atol or (gen and abs(folded[i] - math.pi) <= atol):
            return f"omega_{i + 1} t_f"
    for i in range(n):
        for j in range(i + 1, n):
            if abs(folded[i] - folded[j]) <= atol:
                return f"omega_{i + 1} = {w[i]:g} and omega_{j + 1}"
    for i in range(n):
        for j in range(i, n):
            for k in range(n):
                s = np.mod(theta[i] + theta[j], two_pi)
                for target in (theta[k], two_pi - theta[k]):
                    d = abs(s - target)
                    if min(d, two_pi - d) <= atol:
                        return f"of omega_{i + 1}, omega_{j + 1} add up to that of omega_{k + 1}"
    return None


def test_vectorized_check_reports_the_first_violation_of_the_loop():
    rng = np.random.default_rng(7)
    checked = 0
    for trial in range(300):
        n = int(rng.integers(1, 7))
        # small integers and multiples of pi / 2 make every kind of collision frequent
        w = rng.integers(1, 9, n).astype(float) * (math.pi / 2 if trial % 3 == 0 else 1.0)
        t_f = [None, 1.0, 4.0][int(rng.integers(0, 3))]
        gen = bool(trial % 2)
        expected = _loop_reference(w, t_f, True, gen)
        if expected is None:
            check_frequencies(w, t_f, True, gen)
        else:
            with pytest.raises(es.DesignError, match=re.escape(expected)):
                check_frequencies(w, t_f, True, gen)
            checked += 1
    assert checked > 100  # most trials collide: the comparison is not vacuous
