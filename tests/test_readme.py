"""The README runs as written: its model file, its Python blocks and every ``esiac-design`` command it shows.

Nothing is copied from the README into this file: the blocks are extracted
from ``README.md`` at test time, so the README cannot drift from the tool.

* ``<!-- file: NAME -->`` before a code block: the block is written to NAME;
* every other ``python`` block is executed, in order, in one namespace;
* every ``esiac-design`` command of a ``sh`` block is run (without a shell;
  ``*`` is expanded as a shell would), in a scratch folder: the tutorial's
  there, the main job's on a copy of ``examples/``, whose output must then
  equal the committed ``generated/`` and ``reports/`` (rounding of the last
  kept digit apart) and print the lines the README shows as its output.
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

from esiac_sym.artifacts import compare_files, read_folder

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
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


def _committed_folder(rel: str, dest) -> str:
    """``rel`` (a folder of the repository) as committed at git HEAD, copied to ``dest``; as on disk outside git.

    CI runs the README's main job before the tests, which rewrites ``generated/``
    and ``reports/`` in place: the comparison must be with what was committed.
    """
    try:
        ls = subprocess.run(["git", "-C", ROOT, "ls-tree", "-r", "--name-only", "HEAD", rel],
                            capture_output=True, text=True, timeout=60)
    except (OSError, subprocess.SubprocessError):
        ls = None
    if ls is None or ls.returncode != 0:
        shutil.copytree(os.path.join(ROOT, rel), dest)
        return str(dest)
    for path in ls.stdout.split():
        blob = subprocess.run(["git", "-C", ROOT, "show", f"HEAD:{path}"], capture_output=True, timeout=60, check=True)
        target = os.path.join(str(dest), os.path.relpath(path, rel))
        os.makedirs(os.path.dirname(target), exist_ok=True)
        with open(target, "wb") as fh:
            fh.write(blob.stdout)
    return str(dest)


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


@pytest.mark.slow
def test_main_job_reproduces_the_committed_output_and_the_readme_output(tmp_path):
    shutil.copytree(os.path.join(ROOT, "examples"), tmp_path / "examples")
    main = [c for c in commands() if any(a.startswith("examples/") for a in c)]
    assert main
    out = ""
    for cmd in main:
        r = _run(cmd, str(tmp_path))
        assert r.returncode == 0, f"esiac-design {' '.join(cmd)}: exit {r.returncode}\n{r.stdout}\n{r.stderr}"
        out += r.stdout
    stale = []
    for top in ("generated", "reports"):
        committed = _committed_folder(top, tmp_path / "committed" / top)
        made = sorted(os.listdir(tmp_path / top))
        assert sorted(os.listdir(committed)) == made, f"{top}/: committed {sorted(os.listdir(committed))}, made {made}"
        volatile = ("timing.json", "results.jsonl", "run.json")  # a campaign's raw records and run are not committed
        for name in made:
            new = read_folder(str(tmp_path / top / name), volatile)
            stale += [f"{top}/{name}/{d}" for d in compare_files(new, os.path.join(committed, name), volatile)]
    assert not stale, "committed output is stale (regenerate with the README's main job):\n" + "\n".join(stale)
    # the README's campaign on a Dask LocalCluster gives the records of local processes, bit for bit
    dask_runs = [c[c.index("--campaign-out") + 1] for c in main if "--dask" in c]
    assert dask_runs, "the README shows no campaign on Dask"
    for folder in dask_runs:
        local = tmp_path / "reports" / "manipulator_time_varying" / "campaign_robustness"
        assert (tmp_path / folder / "results.jsonl").read_bytes() == (local / "results.jsonl").read_bytes()
        assert (tmp_path / folder / "report.md").read_bytes() == (local / "report.md").read_bytes()
    # every line the README shows as this command's output is printed by it
    lines = set(line.rstrip() for line in out.splitlines())
    shown = [b for info, b, _ in blocks() if info == "" and ("model manipulator" in b or "scenario  kind" in b
                                                             or "campaign robustness:" in b)]
    assert shown, "the README shows no output of the main job"
    for b in shown:
        for line in b.splitlines():
            if line.strip() and not line.startswith("..."):
                assert line.rstrip() in lines, f"README output line not printed by the main job: {line!r}"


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
