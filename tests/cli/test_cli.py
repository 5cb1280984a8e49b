"""The real `esiac-design` command, in a subprocess."""

import json
import os
import subprocess
import sys

import pytest

BIN = os.path.join(os.path.dirname(sys.executable), "esiac-design")


def run(*args, cwd=None):
    cmd = [BIN] if os.path.exists(BIN) else [sys.executable, "-m", "esiac_cli.main"]
    return subprocess.run(cmd + list(args), capture_output=True, text=True, cwd=cwd, timeout=300)


@pytest.mark.parametrize("key, name, case", [
    ("state_dependent", "manipulator_state_dependent", "state_dependent"),
    ("time_varying", "manipulator_time_varying", "case1"),
])
@pytest.mark.slow
def test_examples_design_and_record(tmp_path, example_files, key, name, case):
    r = run(example_files[key], cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "relative degree (2, 2)" in r.stdout and "eig(P)" in r.stdout
    rec = json.loads((tmp_path / "generated" / name / "design.json").read_text())
    assert rec["model"] == name and rec["relative_degree"] == [2, 2]
    assert rec["robust"]["case"] == case
    assert rec["gains"]["K"] == [[1.0, 1.0], [1.0, 1.0]]
    assert rec["lyapunov"]["residual_max_abs"] < 1e-10


@pytest.mark.slow
def test_json_output_and_out_dir(tmp_path, example_files):
    r = run(example_files["time_varying"], "--out", str(tmp_path / "o"), "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["mes"]["variant"] == "esa_gen_discrete"
    assert (tmp_path / "o" / "design.json").exists()


def _model(tmp_path, body, name="m.py"):
    p = tmp_path / name
    p.write_text("import casadi as ca\nimport esiac_sym as es\nx = ca.SX.sym('x', 2)\n" + body)
    return str(p)


@pytest.mark.parametrize("body, pattern", [
    ("system = es.System(name='m', x=x, f=ca.vertcat(x[1], 0), g=ca.vertcat(0, 1), h=x[0] + ca.SX.sym('k'),"
     " domain=([-1, -1], [1, 1]))\n", r"m\.py:\d+: h uses symbol\(s\) k"),
    ("system = es.System(name='m', x=x, f=ca.vertcat(x[1], 0), g=ca.vertcat(0, x[0]), h=x[0],"
     " domain=([-1, -1], [1, 1]))\n", r"m\.py: output y1: relative degree not well defined"),
    ("system = es.System(name='m', x=x, f=ca.vertcat(x[1], 0), g=ca.vertcat(0, 1), h=x[0],"
     " domain=([-1, -1], [1, 1]))\ndesign = es.Design(gains=es.ExplicitGains([[1, -1]]))\n",
     r"m\.py: output y1: gains K = \[1.0, -1.0\] give a non-Hurwitz"),
    ("system = 5\n", r"m\.py: 'system' must be an esiac_sym.System"),
    ("def (:\n", r"m\.py:4: not a valid Python model file"),
])
def test_errors_are_one_line_exit_1(tmp_path, body, pattern):
    import re

    out = tmp_path / "generated" / "m"
    out.mkdir(parents=True)
    (out / "keep.txt").write_text("previous run")
    r = run(_model(tmp_path, body), cwd=tmp_path)
    assert r.returncode == 1
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("esiac-design: error: "), r.stderr
    assert re.search(pattern, lines[0]), lines[0]
    assert "Traceback" not in r.stderr
    assert (out / "keep.txt").read_text() == "previous run" and sorted(os.listdir(out)) == ["keep.txt"]


def test_debug_shows_traceback(tmp_path):
    r = run(_model(tmp_path, "system = 5\n"), "--debug", cwd=tmp_path)
    assert r.returncode == 1 and "Traceback" in r.stderr


@pytest.mark.parametrize("args", [["--bogus"], []])
def test_usage_errors_exit_2(args, tmp_path):
    r = run(*args, cwd=tmp_path)
    assert r.returncode == 2


def test_missing_file_and_directory_exit_2(tmp_path):
    r = run(str(tmp_path / "none.py"), cwd=tmp_path)
    assert r.returncode == 2 and "does not exist" in r.stderr
    r = run(str(tmp_path), cwd=tmp_path)
    assert r.returncode == 2 and "is a directory" in r.stderr


def test_help_documents_every_option():
    r = run("--help")
    assert r.returncode == 0
    for opt in ("--out", "--real", "--no-codegen", "--no-write", "--force", "--json", "--allow-internal-dynamics",
                "--verbose", "--debug", "--version", "--jobs", "--fmu", "--pil"):
        assert opt in r.stdout
    assert "exit codes" in r.stdout


@pytest.mark.slow
def test_internal_dynamics_flag(tmp_path):
    body = ("system = es.System(name='zd', x=x, f=ca.vertcat(0, -x[1] + x[0]), g=ca.vertcat(1, 0), h=x[0],"
            " domain=([-1, -1], [1, 1]))\n")
    path = _model(tmp_path, body)
    r = run(path, "--no-write", cwd=tmp_path)
    assert r.returncode == 1 and "internal dynamics of dimension 1" in r.stderr
    r = run(path, "--no-write", "--allow-internal-dynamics", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "internal dynamics of dimension 1" in r.stdout


@pytest.mark.slow
def test_output_folder_of_another_model_or_foreign_files_is_kept(tmp_path, example_files):
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("precious")
    r = run(example_files["time_varying"], "--out", str(foreign))
    assert r.returncode == 1 and "did not write" in r.stderr
    assert (foreign / "notes.txt").read_text() == "precious"
    other = tmp_path / "other"
    assert run(example_files["state_dependent"], "--out", str(other)).returncode == 0
    before = (other / "design.json").read_bytes()
    r = run(example_files["time_varying"], "--out", str(other))
    assert r.returncode == 1 and "'manipulator_state_dependent', not 'manipulator_time_varying'" in r.stderr
    assert (other / "design.json").read_bytes() == before
    assert run(example_files["time_varying"], "--out", str(other), "--force").returncode == 0
    # the same model replaces its own output
    assert run(example_files["time_varying"], "--out", str(other)).returncode == 0


def test_out_is_a_file(tmp_path, example_files):
    f = tmp_path / "afile"
    f.write_text("x")
    r = run(example_files["time_varying"], "--out", str(f))
    assert r.returncode == 1 and "is not a folder" in r.stderr and f.read_text() == "x"


@pytest.mark.slow
def test_check_writes_nothing_and_exits_4_when_stale(tmp_path):
    model = tmp_path / "m.py"
    model.write_text(
        "import casadi as ca\nimport esiac_sym as es\n"
        "x = ca.SX.sym('x', 2)\n"
        "system = es.System(name='chk', x=x, f=ca.vertcat(x[1], -ca.sin(x[0])), g=ca.vertcat(0, 1), h=x[0],\n"
        "                   domain=([-1, -1], [1, 1]))\n"
        "design = es.Design(gains=es.LQRGains(), mes=None, uncertainty=None)\n")
    missing = run(str(model), "--check", cwd=tmp_path)
    assert missing.returncode == 4 and "stale: generated/chk/: does not exist" in missing.stdout
    assert not (tmp_path / "generated").exists()  # --check writes nothing
    assert run(str(model), cwd=tmp_path).returncode == 0
    folder = tmp_path / "generated" / "chk"
    before = {p.name: p.read_bytes() for p in folder.iterdir()}
    ok = run(str(model), "--check", cwd=tmp_path)
    assert ok.returncode == 0 and "current: generated/chk/" in ok.stdout, ok.stdout + ok.stderr
    # a rounding flip of a 6-digit diagnostic is not a change ...
    rec = json.loads(before["design.json"])
    v = rec["linearization"]["checks"]["decoupling_min_singular_value"]
    rec["linearization"]["checks"]["decoupling_min_singular_value"] = float(f"{v * (1 + 1.5e-6):.5e}")
    (folder / "design.json").write_text(json.dumps(rec, indent=2, sort_keys=True) + "\n")
    assert run(str(model), "--check", cwd=tmp_path).returncode == 0
    # ... a changed gain is
    rec["gains"]["K"][0][0] *= 1.0001
    (folder / "design.json").write_text(json.dumps(rec, indent=2, sort_keys=True) + "\n")
    stale = run(str(model), "--check", cwd=tmp_path)
    assert stale.returncode == 4 and "stale: generated/chk/design.json: gains/K[0][0]" in stale.stdout, stale.stdout
    assert "output is stale" in stale.stderr
    assert (folder / "design.json").read_text() == json.dumps(rec, indent=2, sort_keys=True) + "\n"  # untouched
    assert run(str(model), "--check", "--force", cwd=tmp_path).returncode == 2


@pytest.mark.slow
def test_warnings_of_scipy_casadi_and_the_model_go_to_the_verbose_log(tmp_path):
    model = tmp_path / "w.py"
    model.write_text(
        "import warnings\nimport casadi as ca\nimport numpy as np\nimport esiac_sym as es\n"
        "warnings.warn('careful with this model', RuntimeWarning)\n"
        "np.log(np.array([-1.0]))  # numpy: invalid value\n"
        "_x = ca.SX.sym('_x')\n"
        "ca.integrator('I', 'cvodes', {'x': _x, 'ode': -_x}, {'tf': 1.0})  # CasADi: a deprecation WARNING\n"
        "x = ca.SX.sym('x', 2)\n"
        "system = es.System(name='w', x=x, f=ca.vertcat(x[1], -ca.sin(x[0])), g=ca.vertcat(0, 1), h=x[0],\n"
        "                   domain=([-1, -1], [1, 1]))\n"
        "design = es.Design(mes=None, uncertainty=None)\n")
    quiet = run(str(model), "--no-write", cwd=tmp_path)
    assert quiet.returncode == 0 and quiet.stderr == "", quiet.stderr
    loud = run(str(model), "--no-write", "-v", cwd=tmp_path)
    assert loud.returncode == 0
    assert "RuntimeWarning: careful with this model" in loud.stderr
    assert "RuntimeWarning: invalid value encountered in log" in loud.stderr
    assert "CasADi - " in loud.stderr and "deprecated" in loud.stderr
    # and an error stays one line, the warnings in the log only
    bad = tmp_path / "bad.py"
    bad.write_text(model.read_text().replace("design = es.Design(mes=None, uncertainty=None)",
                                             "design = es.Design(gains=es.ExplicitGains([[1.0, -1.0]]))"))
    r = run(str(bad), "--no-write", cwd=tmp_path)
    assert r.returncode == 1 and len(r.stderr.strip().splitlines()) == 1, r.stderr


def _tiny(path, name, gain="1.0", bad=False):
    body = ("import casadi as ca\nimport esiac_sym as es\nx = ca.SX.sym('x', 2)\n"
            f"system = es.System(name={name!r}, x=x, f=ca.vertcat(x[1], -{gain} * ca.sin(x[0])), "
            "g=ca.vertcat(0, 1), h=x[0], domain=([-1, -1], [1, 1]))\n")
    if bad:
        body += "system = 3\n"
    path.write_text(body)
    return str(path)


@pytest.mark.slow
def test_several_model_files_run_side_by_side_and_print_in_their_order(tmp_path):
    """--jobs 2 (forked workers) prints exactly what --jobs 1 prints, file by file, with the worst exit code."""
    a = _tiny(tmp_path / "a.py", "plant_a")
    b = _tiny(tmp_path / "b.py", "plant_b", gain="2.0")
    bad = _tiny(tmp_path / "c.py", "plant_c", bad=True)
    seq = run(a, b, "--jobs", "1", "--no-write", cwd=tmp_path)
    par = run(a, b, "--jobs", "2", "--no-write", cwd=tmp_path)
    assert seq.returncode == par.returncode == 0
    assert par.stdout == seq.stdout and par.stderr == seq.stderr == ""
    assert par.stdout.index("model plant_a") < par.stdout.index("model plant_b")
    mixed = run(bad, a, "--jobs", "2", "--no-write", cwd=tmp_path)
    assert mixed.returncode == 1 and "model plant_a" in mixed.stdout
    assert mixed.stderr.count("esiac-design: error:") == 1 and "c.py" in mixed.stderr
    assert run(a, "--jobs", "0", cwd=tmp_path).returncode == 2


@pytest.mark.slow
def test_fmu_and_pil_flags(tmp_path):
    """--fmu writes <out>.fmu beside the folder (fmpy reads it); --pil writes reports/pil/<name>/ or fails in one
    line without the cross toolchain; both need writing (usage error with --no-write or --check)."""
    import shutil

    from esiac_sym.verify.targets.pil import measure as pil_measure

    path = tmp_path / "m.py"
    path.write_text("import casadi as ca\nimport esiac_sym as es\nx = ca.SX.sym('x', 2)\nt = ca.SX.sym('t')\n"
                    "system = es.System(name='clitiny', x=x, f=ca.vertcat(x[1], -ca.sin(x[0])), g=ca.vertcat(0, 1), "
                    "h=x[0], domain=([-1, -2], [1, 2]))\n"
                    "design = es.Design(reference=es.Reference.symbolic(t, 0.3 * ca.sin(t)), sample_period=0.01, "
                    "scenarios=[es.Scenario('s', delta=[0.2], iterations=2)])\n")
    for bad in (["--no-write", "--fmu"], ["--check", "--pil"]):
        r = run(str(path), *bad, cwd=tmp_path)
        assert r.returncode == 2, (bad, r.stderr)
    if shutil.which("gcc") is None:
        pytest.skip("the FMU binary is built with gcc")
    r = run(str(path), "--fmu", "--pil", cwd=tmp_path)
    if pil_measure.pil_available():
        assert r.returncode == 0, r.stderr
        assert "wrote reports/pil/clitiny/" in r.stdout
        rec = json.loads((tmp_path / "reports" / "pil" / "clitiny" / "report.json").read_text())
        assert rec["model"] == "clitiny" and rec["float"]["versus_host"]["passed"]
        assert "instructions, not cycles" in (tmp_path / "reports" / "pil" / "clitiny" / "report.md").read_text()
    else:  # refused before anything is written
        assert r.returncode == 1 and r.stderr.count("\n") == 1 and "arm-none-eabi-gcc" in r.stderr
        assert not (tmp_path / "generated").exists()
        r = run(str(path), "--fmu", cwd=tmp_path)
        assert r.returncode == 0, r.stderr
    assert "wrote generated/clitiny.fmu" in r.stdout
    import zipfile

    names = zipfile.ZipFile(tmp_path / "generated" / "clitiny.fmu").namelist()
    assert "modelDescription.xml" in names and "sources/clitiny_esiac.c" in names
    assert any(n.startswith("binaries/") for n in names)
