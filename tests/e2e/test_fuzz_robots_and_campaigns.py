"""The fuzzer (hypothesis), second part: URDF robots, campaign declarations, command-line flags, engine faults.

1. **URDF mutations.** A valid robot (a tilted prismatic/continuous/revolute arm, or the paper's two-link arm)
   with one to three random mutations of its masses, inertias, origins, axes, limits, joint types, tree structure
   and size. ``es.library.from_urdf`` either returns a System whose ``H, C q', G`` and inverse dynamics agree with
   Pinocchio's model of the same file, or raises a ModelError of one line that starts with the file's path. Never
   another exception.
2. **Campaign declarations.** Random ``es.Campaign`` arguments (counts, seeds, keys, distributions with random
   parameters, grids): a one-line DesignError when it is declared or fitted to the design, or a campaign whose
   first sample runs (its record says pass or fail; nothing is raised).
3. **Command-line flags.** Random combinations of the campaign and verification flags with random values on a
   small model: exit 0, 1 (one line ``esiac-design: error: ...``) or 2 (argparse's usage), no traceback, no
   work folder left behind.
4. **Engine faults.** A worker killed, SIGINT, a full disk, a LocalCluster that does not start: at a random chunk,
   on one or two workers. The run ends in one line naming the cause (or finishes, when the fault is absorbed), and
   the next run (``--resume`` when something was kept, a plain run when not) gives the records of a run without
   faults, bit for bit.

Budget as ``tests/e2e/test_fuzz.py``: fixed and derandomized in CI, ``ESIAC_FUZZ=long`` ten times more with new
examples every run. A failure it finds is kept as a regular test (``tests/library/test_urdf.py``,
``tests/verify/test_campaign_faults.py``) or an ``@example`` here.
"""

from __future__ import annotations

import copy
import errno
import io
import json
import math
import os
import signal
import threading
import xml.etree.ElementTree as ET
from contextlib import redirect_stderr, redirect_stdout

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, event, example, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

import esiac_sym as es  # noqa: E402
from esiac_sym.library.urdf import load_urdf  # noqa: E402
from esiac_sym.verify.campaigns import engines  # noqa: E402
from esiac_sym.verify.campaigns.sample import CampaignRunner  # noqa: E402
from esiac_sym.workflow.campaigns import _Factory, _fingerprint  # noqa: E402
from pinocchio_reference import PRISMATIC, _check_against_pinocchio  # noqa: E402  (tests/pinocchio_reference.py)

_HEALTH = [HealthCheck.too_slow, HealthCheck.function_scoped_fixture, HealthCheck.data_too_large]
LONG = os.environ.get("ESIAC_FUZZ", "ci") == "long"
ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def budget(n: int):
    if LONG:
        return settings(max_examples=10 * n, deadline=None, suppress_health_check=_HEALTH)
    return settings(max_examples=n, deadline=None, database=None, derandomize=True, suppress_health_check=_HEALTH)


# ------------------------------------------------------------------------------------------------ URDF mutations
# the Pinocchio tests' 3-joint chain, its fixed mount with the zero axis xacro writes
ARM = PRISMATIC.replace('rpy="0.3 -0.2 0.5"/></joint>', 'rpy="0.3 -0.2 0.5"/><axis xyz="0 0 0"/></joint>')
assert ARM != PRISMATIC
with open(os.path.join(ROOT, "examples", "urdf", "two_link_arm.urdf"), encoding="utf-8") as _fh:
    ROBOTS = {"rpr": ARM, "two_link": _fh.read()}

NUMBERS = ["nan", "inf", "-inf", "1e308", "-1e308", "1e7", "-1", "0", "-0.0", "abc", "", "1 2", "4.9e-324", "0.5"]
TRIPLES = ["nan 0 0", "inf 0 0", "1e308 0 0", "0 0", "1 2 3 4", "a b c", "", "0 0 0", "0 0 1e-320", "1e-300 0 0",
           "0 1 0", "2e6 0 0"]
TYPES = ["revolute", "continuous", "prismatic", "fixed", "floating", "planar", "hinge", ""]


