"""Determinism and trust (issue 6).

* The same model gives byte-identical ``generated/`` and reports (``report.json`` apart from timing
  fields, which live in ``timing.json``), run to run and from another working directory with the
  model given by another path.
* Nothing the tool runs takes a shell string built from outside input: every subprocess is an
  argument list (checked on the source, by its syntax tree), and CasADi's JIT, which does compile
  through one unquoted shell command line, is refused a temporary folder a shell would interpret.
"""

from __future__ import annotations

import ast
import json
import dataclasses
import os
import shutil
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
BIN = os.path.join(os.path.dirname(sys.executable), "esiac-design")
CMD = [BIN] if os.path.exists(BIN) else [sys.executable, "-m", "esiac_cli.main"]
TIMING_KEYS = {"timing", "wall_s", "build_s", "run_s"}
SOURCES = [os.path.join(d, f) for base in ("esiac_sym", "cli") for d, _, fs in os.walk(os.path.join(ROOT, base))
           for f in sorted(fs) if f.endswith(".py")]


def _tree(folder: str) -> dict:
    out = {}
    for d, _, files in os.walk(folder):
        for f in files:
            p = os.path.join(d, f)
            out[os.path.relpath(p, folder)] = open(p, "rb").read()
    return out


def _strip_timing(obj):
    if isinstance(obj, dict):
        return {k: _strip_timing(v) for k, v in obj.items() if k not in TIMING_KEYS}
    if isinstance(obj, list):
        return [_strip_timing(v) for v in obj]
    return obj


