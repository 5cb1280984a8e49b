"""Output folders: only the tool's own files are ever replaced, links are followed, nothing is left behind.

``esiac_sym.artifacts.write_folder`` (and ``runner.write_output``, ``report.write``
on top of it) against a previous folder built by hand: each test snapshots the
folder, hidden entries included, and checks it byte for byte after a refusal or
a failure, and that no ``.<name>.tmp-*`` / ``.<name>.old-*`` is left next to it.
"""

import json
import os
import shutil
import signal
import subprocess
import sys

import pytest

from esiac_sym import artifacts
from esiac_sym.artifacts import check_folder, dumps_json, write_folder
from esiac_sym.errors import CodegenError
from esiac_sym.report.write import check_report_folder
from esiac_sym.workflow.stages import write_output

BIN = os.path.join(os.path.dirname(sys.executable), "esiac-design")
CMD = [BIN] if os.path.exists(BIN) else [sys.executable, "-m", "esiac_cli.main"]

MODEL = ("import casadi as ca\nimport esiac_sym as es\nx = ca.SX.sym('x', 2)\n"
         "system = es.System(name='m', x=x, f=ca.vertcat(x[1], -x[0]), g=ca.vertcat(0, 1), h=x[0],"
         " domain=([-1, -1], [1, 1]))\n")


def files_of(model="m", build_products=(), **extra):
    """A folder's files as the runner makes them: the C code and a design.json that lists them all."""
    files = {f"{model}.c": "int m;\n", f"{model}.h": "extern int m;\n", **extra}
    files["design.json"] = dumps_json({"model": model, "files": sorted(set(files) | {"design.json"}),
                                       "build_products": list(build_products)})
    return files


def snapshot(folder):
    """Every entry under ``folder`` (hidden ones and links included): relative name -> bytes or link target."""
    out = {}
    for root, dirs, fs in os.walk(folder):
        for d in dirs:
            p = os.path.join(root, d)
            out[os.path.relpath(p, folder) + "/"] = os.readlink(p) if os.path.islink(p) else b""
        for f in fs:
            p = os.path.join(root, f)
            out[os.path.relpath(p, folder)] = os.readlink(p) if os.path.islink(p) else open(p, "rb").read()
    return out


def leftovers(parent):
    return sorted(e for e in os.listdir(parent) if ".tmp-" in e or ".old-" in e)


@pytest.fixture
def previous(tmp_path):
    """``generated/m`` as this version writes it."""
    out = tmp_path / "generated" / "m"
    write_output(str(out), files_of(), model="m")
    return out


# -- ownership -------------------------------------------------------------------------------------------------

def _plant(out, what):
    if what == "notes.txt":
        (out / "notes.txt").write_text("my notes")
    elif what == ".git/":
        (out / ".git").mkdir()
        (out / ".git" / "HEAD").write_text("ref: refs/heads/main\n")
    elif what == "build/":
        (out / "build").mkdir()
        (out / "build" / "m.o").write_bytes(b"\x7fELF")
    elif what == "empty/":
        (out / "empty").mkdir()
    elif what == "m.c":  # a listed name that is now a link to the user's file: the link is not the tool's
        (out / "m.c").unlink()
        (out.parent / "mine.c").write_text("int mine;\n")
        os.symlink(out.parent / "mine.c", out / "m.c")


@pytest.mark.parametrize("what", ["notes.txt", ".git/", "build/", "empty/", "m.c"])
@pytest.mark.parametrize("force", [False, True])
def test_a_folder_holding_a_file_the_tool_did_not_write_is_never_replaced(previous, what, force):
    _plant(previous, what)
    before = snapshot(previous)
    with pytest.raises(CodegenError, match=rf"holds {what}, which esiac_sym did not write .*never deletes files it "
                                           rf"did not write \(move {what} away"):
        write_output(str(previous), files_of(), model="m", force=force)
    assert snapshot(previous) == before
    assert leftovers(previous.parent) == []


def test_a_folder_without_a_marker_is_foreign_even_when_it_holds_only_hidden_files(tmp_path):
    out = tmp_path / "repo"
    (out / ".git").mkdir(parents=True)
    (out / ".git" / "HEAD").write_text("ref\n")
    before = snapshot(out)
    for force in (False, True):
        with pytest.raises(CodegenError, match=r"holds \.git/, which esiac_sym did not write \(the folder has no "
                                               r"design\.json\)"):
            write_output(str(out), files_of(), model="m", force=force)
    assert snapshot(out) == before and leftovers(tmp_path) == []