def _mutate(root: ET.Element, kind: int, a: int, b: int, value: int) -> str:
    """Apply mutation ``kind`` to the ``a``-th link or joint (``b``: a second choice, ``value``: which value)."""
    links, joints = root.findall("link"), root.findall("joint")
    link, joint = links[a % len(links)], joints[a % len(joints)]
    num, triple = NUMBERS[value % len(NUMBERS)], TRIPLES[value % len(TRIPLES)]
    inertial = link.find("inertial")
    if kind == 0 and inertial is not None and inertial.find("mass") is not None:
        inertial.find("mass").set("value", num)
        return f"mass of {link.get('name')} = {num!r}"
    if kind == 1 and inertial is not None and inertial.find("inertia") is not None:
        key = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")[b % 6]
        inertial.find("inertia").set(key, num)
        return f"{key} of {link.get('name')} = {num!r}"
    if kind == 2 and inertial is not None and inertial.find("inertia") is not None:
        rng = np.random.default_rng(value)  # a tensor with random principal moments (some not a rigid body's)
        q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
        J = q @ np.diag(rng.uniform(-0.02, 0.1, 3)) @ q.T
        for key, (i, j) in zip(("ixx", "ixy", "ixz", "iyy", "iyz", "izz"),
                               ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))):
            inertial.find("inertia").set(key, repr(float(J[i, j])))
        return f"random inertia of {link.get('name')}"
    if kind == 3 and inertial is not None:
        link.remove(inertial)
        return f"no inertial on {link.get('name')}"
    if kind == 4:
        el = joint.find("origin") if b % 2 == 0 or inertial is None else inertial.find("origin")
        if el is None:
            el = ET.SubElement(joint, "origin")
        el.set("xyz" if b % 3 else "rpy", triple)
        return f"origin = {triple!r}"
    if kind == 5:
        ax = joint.find("axis")
        if ax is None:
            ax = ET.SubElement(joint, "axis")
        ax.set("xyz", triple)
        return f"axis of {joint.get('name')} = {triple!r}"
    if kind == 6:
        lim = joint.find("limit")
        if lim is None:
            lim = ET.SubElement(joint, "limit")
        key = ("lower", "upper", "velocity", "effort")[b % 4]
        lim.set(key, num)
        return f"{key} of {joint.get('name')} = {num!r}"
    if kind == 7:
        lim = joint.find("limit")
        if lim is not None:
            joint.remove(lim)
        return f"no limit on {joint.get('name')}"
    if kind == 8:
        joint.set("type", TYPES[value % len(TYPES)])
        return f"type of {joint.get('name')} = {joint.get('type')!r}"
    if kind == 9:  # tree: a child or parent elsewhere (a missing link, the root, another joint's child)
        other = links[b % len(links)].get("name")
        target = ["nowhere", links[0].get("name"), other][value % 3]
        joint.find("child" if b % 2 else "parent").set("link", target)
        return f"{'child' if b % 2 else 'parent'} of {joint.get('name')} = {target!r}"
    if kind == 10:
        root.append(copy.deepcopy(links[b % len(links)]) if value % 2 else ET.Element("link", {"name": "orphan"}))
        return "a duplicate or orphan link"
    if kind == 11:
        root.remove(link)
        return f"link {link.get('name')} removed"
    if kind == 12:  # size: the chain continued to N joints (N above the budget is refused up front)
        n = [2, 12, 65, 500][value % 4]
        last = [ln.get("name") for ln in links][-1]
        for i in range(n):
            ET.SubElement(root, "link", {"name": f"x{i}"}).append(copy.deepcopy(
                links[-1].find("inertial") if links[-1].find("inertial") is not None else ET.Element("inertial")))
            j = ET.SubElement(root, "joint", {"name": f"xj{i}", "type": "revolute"})
            ET.SubElement(j, "parent", {"link": last if i == 0 else f"x{i - 1}"})
            ET.SubElement(j, "child", {"link": f"x{i}"})
            ET.SubElement(j, "origin", {"xyz": "0 0 0.1"})
            ET.SubElement(j, "axis", {"xyz": ["0 0 1", "0 1 0"][i % 2]})
            ET.SubElement(j, "limit", {"lower": "-1", "upper": "1", "effort": "5", "velocity": "2"})
        return f"{n} more joints"
    return "no change"


MUTATION = st.tuples(st.integers(0, 12), st.integers(0, 20), st.integers(0, 20), st.integers(0, 50))


