"""The README runs as written: its model file, its Python blocks and every ``esiac-design`` command it shows.

Nothing is copied from the README into this file: the blocks are extracted
from ``README.md`` at test time, so the README cannot drift from the tool.

* ``<!-- file: NAME -->`` before a code block: the block is written to NAME;
* every other ``python`` block is executed, in order, in one namespace;
* every ``esiac-design`` command of a ``sh`` block is run (without a shell;
  ``*`` is expanded as a shell would), in a scratch folder: the tutorial's
  there, the main job's on a copy of ``examples/`` (per model file and the
  campaigns together, so that they run in parallel), with another machine's
  rounding (``tests/perturbed_cli.py``: every LAPACK, BLAS, Hessian and
  integrator input one ulp off); its output must then be byte-identical to the
  committed ``generated/`` and ``reports/`` and print the lines the README shows
  as its output.
"""

from __future__ import annotations

import glob
import json
import os
import re
import shlex
import shutil
import subprocess
import sys

import pytest

from esiac_sym.artifacts import compare_numbers, compare_texts

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
README = os.path.join(ROOT, "README.md")
CLI = [sys.executable, "-c", "import sys; from esiac_cli.main import main; sys.exit(main())"]


def blocks():
    """``(info, text, file_marker)`` of every fenced block of the README, in order."""
    with open(README, encoding="utf-8") as fh:
        text = fh.read()
    out = []
    for m in re.finditer(r"(?:<!-- file: (\S+) -->\n)?```(\w*)\n(.*?)```", text, re.S):
        out.append((m.group(2), m.group(3), m.group(1)))
    return out


def commands():
    """Every ``esiac-design`` command line of the README's ``sh`` blocks, as argument lists."""
    out = []
    for info, text, _ in blocks():
        if info != "sh":
            continue
        for line in text.splitlines():
            for part in line.split("&&"):
                part = part.strip()
                if part.startswith("esiac-design"):
                    out.append(shlex.split(part)[1:])
    return out


def _expand(args, cwd):
    out = []
    for a in args:
        hits = sorted(glob.glob(os.path.join(cwd, a))) if any(c in a for c in "*?[") else []
        out += [os.path.relpath(h, cwd) for h in hits] or [a]
    return out


def _run(args, cwd):
    return subprocess.run(CLI + _expand(args, cwd), cwd=cwd, capture_output=True, text=True, timeout=900)


def test_readme_has_the_blocks_this_test_runs():
    files = [f for _, _, f in blocks() if f]
    assert files == ["pendulum.py"], files
    cmds = commands()
    assert any("pendulum.py" in c and "--verify" in c for c in cmds), cmds
    assert any(any(a.startswith("examples/") for a in c) and "--verify" in c for c in cmds), cmds
    assert sum(info == "python" and not f for info, _, f in blocks()) >= 1


@pytest.mark.slow
def test_tutorial_runs_end_to_end(tmp_path, monkeypatch):
    for info, text, name in blocks():
        if name:
            (tmp_path / name).write_text(text, encoding="utf-8")
    tutorial = [c for c in commands() if not any(a.startswith("examples/") for a in c)]
    for cmd in tutorial:
        r = _run(cmd, str(tmp_path))
        assert r.returncode == 0, f"esiac-design {' '.join(cmd)}: exit {r.returncode}\n{r.stdout}\n{r.stderr}"
    assert (tmp_path / "generated" / "pendulum" / "pendulum.h").exists()
    record = json.loads((tmp_path / "reports" / "pendulum" / "report.json").read_text())
    assert record["passed"] is True
    # the README's prose numbers of the tutorial's run
    with open(README, encoding="utf-8") as fh:
        text = fh.read()
    m = re.search(r"`J` falls by about (\d+) %\s+and the estimate error by about (\d+) %", text)
    assert m, "the tutorial's sentence with the measured changes is missing"
    scen = record["scenarios"][0]
    J = scen["per_iteration"]["J"]
    est = scen["per_iteration"]["estimate_error"]
    dJ = 100 * (1 - sum(J[-10:]) / len(J[-10:]) / J[0])
    de = 100 * (1 - est[-1] / est[0])
    assert abs(dJ - int(m.group(1))) <= 5, (dJ, m.group(1))
    assert abs(de - int(m.group(2))) <= 5, (de, m.group(2))
    # then the Python blocks, in order, in the tutorial's folder
    monkeypatch.chdir(tmp_path)
    ns: dict = {}
    for info, code, name in blocks():
        if info == "python" and not name:
            exec(compile(code, "README.md", "exec"), ns)  # noqa: S102 - the README's own code
    assert ns["vr"].passed and tuple(ns["lin"].relative_degree) == (2,)