def test_own_output_is_replaced_and_files_no_longer_written_go(previous):
    write_output(str(previous), files_of(extra="x"), model="m")  # one more file, listed
    assert sorted(os.listdir(previous)) == ["design.json", "extra", "m.c", "m.h"]
    write_output(str(previous), files_of(), model="m")  # the listed extra goes: the tool wrote it
    assert sorted(os.listdir(previous)) == ["design.json", "m.c", "m.h"]
    assert json.loads((previous / "design.json").read_text())["files"] == ["design.json", "m.c", "m.h"]
    assert leftovers(previous.parent) == []


def test_what_the_folders_own_build_makes_is_the_tools(tmp_path):
    out = tmp_path / "o"
    write_output(str(out), files_of(build_products=["libm.a", "m.o"]), model="m")
    (out / "m.o").write_bytes(b"\x7fELF")
    write_output(str(out), files_of(build_products=["libm.a", "m.o"]), model="m")
    assert sorted(os.listdir(out)) == ["design.json", "m.c", "m.h"]
    (out / "m.so").write_bytes(b"\x7fELF")  # not what the Makefile builds
    with pytest.raises(CodegenError, match=r"holds m\.so, which esiac_sym did not write"):
        write_output(str(out), files_of(), model="m")


def test_force_replaces_another_models_output_but_not_a_foreign_file(tmp_path):
    out = tmp_path / "o"
    write_output(str(out), files_of("a"), model="a")
    with pytest.raises(CodegenError, match=r"holds the output of model 'a', not 'b'; refusing"):
        write_output(str(out), files_of("b"), model="b")
    write_output(str(out), files_of("b"), model="b", force=True)
    assert sorted(os.listdir(out)) == ["b.c", "b.h", "design.json"]
    (out / "notes.txt").write_text("x")
    with pytest.raises(CodegenError, match=r"holds notes\.txt"):
        write_output(str(out), files_of("c"), model="c", force=True)
    assert (out / "notes.txt").read_text() == "x" and (out / "b.c").exists()


def test_the_marker_written_must_list_exactly_the_files_written(tmp_path):
    out = tmp_path / "o"
    bad = {"m.c": "int m;\n", "design.json": dumps_json({"model": "m", "files": ["design.json"]})}
    with pytest.raises(CodegenError, match=r"design\.json written lists \['design\.json'\] but the files written "
                                           r"are \['design\.json', 'm\.c'\]"):
        write_folder(str(out), bad, model="m")
    assert not out.exists() and leftovers(tmp_path) == []


LEGACY_C = ["CMakeLists.txt", "Makefile", "README.md", "design.json", "example_m.c", "m.c", "m.h", "manifest.json"]


def _legacy(out, names=LEGACY_C):
    out.mkdir(parents=True)
    for n in names:
        (out / n).write_text('{"model": "m"}\n' if n == "design.json" else f"old {n}\n")


def test_a_folder_of_the_previous_version_is_replaced_when_it_holds_only_its_files(tmp_path):
    """An earlier design.json lists no files: the names that version wrote (for the model it names) are the tool's."""
    out = tmp_path / "generated" / "m"
    _legacy(out)
    write_output(str(out), {"design.json": dumps_json({"model": "m", "files": ["design.json"]})}, model="m")
    assert os.listdir(out) == ["design.json"]  # --no-codegen over an old C folder: the old C code was the tool's
    assert leftovers(out.parent) == []


def test_a_folder_of_the_previous_version_with_a_foreign_file_is_kept(tmp_path):
    out = tmp_path / "generated" / "m"
    _legacy(out, LEGACY_C + ["notes.txt"])
    before = snapshot(out)
    with pytest.raises(CodegenError, match=r"holds notes\.txt, which esiac_sym did not write \(not a file esiac_sym "
                                           r"writes there\)"):
        write_output(str(out), files_of(), model="m", force=True)
    assert snapshot(out) == before


def test_a_report_folder_of_the_previous_version(tmp_path):
    """report.json without a list: the three records and the six figures of each scenario it names are the tool's."""
    rep = tmp_path / "reports" / "m"
    rep.mkdir(parents=True)
    (rep / "report.json").write_text(json.dumps({"model": "m", "scenarios": [{"scenario": {"name": "paper"}}]}))
    for n in ["report.md", "timing.json", "paper_tracking.png", "paper_iss.png", "paper_derivatives.png"]:
        (rep / n).write_text("x")
    assert check_report_folder(str(rep), "m") == str(rep)
    with pytest.raises(CodegenError, match=r"holds the output of model 'm', not 'other'"):
        check_report_folder(str(rep), "other")
    (rep / "other_cost.png").write_text("a figure the tool did not make")
    with pytest.raises(CodegenError, match=r"holds other_cost\.png, which esiac_sym did not write"):
        check_report_folder(str(rep), "m")


# -- symbolic links ------------------------------------------------------------------------------------------