@pytest.mark.slow
def test_two_runs_in_two_directories_are_identical(tmp_path):
    """Four commands at once: each example designed in two directories, one of them with --verify."""
    tv, sd = (os.path.join(ROOT, "examples", f"manipulator_{k}.py") for k in ("time_varying", "state_dependent"))
    a, b = tmp_path / "a", tmp_path / "b" / "deeper"
    a.mkdir()
    b.mkdir(parents=True)
    shutil.copy(tv, b / os.path.basename(tv))  # the other run reads its own copy, by a relative path
    shutil.copy(sd, b / os.path.basename(sd))
    verify = ["--verify", "--iterations", "1"]
    jobs = [(a, [tv, *verify]), (b, [os.path.basename(tv), *verify]), (a, [sd]), (b, [os.path.basename(sd)])]
    procs = [subprocess.Popen(CMD + args, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for cwd, args in jobs]
    outs = [p.communicate(timeout=600) for p in procs]
    for p, (out, err) in zip(procs, outs):
        assert p.returncode in (0, 3), err  # 3: one iteration cannot meet the examples' 10-iteration criteria
    for name in ("manipulator_time_varying", "manipulator_state_dependent"):
        ga, gb = _tree(str(a / "generated" / name)), _tree(str(b / "generated" / name))
        assert len(ga) >= 8 and ga.keys() == gb.keys()
        for f in ga:
            assert ga[f] == gb[f], f"generated/{name}/{f} differs between the two directories"
        assert str(tmp_path).encode() not in b"".join(ga.values())  # no absolute path of the run
    ra, rb = (_tree(str(d / "reports" / "manipulator_time_varying")) for d in (a, b))
    assert ra.keys() == rb.keys() and {"report.json", "report.md", "timing.json"} <= set(ra)
    ja, jb = (json.loads(r["report.json"]) for r in (ra, rb))
    assert _strip_timing(ja) == _strip_timing(jb)
    assert ra["report.json"] == rb["report.json"]  # the timing fields are in timing.json, not here
    for f in ra:
        if f != "timing.json":  # report.md and every figure, byte for byte
            assert ra[f] == rb[f], f"reports/manipulator_time_varying/{f} differs"
    assert json.loads(ra["timing.json"]).keys() == json.loads(rb["timing.json"]).keys()
    assert outs[0][0].replace(str(a), "") .splitlines()[:3] == outs[1][0].replace(str(b), "").splitlines()[:3]


# --------------------------------------------------------------------------------------------- no shell
_SHELL_CALLS = {("os", "system"), ("os", "popen"), ("os", "popen2"), ("os", "popen3"), ("pty", "spawn"),
                ("commands", "getoutput"), ("commands", "getstatusoutput"), ("subprocess", "getoutput"),
                ("subprocess", "getstatusoutput")}
_SUBPROCESS = {"run", "call", "check_call", "check_output", "Popen"}


def _dotted(node) -> tuple:
    parts = []
    while isinstance(node, ast.Attribute):
        parts.append(node.attr)
        node = node.value
    if isinstance(node, ast.Name):
        parts.append(node.id)
    return tuple(reversed(parts))


def _stringish(node) -> bool:
    """A str literal, an f-string, a % or + of strings, or str.format(): a command line, not a list."""
    if isinstance(node, ast.Constant):
        return isinstance(node.value, str)
    if isinstance(node, ast.JoinedStr):
        return True
    if isinstance(node, ast.BinOp) and isinstance(node.op, (ast.Add, ast.Mod)):
        return _stringish(node.left) or _stringish(node.right)
    return isinstance(node, ast.Call) and _dotted(node.func)[-1:] in (("format",), ("join",)) and \
        isinstance(node.func, ast.Attribute) and isinstance(node.func.value, ast.Constant)


def shell_uses(source: str, filename: str = "<src>") -> list:
    """Every place in ``source`` that hands a command line to a shell (or might)."""
    found = []
    for node in ast.walk(ast.parse(source, filename)):
        if not isinstance(node, ast.Call):
            continue
        name = _dotted(node.func)
        where = f"{filename}:{node.lineno}"
        exec_like = len(name) >= 2 and name[-2] == "os" and name[-1].startswith(("spawn", "exec"))
        if name[-2:] in _SHELL_CALLS or exec_like:
            found.append(f"{where}: {'.'.join(name)}")
        for kw in node.keywords:
            if kw.arg == "shell" and not (isinstance(kw.value, ast.Constant) and kw.value.value is False):
                found.append(f"{where}: shell={ast.unparse(kw.value)}")
        if name[-1:] and name[-1] in _SUBPROCESS and (name[0] == "subprocess" or len(name) == 1) and node.args \
                and _stringish(node.args[0]):
            found.append(f"{where}: {'.'.join(name)} with a command string")
    return found


def test_nothing_runs_a_shell_string():
    assert len(SOURCES) > 20
    found = [u for path in SOURCES
             for u in shell_uses(open(path, encoding="utf-8").read(), os.path.relpath(path, ROOT))]
    assert found == [], "commands must be argument lists:\n" + "\n".join(found)
    for path in SOURCES:  # and by plain text, in case the tree walk misses a spelling
        text = open(path, encoding="utf-8").read()
        assert "shell=True" not in text and "os.system(" not in text and "os.popen(" not in text, path


@pytest.mark.parametrize("src, n", [
    ("import os\nos.system('cc ' + f)\n", 1),
    ("import subprocess\nsubprocess.run(f'gcc {x}', shell=True)\n", 2),
    ("import subprocess as sp\nsp.check_output(cmd, shell=flag)\n", 1),
    ("from subprocess import Popen\nPopen('ls -l')\n", 1),
    ("import os\nos.execvp('sh', ['sh', '-c', c])\n", 1),
    ("import subprocess\nsubprocess.run(['gcc', '-c', f], check=True)\nsubprocess.run(argv, shell=False)\n", 0),
])
def test_the_shell_check_is_not_vacuous(src, n):
    assert len(shell_uses(src)) == n, shell_uses(src)


def test_casadi_jit_gets_no_shell_metacharacters(tmp_path, monkeypatch):
    """CasADi's JIT ("shell" compiler) builds an unquoted command line: a TMPDIR with ';' could run commands.

    Before the check, ``TMPDIR='.../a;touch PWNED;b'`` created the file PWNED in the working directory. The closed
    loop is now compiled by esiac_sym.codegen.compile_cache with an argument vector (no shell): such a folder is just a name.
    """
    import tempfile

    import esiac_sym as es
    from esiac_sym.verify.scenario import IntegratorSpec, Scenario
    from esiac_sym.verify.simulate import Simulator

    if not (shutil.which("gcc") or shutil.which("cc") or shutil.which("clang")):
        assert not os.environ.get("CI"), "CI needs a C compiler"
        pytest.skip("no C compiler: no JIT")
    evil = tmp_path / "a;touch PWNED;b"
    evil.mkdir()
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(tempfile, "tempdir", str(evil))
    mf = es.load_model_file(os.path.join(ROOT, "examples", "manipulator_time_varying.py"))
    res = es.design(mf.system, mf.design)
    sc = Scenario("jit", delta=(1.0, 1.0), iterations=1, integrator=IntegratorSpec(method="rk4", step=0.01, jit=True))
    monkeypatch.setenv("ESIAC_CACHE_DIR", str(evil / "cache;touch PWNED2"))
    sim = Simulator(res, sc)
    assert sim.info.jit is True and not (tmp_path / "PWNED").exists() and not (tmp_path / "PWNED2").exists()
    assert sim.library.startswith(str(evil)) and os.path.exists(sim.library)
    X, J, _ = sim.cycle(0, [0.1, 0.2])
    ref = Simulator(res, dataclasses.replace(sc, integrator=IntegratorSpec(method="rk4", step=0.01, jit=False)))
    assert ref.info.jit is False and abs(ref.cycle(0, [0.1, 0.2])[1] - J) <= 1e-12 * J  # the VM agrees