#: Models whose runs are bit-for-bit reproducible but not insensitive to a last-bit change of their initial
#: state, so the main job runs them with only LAPACK, BLAS and the Hessians perturbed: the exact sign of eq. case2
#: slides (which samples switch is decided in the last bit), and its stiff high-gain loops are integrated with
#: adaptive steps under a high-gain MES (a step accepted or not). Nothing machine-dependent enters their
#: simulations (CasADi's own linear algebra, no BLAS), so they give the same bits on every x86-64 CPU.
LAPACK_ONLY = {"manipulator_state_dependent"}
VOLATILE = ("timing.json", "results.jsonl", "run.json")  # run times and a campaign's raw records: not committed


def _main_job():
    """The README's main job as independent groups: ``(id, commands, [(folder, kept)], lapack_only)``.

    A verify command runs per model file (each writes its own ``generated/<name>/`` and ``reports/<name>/``
    without the campaign folders); the campaign commands run together (the Dask run is compared with the local
    one). ``kept``: the top-level subfolders the group compares (``None``: all but campaigns).
    """
    groups = []
    cmds = [c for c in commands() if any(a.startswith("examples/") for a in c)]
    for cmd in cmds:
        if "--campaign" in cmd:
            continue
        for f in _expand([a for a in cmd if a.startswith("examples/")], ROOT):
            name = os.path.splitext(os.path.basename(f))[0]
            rest = [a for a in cmd if not a.startswith("examples/")]
            groups.append((name, [[f, *rest]], [(f"generated/{name}", None), (f"reports/{name}", None)],
                           name in LAPACK_ONLY))
    camp = [c for c in cmds if "--campaign" in c]
    names = sorted({os.path.splitext(os.path.basename(a))[0] for c in camp for a in c if a.startswith("examples/")})
    groups.append(("campaigns", camp, [(f"reports/{n}", "campaign_*") for n in names], False))
    return groups


MAIN_JOB = _main_job()


def _committed(rel: str, dest) -> str:
    """``rel`` (a folder of the repository) as committed at git HEAD, in ``dest``; as on disk outside git.

    CI runs the README's main job before the tests, which rewrites ``generated/`` and ``reports/`` in place: the
    comparison must be with what was committed.
    """
    os.makedirs(dest, exist_ok=True)
    try:
        arch = subprocess.run(["git", "-C", ROOT, "archive", "--format=tar", "HEAD", rel], capture_output=True,
                              timeout=120)
    except (OSError, subprocess.SubprocessError):
        arch = None
    if arch is None or arch.returncode != 0:
        shutil.copytree(os.path.join(ROOT, rel), os.path.join(str(dest), rel), dirs_exist_ok=True)
    else:
        import io
        import tarfile

        with tarfile.open(fileobj=io.BytesIO(arch.stdout)) as tar:
            tar.extractall(str(dest), filter="data")
    return os.path.join(str(dest), rel)


def _bytes_differ(made: str, committed: str, kept) -> list:
    """The files of two folders that are not byte-identical (volatile files apart), with what differs."""
    import fnmatch

    def files(folder):
        out = {}
        for root, dirs, fs in os.walk(folder):
            rel_root = os.path.relpath(root, folder)
            if rel_root == ".":
                dirs[:] = [d for d in dirs if (fnmatch.fnmatch(d, kept) if kept else not d.startswith("campaign_"))]
                if kept:
                    fs = []
            for f in fs:
                if f not in VOLATILE:
                    p = os.path.join(root, f)
                    out[os.path.relpath(p, folder)] = p
        return out

    a, b = files(made), files(committed)
    out = [f"{k}: not committed" for k in sorted(set(a) - set(b))] + [f"{k}: not made" for k in sorted(set(b) - set(a))]
    for k in sorted(set(a) & set(b)):
        with open(a[k], "rb") as fa, open(b[k], "rb") as fb:
            x, y = fa.read(), fb.read()
        if x != y:
            out.append(f"{k}: bytes differ{_what_differs(k, x, y)}")
    return out


def _what_differs(name: str, made: bytes, committed: bytes) -> str:
    """A hint of what differs between two versions of a file (the first differences, rounding apart)."""
    if name.endswith(".png"):
        return " (figure)"
    try:
        a, b = committed.decode("utf-8"), made.decode("utf-8")
    except UnicodeDecodeError:
        return ""
    if name.endswith(".json"):
        d = compare_numbers(json.loads(a), json.loads(b))
    else:
        d = compare_texts(a, b, name)
    la, lb = a.splitlines(), b.splitlines()
    first = next((i for i, (u, v) in enumerate(zip(la, lb)) if u != v), None)
    where = f"; line {first + 1}: {la[first][:100]!r} -> {lb[first][:100]!r}" if first is not None else ""
    return f" ({'; '.join(d[:3]) or 'one unit of the last digit'}{where})"