@pytest.mark.slow
@budget(60)
@given(robot=st.sampled_from(sorted(ROBOTS)), mutations=st.lists(MUTATION, min_size=1, max_size=3))
@example(robot="rpr", mutations=[(0, 3, 0, 6)])  # a negative mass
@example(robot="two_link", mutations=[(5, 0, 0, 7)])  # a zero axis on a movable joint
@example(robot="rpr", mutations=[(5, 0, 0, 7)])  # a zero axis on the fixed mount: loads
@example(robot="two_link", mutations=[(12, 0, 0, 3)])  # 500 joints more
def test_mutated_robots_load_right_or_are_refused_in_one_line(tmp_path_factory, robot, mutations):
    root = ET.fromstring(ROBOTS[robot])
    what = [_mutate(root, *m) for m in mutations]
    path = str(tmp_path_factory.mktemp("urdf") / "mutated.urdf")
    ET.ElementTree(root).write(path)
    try:
        loaded = load_urdf(path)
    except es.ModelError as exc:
        text = str(exc)
        assert text.startswith(path + ": ") and "\n" not in text, (what, text)
        event("refused")  # --hypothesis-show-statistics counts them
        return
    event("loaded")
    if len(loaded.joints) <= 16:  # agrees with a second engine (bigger chains: the unmutated part is tested)
        for j in root.findall("joint"):  # urdfdom (Pinocchio's parser) wants complete limits on movable joints
            for lim in j.findall("limit"):  # (from_urdf defaults what is missing); limits are not in the dynamics
                j.remove(lim)
            ET.SubElement(j, "limit", {"lower": "-3", "upper": "3", "effort": "1", "velocity": "1"})
        ET.ElementTree(root).write(path)
        err = _check_against_pinocchio(loaded, path, seed=len(what), n_states=10, floor=1e-6)  # N m, kg m^2
        assert max(err.values()) < 1e-8, (what, err)


# ------------------------------------------------------------------------------------------ campaign declarations
PENDULUM = '''import casadi as ca
import esiac_sym as es

x = ca.SX.sym("x", 2)
t = ca.SX.sym("t")
system = es.System(name="fz", x=x, f=ca.vertcat(x[1], -9.8 * ca.sin(x[0])), g=ca.vertcat(0, 1), h=x[0],
                   domain=([-1.5, -5], [1.5, 5]), state_names=["theta", "omega"], input_names=["torque"],
                   output_names=["theta"])
design = es.Design(reference=es.Reference.symbolic(t, ca.sin(t)), gains=es.PoleGains([[-2, -2]]),
                   uncertainty=es.Case1(), mes=es.DiscreteMESGen(alpha=[0.05], kappa=[0.05], omega=[9.9], t_f=4.0),
                   linearization=es.LinearizationOptions(random_points=60, grid_points=64, max_corners=16),
                   scenarios=[es.Scenario("s", delta=[2.0], iterations=2)],
                   campaigns=[es.Campaign("s", samples=4, chunk_size=1, vary={"delta": es.Uniform(1.5, 2.5),
                                                                              "dx0": es.Normal(0.0, 0.01)})])
'''


@pytest.fixture(scope="module")
def pendulum(tmp_path_factory):
    folder = tmp_path_factory.mktemp("pendulum")
    path = folder / "fz.py"
    path.write_text(PENDULUM, encoding="utf-8")
    mf = es.load_model_file(str(path))
    return str(path), mf, es.design(mf.system, mf.design)


WEIRD = [math.nan, math.inf, -math.inf, -1.0, 0.0, 1e308, 1e-300, True, "x", None, [1.0, 2.0], [], {}]
BAD = {"samples": [0, -2, 10 ** 13, 2.5, True, "4"], "seed": [-1, 1.5, None, "0"], "chunk_size": [0, -3, 1.5, "2"],
       "threshold": [0.0, -1.0, math.nan, math.inf, "a"], "scenario": ["nope", "", None, 3]}
GOOD = {"samples": [None, 1, 3], "seed": [0, 7, 2 ** 70], "chunk_size": [None, 1, 2], "threshold": [None, 0.1, 5.0],
        "scenario": ["s"]}
KEYS = ["delta", "dx0", "x0", "noise.J", "noise.x", "noise.y"]
ODD_KEYS = ["plant.m", "delta.a", "gravity", "", "delta[0]", "x0.theta"]


@st.composite
def distributions(draw):
    """A distribution with parameters that make sense (mostly) or are odd (NaN, inf, reversed bounds, types)."""
    a = draw(st.floats(-3, 3))
    w = draw(st.floats(1e-3, 2)) if draw(st.integers(0, 5)) else draw(st.sampled_from([0.0, -1.0, math.nan, math.inf]))
    if draw(st.integers(0, 7)) == 0:
        a = draw(st.sampled_from(WEIRD))
    kind = draw(st.integers(0, 5))
    make = [lambda: es.Uniform(a, a + w if isinstance(a, float) else w),
            lambda: es.Normal(a, w),
            lambda: es.TruncatedNormal(a, abs(w), a - 1 if isinstance(a, float) else -1, a + w if isinstance(a, float)
                                       else 1),
            lambda: es.Choice([a, w]),
            lambda: es.Grid([a, w][: draw(st.integers(0, 2))]),
            lambda: a][kind]
    return make()