def test_a_symlinked_output_folder_is_followed_and_kept(tmp_path, previous):
    link = tmp_path / "out"
    os.symlink(previous, link)
    assert write_output(str(link), files_of(extra="new"), model="m") == str(link)
    assert os.path.islink(link) and os.readlink(link) == str(previous)
    assert sorted(os.listdir(previous)) == ["design.json", "extra", "m.c", "m.h"]
    assert leftovers(tmp_path) == [] and leftovers(previous.parent) == []
    # a link whose folder does not exist yet: the folder is made where it points
    dangling = tmp_path / "later"
    os.symlink(tmp_path / "elsewhere" / "m", dangling)
    write_output(str(dangling), files_of(), model="m")
    assert os.path.islink(dangling) and sorted(os.listdir(tmp_path / "elsewhere" / "m")) == ["design.json", "m.c",
                                                                                             "m.h"]
    # a foreign file behind the link is as safe as anywhere else
    (previous / "notes.txt").write_text("x")
    with pytest.raises(CodegenError, match=r"holds notes\.txt"):
        write_output(str(link), files_of(), model="m")
    assert os.path.islink(link) and (previous / "notes.txt").exists() and leftovers(previous.parent) == []


# -- failures leave the previous folder and nothing else ------------------------------------------------------

@pytest.mark.parametrize("exc", [RuntimeError("boom"), KeyboardInterrupt(), OSError(28, "No space left on device")])
def test_a_failing_write_leaves_the_previous_output_and_no_temporary_folder(previous, exc):
    before = snapshot(previous)

    def fill(tmp):
        with open(os.path.join(tmp, "m.c"), "w") as fh:
            fh.write("half")
        raise exc

    expected = CodegenError if isinstance(exc, OSError) else type(exc)
    with pytest.raises(expected):
        write_output(str(previous), fill, model="m")
    assert snapshot(previous) == before
    assert leftovers(previous.parent) == []


@pytest.mark.parametrize("which", [1, 2])
def test_a_failing_rename_leaves_the_previous_output_and_no_temporary_folder(previous, monkeypatch, which):
    before = snapshot(previous)
    real_rename, calls = os.rename, []

    def rename(src, dst):
        calls.append((src, dst))
        if len(calls) == which:
            raise OSError(18, "Invalid cross-device link")
        real_rename(src, dst)

    monkeypatch.setattr(artifacts.os, "rename", rename)
    with pytest.raises(CodegenError, match=r"writing the output failed: Invalid cross-device link"):
        write_output(str(previous), files_of(extra="new"), model="m")
    monkeypatch.undo()
    assert snapshot(previous) == before
    assert leftovers(previous.parent) == []


def test_sigint_during_the_swap_is_held_until_the_swap_and_clean_up_are_done(previous, monkeypatch):
    real_rename = os.rename

    def rename(src, dst):
        real_rename(src, dst)
        os.kill(os.getpid(), signal.SIGINT)  # arrives between the two renames

    monkeypatch.setattr(artifacts.os, "rename", rename)
    with pytest.raises(KeyboardInterrupt):
        write_output(str(previous), files_of(extra="new"), model="m")
    monkeypatch.undo()
    assert sorted(os.listdir(previous)) == ["design.json", "extra", "m.c", "m.h"]  # the new output, whole
    assert leftovers(previous.parent) == []


def test_removing_the_previous_output_is_retried_and_a_failure_names_the_leftover(previous, monkeypatch):
    real_rmtree, calls = artifacts.shutil.rmtree, []

    def flaky(path, *a, **k):
        calls.append(path)
        if len(calls) == 1:
            raise PermissionError(13, "Permission denied")
        real_rmtree(path, *a, **k)

    monkeypatch.setattr(artifacts.shutil, "rmtree", flaky)
    write_output(str(previous), files_of(extra="new"), model="m")
    assert len(calls) == 2 and leftovers(previous.parent) == []  # retried after making it writable

    def stuck(path, *a, **k):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(artifacts.shutil, "rmtree", stuck)
    with pytest.raises(CodegenError) as err:
        write_output(str(previous), files_of(), model="m")
    monkeypatch.undo()
    left = leftovers(previous.parent)
    assert len(left) == 1 and left[0].startswith(".m.old-")
    assert f"written, but the previous output, moved aside to {previous.parent / left[0]}, could not be removed " \
           "(Permission denied): remove it by hand" in str(err.value)
    assert sorted(os.listdir(previous)) == ["design.json", "m.c", "m.h"]  # the new output is in place


def test_check_folder_refuses_what_write_folder_refuses(previous):
    assert check_folder(str(previous), sorted(files_of()), model="m") == str(previous)
    (previous / "notes.txt").write_text("x")
    with pytest.raises(CodegenError, match=r"holds notes\.txt"):
        check_folder(str(previous), sorted(files_of()), model="m")