@pytest.mark.slow
@pytest.mark.parametrize("group", MAIN_JOB, ids=[g[0] for g in MAIN_JOB])
def test_main_job_reproduces_the_committed_files_byte_for_byte_with_other_rounding(tmp_path, group):
    """The README's main job, with every LAPACK, BLAS, Hessian and integrator input one ulp off (another CPU's
    rounding; :mod:`lastbit`), writes exactly the committed bytes, and prints the output the README shows."""
    gid, cmds, folders, lapack_only = group
    shutil.copytree(os.path.join(ROOT, "examples"), tmp_path / "examples")
    runner = [sys.executable, os.path.join(ROOT, "tests", "perturbed_cli.py")] + (["--lapack-only"] if lapack_only
                                                                                  else [])
    out = ""
    for cmd in cmds:
        # a campaign's raw records are this machine's bits (not committed): the Dask run, whose spawned workers
        # the perturbation does not reach, runs as it is, and is compared with a local run as it is below
        plain = "--dask" in cmd
        r = subprocess.run((CLI if plain else runner) + _expand(cmd, str(tmp_path)), cwd=str(tmp_path),
                           capture_output=True, text=True, timeout=900)
        assert r.returncode == 0, f"esiac-design {' '.join(cmd)}: exit {r.returncode}\n{r.stdout}\n{r.stderr}"
        out += r.stdout
    stale = []
    for rel, kept in folders:
        committed = _committed(rel, tmp_path / "committed")
        stale += [f"{rel}/{d}" for d in _bytes_differ(str(tmp_path / rel), committed, kept)]
    assert not stale, ("the main job does not write the committed bytes when the last bits move (stale output, or a "
                       "value written with more digits than its computation fixes; esiac-design ... --check tells "
                       "which):\n" + "\n".join(stale))
    if gid == "campaigns":  # the README's campaign on a Dask LocalCluster gives the records of local processes
        dask_runs = [c[c.index("--campaign-out") + 1] for c in cmds if "--dask" in c]
        assert dask_runs, "the README shows no campaign on Dask"
        for cmd in [c for c in cmds if "--dask" in c]:
            folder = cmd[cmd.index("--campaign-out") + 1]
            i = cmd.index("--dask")
            local = [*cmd[:i], *cmd[i + 2:]]
            local[local.index("--campaign-out") + 1] = "local_run"
            r = _run(local, str(tmp_path))
            assert r.returncode == 0, r.stderr
            assert (tmp_path / folder / "results.jsonl").read_bytes() == \
                (tmp_path / "local_run" / "results.jsonl").read_bytes()
            assert (tmp_path / folder / "report.md").read_bytes() == (tmp_path / "local_run" / "report.md").read_bytes()
            committed = tmp_path / "reports" / "manipulator_time_varying" / "campaign_robustness" / "report.md"
            assert (tmp_path / folder / "report.md").read_bytes() == committed.read_bytes()
    # every line the README shows as this group's output is printed by it
    lines = set(line.rstrip() for line in out.splitlines())
    for b in _shown_outputs(gid):
        for line in b.splitlines():
            if line.strip() and not line.startswith("..."):
                assert line.rstrip() in lines, f"README output line not printed by the main job: {line!r}"


def _shown_outputs(gid: str) -> list:
    """The README's output blocks of the main job that group ``gid`` prints."""
    out = []
    for info, b, _ in blocks():
        if info != "":
            continue
        first = b.strip().splitlines()[0] if b.strip() else ""
        if gid == "campaigns" and "campaign robustness:" in b:
            out.append(b)
        elif first.startswith(f"model {gid}:") or first.startswith("scenario  kind") and gid in b:
            out.append(b)
    return out


def test_every_output_the_readme_shows_is_checked():
    shown = [b for info, b, _ in blocks() if info == "" and ("model manipulator" in b or "scenario  kind" in b
                                                             or "campaign robustness:" in b)]
    assert shown, "the README shows no output of the main job"
    owned = [b for g in MAIN_JOB for b in _shown_outputs(g[0])]
    assert all(b in owned for b in shown), "a README output block no test group prints"
    assert {g[0] for g in MAIN_JOB} >= {"manipulator_time_varying", "manipulator_state_dependent", "panda",
                                        "two_link_urdf", "campaigns"}


def test_ci_runs_exactly_the_readme_commands():
    """``.ci/run`` is the README's install-and-run command, then its test command (after the toolchain)."""
    sh = [b for info, b, _ in blocks() if info == "sh"]
    install, tests = sh[0].strip(), sh[1].strip()
    assert "pip install -e '.[test]'" in install and "esiac-design" in install
    assert tests.startswith("python -m pytest")
    with open(os.path.join(ROOT, ".ci", "run"), encoding="utf-8") as fh:
        lines = [line.strip() for line in fh if line.strip() and not line.lstrip().startswith("#")]
    assert lines[-2:] == [install, tests], lines[-2:]
    assert lines[0] == "set -euo pipefail"  # any failing step (pytest exit 5 included) fails CI