@budget(80)
@given(bad=st.sampled_from([None, None, "samples", "seed", "chunk_size", "threshold", "scenario", "vary"]),
       data=st.data())
def test_campaign_declarations_are_refused_in_one_line_or_run(pendulum, bad, data):
    _, _, res = pendulum
    kw = {k: data.draw(st.sampled_from(BAD[k] if k == bad else GOOD[k]), label=k) for k in GOOD}
    keys = st.sampled_from(KEYS + (ODD_KEYS if bad == "vary" else []))
    try:
        vary = data.draw(st.dictionaries(keys, distributions(), max_size=3), label="vary")
        camp = es.Campaign(vary=vary, **kw)
        n = camp.sample_count()
        runner = CampaignRunner(res, camp)
    except es.DesignError as exc:
        assert "\n" not in str(exc), str(exc)
        event("refused: " + str(exc).split(":")[1][:30] if ":" in str(exc) else "refused")
        return
    except TypeError as exc:  # a dataclass's own signature (a wrong type where Python itself refuses it)
        pytest.fail(f"TypeError escaped: {exc}")
    assert n >= 1
    if n > 10 ** 6:  # the command line refuses it up front (the budget); the runner runs any index
        with pytest.raises(es.DesignError, match="samples fit"):
            from esiac_sym.verify.campaigns.budget import check_budget

            check_budget("fz.py", n, 2, len(camp.vary), ".")
    event("ran")
    record = runner.run(min(n - 1, 3)).record
    assert isinstance(record["passed"], bool) and record["index"] == min(n - 1, 3)
    json.dumps(record, default=list)  # storable


# ----------------------------------------------------------------------------------------------- command-line flags
#: (flag, values: mostly sensible, some not)
OPTIONS = [("--samples", ["2", "3", "1", "0", "-1", "x", "1000000000000"]),
           ("--sample", ["0", "1", "2", "3", "4", "99", "-1"]),
           ("--workers", ["1", "2", "0", "x"]),
           ("--chunk-size", ["1", "2", "0", "100000"]),
           ("--dask", ["local:1", "local:0", "local:x", "tcp://127.0.0.1:9"]),
           ("--resume", [None]), ("--iterations", ["1", "0", "x"]), ("--no-sil", [None]), ("--bogus", [None])]


@st.composite
def flag_lists(draw):
    """A run (--campaign mostly, or --verify), then up to three more flags with their values."""
    base = draw(st.sampled_from([[("--campaign", None)]] * 3 + [[("--campaign", "s")], [("--campaign", "nope")],
                                                               [("--verify", None), ("--no-sil", None)], []]))
    extra = draw(st.lists(st.sampled_from(range(len(OPTIONS))), max_size=3, unique=True))
    return base + [(OPTIONS[i][0], draw(st.sampled_from(OPTIONS[i][1]))) for i in extra]


@budget(40)
@given(flags=flag_lists())
@example(flags=[("--campaign", None), ("--sample", "99")])
@example(flags=[("--campaign", None), ("--samples", "1000000000000")])
def test_flags_end_in_a_documented_exit_and_leave_nothing_behind(pendulum, tmp_path_factory, monkeypatch, flags):
    from esiac_cli.main import main

    monkeypatch.setattr(engines, "CONNECT_TIMEOUT", 1)
    path, _, _ = pendulum
    work = tmp_path_factory.mktemp("flags")
    args = [path]
    for flag, value in flags:
        args += [flag] + ([] if value is None else [value])
    if any(f == "--campaign" for f, _ in flags):
        args += ["--campaign-out", str(work / "camp")]
    else:
        args += ["--out", str(work / "gen"), "--reports", str(work / "rep")]
    err = io.StringIO()
    with redirect_stderr(err), redirect_stdout(io.StringIO()):
        try:
            code = main(args)
        except SystemExit as exc:  # argparse's usage errors
            code = exc.code
    text = err.getvalue()
    lines = [ln for ln in text.splitlines() if ln.strip()]
    event(f"exit {code}")
    assert code in (0, 1, 2), (args, code, text)
    assert "Traceback" not in text and "internal error" not in text, (args, text)
    if code == 1:
        assert len(lines) == 1 and lines[0].startswith("esiac-design: error: "), (args, text)
    if code == 2:
        assert lines and lines[-1].startswith("esiac-design: error: "), (args, text)
    left = [os.path.join(r, d) for r, ds, _ in os.walk(work) for d in ds]
    assert not [d for d in left if d.endswith((".partial", ".tmp")) or ".tmp-" in d], (args, left)
    if code != 0:
        assert not os.path.exists(work / "camp"), (args, os.listdir(work))