# -- the command line -----------------------------------------------------------------------------------------

@pytest.mark.slow
def test_cli_keeps_a_users_file_and_a_git_folder(tmp_path):
    (tmp_path / "m.py").write_text(MODEL)
    assert subprocess.run(CMD + ["m.py"], cwd=tmp_path, capture_output=True).returncode == 0
    out = tmp_path / "generated" / "m"
    assert json.loads((out / "design.json").read_text())["files"] == sorted(os.listdir(out))
    (out / "notes.txt").write_text("my notes")
    for extra in ([], ["--force"]):
        before = snapshot(out)
        r = subprocess.run(CMD + ["m.py"] + extra, cwd=tmp_path, capture_output=True, text=True)
        assert r.returncode == 1 and snapshot(out) == before
        assert r.stderr.count("\n") == 1 and r.stderr.startswith("esiac-design: error: m.py: ")
        assert "holds notes.txt, which esiac_sym did not write" in r.stderr
    (out / "notes.txt").unlink()
    # what the generated Makefile builds in the folder is listed, and replaced (the output of `make` itself)
    if shutil.which("make") and any(shutil.which(c) for c in ("cc", "gcc")):
        rec = json.loads((out / "design.json").read_text())
        assert subprocess.run(["make", "-s"], cwd=out, capture_output=True).returncode == 0
        built = sorted(set(os.listdir(out)) - set(rec["files"]))
        assert built == rec["build_products"] == ["example_m", "libm.a", "m.o", "m_esiac.o"]
        assert subprocess.run(CMD + ["m.py"], cwd=tmp_path, capture_output=True).returncode == 0
        assert sorted(os.listdir(out)) == rec["files"]
    repo = tmp_path / "repo"
    (repo / ".git").mkdir(parents=True)
    (repo / ".git" / "HEAD").write_text("ref\n")
    r = subprocess.run(CMD + ["m.py", "--out", "repo", "--force"], cwd=tmp_path, capture_output=True, text=True)
    assert r.returncode == 1 and "holds .git/" in r.stderr and (repo / ".git" / "HEAD").read_text() == "ref\n"
    assert leftovers(tmp_path) == [] and leftovers(out.parent) == []


VERIFY_MODEL = MODEL + """t = ca.SX.sym('t')
design = es.Design(reference=es.Reference.symbolic(t, ca.sin(t)), gains=es.ExplicitGains([[1, 2]]),
                   mes=es.DiscreteMESGen(alpha=[0.01], kappa=[0.01], omega=[9.9], t_f=1.0),
                   scenarios=[es.Scenario('s', delta=(0.5,), x0=(0.2, 0.0), iterations=1,
                                          integrator=es.IntegratorSpec(samples=21))])
"""


@pytest.mark.slow
def test_cli_report_folder_lists_its_files_and_is_checked_before_anything_is_written(tmp_path):
    (tmp_path / "m.py").write_text(VERIFY_MODEL)
    r = subprocess.run(CMD + ["m.py", "--verify", "--no-sil"], cwd=tmp_path, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    rep, gen = tmp_path / "reports" / "m", tmp_path / "generated" / "m"
    assert json.loads((rep / "report.json").read_text())["files"] == sorted(os.listdir(rep))
    assert "timing.json" in os.listdir(rep) and "s_tracking.png" in os.listdir(rep)
    (rep / "notes.txt").write_text("my notes")
    before = snapshot(gen), snapshot(rep)
    r = subprocess.run(CMD + ["m.py", "--verify", "--no-sil", "--force"], cwd=tmp_path, capture_output=True,
                       text=True)
    assert r.returncode == 1 and r.stderr.count("\n") == 1, r.stderr
    assert "reports/m: holds notes.txt, which esiac_sym did not write" in r.stderr
    assert (snapshot(gen), snapshot(rep)) == before  # refused before generated/m was written
    assert leftovers(tmp_path / "reports") == [] and leftovers(tmp_path / "generated") == []


def test_a_failing_software_in_the_loop_build_leaves_no_build_folder(tmp_path, monkeypatch):
    import tempfile

    import numpy as np

    import esiac_sym as es
    from esiac_sym.verify.targets import sil
    from esiac_sym.verify.closed_loop import build_closed_loop

    if shutil.which("false") is None:
        pytest.skip("no `false` to stand in for a failing compiler")
    ns = {}
    exec(VERIFY_MODEL, ns)
    res = es.design(ns["system"], ns["design"])
    cl = build_closed_loop(res, res.spec.scenarios[0])
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    with pytest.raises(CodegenError):
        sil.build_compiled(res, cl, np.linspace(0.0, 1.0, 21), 0.05, cc="false")
    assert os.listdir(tmp_path) == []