# ------------------------------------------------------------------------------------------------------ engine faults
N, CS = 8, 2


def _run(res, camp, path, folder, resume=False, workers=1, engine="local", on_chunk=None):
    key = _fingerprint(path, camp, N, CS)
    factory = _Factory(path, camp.name, key)
    engines.runner_for(factory, built=CampaignRunner(res, camp))
    store = engines.CampaignStore(folder, {"fingerprint": key, "chunk_size": CS}, resume)
    return json.dumps(engines.run_chunks(factory, store, engines.Chunking(N, CS), engine=engine, workers=workers,
                                         progress=False, on_chunk=on_chunk), default=list)


@pytest.fixture(scope="module")
def faultless(pendulum, tmp_path_factory):
    path, mf, res = pendulum
    return _run(res, mf.design.campaigns[0], path, str(tmp_path_factory.mktemp("ref") / "w"))


def _children():
    out = []
    for task in os.listdir(f"/proc/{os.getpid()}/task"):
        try:
            with open(f"/proc/{os.getpid()}/task/{task}/children") as fh:
                out += [int(c) for c in fh.read().split()]
        except OSError:
            pass
    return out


@pytest.mark.slow
@budget(24)
@given(fault=st.sampled_from(["kill", "sigint", "disk", "cluster"]), at=st.integers(0, N // CS - 1),
       workers=st.sampled_from([1, 2]), victim=st.integers(0, 1), delay=st.sampled_from([0.0, 0.001, 0.005, 0.02]))
def test_engine_faults_end_in_one_line_and_the_next_run_finishes_bit_for_bit(pendulum, faultless, tmp_path_factory,
                                                                             monkeypatch, fault, at, workers, victim,
                                                                             delay):
    """A worker is killed from a timer ``delay`` s after chunk ``at`` is stored (mid-chunk, while idle, or while the
    pool shuts down: the moment the long mode found a hang at); Ctrl-C and a full disk at chunk ``at``."""
    path, mf, res = pendulum
    camp = mf.design.campaigns[0]
    folder = str(tmp_path_factory.mktemp("fault") / "w")
    engine, seen, timers = "local", [], []

    def kill():
        kids = sorted(_children())
        if kids:
            try:
                os.kill(kids[victim % len(kids)], signal.SIGKILL)
            except ProcessLookupError:  # it exited between the listing and the kill
                pass

    def on_chunk(c):
        seen.append(c)
        if len(seen) - 1 != at:
            return
        if fault == "kill" and workers > 1:
            timers.append(threading.Timer(delay, kill))
            timers[-1].start()
        elif fault == "sigint":
            raise KeyboardInterrupt

    if fault == "disk":
        real_add = engines.CampaignStore.add

        def add(self, chunk, records):
            if len(self.done) == at:
                raise engines.CampaignEngineError(f"{self.path}: cannot store chunk {chunk} "
                                                  f"({os.strerror(errno.ENOSPC)})")
            return real_add(self, chunk, records)

        monkeypatch.setattr(engines.CampaignStore, "add", add)
    if fault == "cluster":
        import distributed

        def never(*a, **k):
            raise RuntimeError("Nanny failed to start.")

        monkeypatch.setattr(distributed, "LocalCluster", never)
        engine = "dask-local"
    try:
        try:
            got = _run(res, camp, path, folder, workers=workers, engine=engine, on_chunk=on_chunk)
        finally:
            for t in timers:  # a timer that fires after the run must not kill the next run's workers
                t.cancel()
                t.join()
        assert fault == "kill" or (fault == "sigint" and at >= N // CS), fault  # absorbed: a retried chunk
        assert got == faultless
        return
    except (engines.CampaignEngineError, engines.CampaignInterrupted) as exc:
        text = str(exc)
        assert "\n" not in text and fault in ("disk", "cluster", "sigint"), (fault, text)
    monkeypatch.undo()
    kept = os.path.isdir(folder)
    assert kept == ("--resume" in text), (text, kept)
    assert _run(res, camp, path, folder, resume=kept) == faultless
