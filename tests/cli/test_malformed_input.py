"""The catalogue of malformed inputs, each through the real `esiac-design` in a subprocess.

Every case checks: the exit code (1 model/design error, 2 usage), exactly one line on
stderr naming the file, the quantity and the reason (by pattern), no traceback, and a
previous output folder left byte-identical.
"""

import os
import re
import signal
import subprocess
import sys
import time

import pytest

BIN = os.path.join(os.path.dirname(sys.executable), "esiac-design")
CMD = [BIN] if os.path.exists(BIN) else [sys.executable, "-m", "esiac_cli.main"]

HEAD = "import casadi as ca\nimport esiac_sym as es\nx = ca.SX.sym('x', 2)\n"
OK_F, OK_G, OK_H, OK_D = "ca.vertcat(x[1], -x[0])", "ca.vertcat(0, 1)", "x[0]", "([-1, -1], [1, 1])"


def sysdef(f=OK_F, g=OK_G, h=OK_H, domain=OK_D, name="'m'", extra=""):
    return HEAD + f"system = es.System(name={name}, x=x, f={f}, g={g}, h={h}, domain={domain}{extra})\n"


def with_design(design, **kw):
    return sysdef(**kw) + f"design = es.Design({design})\n"


def with_scenarios(*scenarios):
    """A design that verifies; ``scenarios`` are es.Scenario(...) argument lists after the name ('s1', 's2', ...)."""
    scen = ", ".join(f"es.Scenario('s{i + 1}', iterations=1{', ' + sc if sc else ''})" for i, sc in enumerate(scenarios))
    return sysdef() + ("t = ca.SX.sym('t')\n"
                       "design = es.Design(reference=es.Reference.symbolic(t, ca.sin(t)), "
                       "mes=es.DiscreteMESGen(alpha=[.01], kappa=[.01], omega=[9.9], t_f=1), "
                       f"scenarios=[{scen}])\n")


MES2 = "uncertainty=es.Case1(), "
# (id, model source or special, extra args, exit code, pattern after 'FILE[:LINE]: ')
CASES = [
    # the file
    ("missing", None, [], 2, r"model file does not exist"),
    ("directory", "DIR", [], 2, r"is a directory, not a model file"),
    ("not_python", b"\x7fELF\x02\x01\x01\x00\x00\x00binary", [], 1, r"not a valid Python model file"),
    ("syntax", "system = es.System(\n", [], 1, r"not a valid Python model file: '\(' was never closed"),
    ("raises", HEAD + "import math\nmath.sqrt(-1)\n", [], 1, r"model file raised ValueError: math domain error"),
    ("no_system", HEAD + "sys = 1\n", [], 1, r"defines no module-level 'system'"),
    ("system_type", HEAD + "system = {'f': 1}\n", [], 1, r"'system' must be an esiac_sym.System, got dict"),
    ("design_type", sysdef() + "design = 3\n", [], 1, r"'design' must be an esiac_sym.Design, got int"),
    # shapes
    ("f_shape", sysdef(f="ca.vertcat(x[1], x[0], 1)"), [], 1, r"f must be n x 1 = 2 x 1 .*got 3 x 1"),
    ("g_rows", sysdef(g="ca.vertcat(0, 1, 2)"), [], 1, r"g must have n = 2 rows"),
    ("h_row", sysdef(h="ca.horzcat(x[0], x[1])"), [], 1, r"h must be a column"),
    ("p_lt_m", sysdef(h="x"), [], 1, r"g has p = 1 columns but h has m = 2 rows; the method needs p >= m"),
    ("h_empty", sysdef(h="ca.SX(0, 1)"), [], 1, r"h is empty"),
    # symbols
    ("h_stray", sysdef(h="x[0] + ca.SX.sym('offset')"), [], 1, r"h uses symbol\(s\) offset that are not elements"),
    ("f_stray", sysdef(f="ca.vertcat(x[1], -ca.SX.sym('k') * x[0])"), [], 1, r"f uses symbol\(s\) k"),
    ("mx", sysdef(h="ca.MX.sym('y')"), [], 1, r"h is a casadi.MX expression; esiac_sym needs SX"),
    ("nan", sysdef(f="ca.vertcat(x[1], float('nan') * x[0])"), [], 1, r"f contains a non-finite constant \(nan\)"),
    ("inf", sysdef(g="ca.vertcat(0, 1 + float('inf') * x[0])"), [], 1, r"g contains a non-finite constant \(inf\)"),
    # domain
    ("domain_len", sysdef(domain="([-1], [1])"), [], 1, r"domain lower bound has 1 entries but the state has n = 2"),
    ("domain_order", sysdef(domain="([-1, 2], [1, 1])"), [], 1, r"domain of state 2: lower 2.0 is not below upper"),
    ("domain_inf", sysdef(domain="([-1, -1], [1, float('inf')])"), [], 1, r"domain upper bound of state 2 is not finite"),
    # mathematics
    ("rel_degree", sysdef(g="ca.vertcat(0, x[1])"), [], 1,
     r"output y1: relative degree not well defined on the domain: L_g L_f h vanishes at x="),
    ("singular_A", sysdef(h="x", g="ca.vertcat(ca.horzcat(1, 1), ca.horzcat(1, 1))"), [], 1,
     r"decoupling matrix A has rank < m = 2"),
    ("internal", sysdef(f="ca.vertcat(0, -x[1] + x[0])", g="ca.vertcat(1, 0)"), [], 1,
     r"internal dynamics of dimension 1"),
    ("gains_not_hurwitz", with_design("gains=es.ExplicitGains([[2, -1]])"), [], 1,
     r"output y1: gains K = \[2.0, -1.0\] give a non-Hurwitz error polynomial"),
    ("poles_rhp", with_design("gains=es.PoleGains([[-1, 0.5]])"), [], 1,
     r"output y1: pole 0.5.* is not in the open left half plane"),
    ("poles_repeated", with_design("gains=es.PoleGains([[-1, -1]], method='place')"), [], 1,
     r"output y1: control.place cannot place a pole more often than rank B = 1"),
    ("gains_count", with_design("gains=es.ExplicitGains([[1, 1, 1]])"), [], 1, r"output y1: needs r = 2 gains"),
    ("delta_hat_fit", with_design(MES2 + "mes=es.DiscreteMESGen(alpha=[.01], kappa=[.01], omega=[9.9], t_f=4)",
                                  h="x", g="ca.SX.eye(2)"), [], 1, r"MES omega has 1 entries but delta_hat has 2"),
    ("mes_same_w", with_design("uncertainty=es.Case1(), mes=es.DiscreteMES(a=[.1, .1], omega=[7, 7], t_f=4)",
                               h="x", g="ca.SX.eye(2)"), [], 1, r"MES frequencies omega_1 = omega_2 = 7"),
    ("mes_sum", with_design("uncertainty=es.Case1(), mes=es.ContinuousMES(a=[.1, .1], omega=[3, 6])",
                            h="x", g="ca.SX.eye(2)"), [], 1, r"omega_1 \+ omega_1 = omega_2"),
    ("mes_amplitude", with_design("mes=es.DiscreteMES(a=[-0.1], omega=[7.4], t_f=4)"), [], 1,
     r"MES a_1 = -0.1 must be positive"),
    ("mes_tf", with_design("mes=es.DiscreteMES(a=[0.1], omega=[7.4], t_f=0)"), [], 1,
     r"MES t_f \(cycle time\) must be a positive number"),
    ("mes_size", with_design("mes=es.DiscreteMES(a=[0.1, 0.2], omega=[7.4, 7.5], t_f=4)"), [], 1,
     r"MES omega has 2 entries but delta_hat has 1"),
    ("structure", with_design("uncertainty=es.StateDependent(L=x, structure='tridiagonal')"), [], 1,
     r"state_dependent: structure must be one of diagonal, full, scalar"),
    ("case3_Q", with_design("uncertainty=es.Case3(Q=ca.vertcat(x[0], x[1]), C1=1)"), [], 1,
     r"Case 3 Q must be m x 1 = 1 x 1, got 2 x 1"),
    ("cost_semidefinite", with_design("cost=es.QuadraticCost(weights=(1.0, 0.0))"), [], 1,
     r"cost F\(z\) is not positive at z"),
    # names
    ("name_ident", sysdef(name="'2-link'"), [], 1, r"model name '2-link' is not a valid C identifier"),
    ("name_keyword", sysdef(name="'while'"), [], 1, r"model name 'while' is a C keyword"),
    ("name_clash", sysdef(name="'m2'"), ["--out", "generated/m"], 1,
     r"generated/m: output folder holds the output of model 'm', not 'm2'; refusing to replace it"),
    # output (as root os.access allows everything: /proc refuses to create the temporary folder)
    ("out_not_writable", sysdef(), ["--out", "/proc/esiac_out"], 1, r"^/proc: output folder is not writable"),
    ("out_is_file", sysdef(), ["--out", "generated/m/design.json"], 1,
     r"generated/m/design.json: exists and is not a folder; will not replace it"),
    ("out_parent_file", sysdef(), ["--out", "generated/m/design.json/out"], 1,
     r"generated/m/design.json: is a file where a folder of the output path should be"),
    # verification: every scenario is checked against the design before anything is written
    ("verify_none", with_scenarios(), ["--verify"], 1,
     r"m: the design declares no scenarios"),
    ("verify_x0_size", with_scenarios("delta=(0.5,), x0=(1.0, 0.0, 0.0)"), ["--verify"], 1,
     r"scenario s1: x0 has 3 entries but the state has n = 2"),
    ("verify_delta_shape", with_scenarios("delta=(0.5, 0.1)"), ["--verify"], 1,
     r"scenario s1: delta must have 1 entries, got 2 x 1"),
    ("verify_delta_missing", with_scenarios(""), ["--verify"], 1,
     r"scenario s1: delta \(the true parameters, 1 entries like delta_hat\) is required"),
    ("verify_delta_state", with_scenarios("delta=lambda t: x[0] * t"), ["--verify"], 1,
     r"scenario s1: delta\(t\) uses x_0, but may depend on the time t .*only"),
    ("verify_delta_raises", with_scenarios("delta=lambda t: 1 / 0"), ["--verify"], 1,
     r"scenario s1: delta\(t\) raised ZeroDivisionError"),
    ("verify_delta_b_size", with_scenarios("delta=(0.5,), delta_b=lambda x, t: x"), ["--verify"], 1,
     r"scenario s1: delta_b\(x, t\) must have 1 entries, got 2 x 1"),
    ("verify_delta_f_symbol", with_scenarios("delta=(0.5,), delta_f=lambda x, t: ca.vertcat(0, ca.SX.sym('k'))"),
     ["--verify"], 1, r"scenario s1: delta_f\(x, t\) uses k, but may depend on the state x and the time t only"),
    ("verify_variant_field", with_scenarios("delta=(0.5,), variant={'gainz': 1}"), ["--verify"], 1,
     r"scenario s1: variant names a field Design does not have"),
    ("verify_variant_design", with_scenarios("delta=(0.5,), variant={'gains': es.ExplicitGains([[2, -1]])}"),
     ["--verify"], 1, r"scenario s1: variant: output y1: gains K = \[2.0, -1.0\] give a non-Hurwitz"),
    ("verify_second_scenario", with_scenarios("delta=(0.5,)", "delta=(0.5,), x0=(1.0,)"), ["--verify"], 1,
     r"scenario s2: x0 has 1 entries but the state has n = 2"),
    ("verify_duplicate", with_scenarios("delta=(0.5,)", "delta=(0.5,)").replace("'s2'", "'s1'"), ["--verify"], 1,
     r"m: scenario names must be unique"),
    # usage
    ("bad_option", sysdef(), ["--frobnicate"], 2, None),
]

# URDF robots (issue 27): every defect names the file, the link or joint, the element and the reason before any
# symbolic work. A case's source is (model source, {file name: text}) written beside model.py.
ARM = open(os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))), "examples",
                        "urdf", "two_link_arm.urdf")).read()
URDF_MODEL = "import esiac_sym as es\nsystem = es.library.from_urdf('arm.urdf', gravity=(0, -9.8, 0), name='m')\n"


def urdf(text):
    return URDF_MODEL, {"arm.urdf": text}


def chain(joints):
    body = ('<inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>'
            '</inertial>')
    parts = ['<robot name="c"><link name="l0"/>']
    for i in range(1, joints + 1):
        parts.append(f'<joint name="j{i}" type="revolute"><parent link="l{i - 1}"/><child link="l{i}"/>'
                     f'<origin xyz="0.1 0 0"/><axis xyz="0 0 1"/>'
                     f'<limit lower="-1" upper="1" velocity="1" effort="1"/></joint><link name="l{i}">{body}</link>')
    return "".join(parts) + "</robot>"


MJ_MODEL = (URDF_MODEL + "import casadi as ca\nt = ca.SX.sym('t')\n"
            "design = es.Design(reference=es.Reference.symbolic(t, ca.vertcat(ca.sin(t), ca.sin(t))), "
            "scenarios=[es.Scenario('s1', iterations=1, delta=(0.5, 0.5), plant=es.MuJoCoPlant('bad.xml'))])\n")
L2 = 'ixx="0.005" ixy="0" ixz="0" iyy="0.4166666666666667" iyz="0" izz="0.4166666666666667"'
CASES += [
    ("urdf_negative_mass", urdf(ARM.replace('<mass value="5"/>', '<mass value="-5"/>')), [], 1,
     r"arm.urdf: link 'link2': <inertial> <mass> value=-5 kg is negative"),
    ("urdf_massless_with_inertia", urdf(ARM.replace('<mass value="5"/>', '<mass value="0"/>')), [], 1,
     r"arm.urdf: link 'link2': <inertial> has mass 0 but an inertia"),
    ("urdf_inertia_not_psd", urdf(ARM.replace(L2, L2.replace('ixy="0"', 'ixy="0.3"'))), [], 1,
     r"arm.urdf: link 'link2': <inertial> <inertia> .* is not positive semidefinite: principal moment -0.15"),
    ("urdf_triangle", urdf(ARM.replace(L2, 'ixx="0.0001" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.4166666666666667"')),
     [], 1, r"arm.urdf: link 'link2': <inertial> <inertia> .* breaks the triangle inequality"),
    ("urdf_nan_origin", urdf(ARM.replace('<origin xyz="1 0 0"', '<origin xyz="nan 0 0"')), [], 1,
     r"arm.urdf: joint 'q2': <origin> xyz='nan' is not finite"),
    ("urdf_huge_mass", urdf(ARM.replace('<mass value="5"/>', '<mass value="1e308"/>')), [], 1,
     r"arm.urdf: link 'link2': <inertial> <mass> value='1e308': \|value\| above 1e\+06 kg is not a robot's"),
    ("urdf_negative_effort", urdf(ARM.replace('effort="1000"/>\n  </joint>\n  <link name="link2">',
                                              'effort="-1"/>\n  </joint>\n  <link name="link2">')), [], 1,
     r"arm.urdf: joint 'q2': <limit> effort='-1' is negative"),
    ("urdf_500_joints", urdf(chain(500)), [], 1,
     r"arm.urdf: 500 joints selected; from_urdf designs at most 64"),
    # a true plant is validated with the scenarios, before generated/ is rewritten
    ("mujoco_plant_bad_mjcf", (MJ_MODEL, {"arm.urdf": ARM, "bad.xml": "<mujoco><worldbody>"}), ["--verify"], 1,
     r"scenario s1: MuJoCoPlant bad.xml: not a readable XML file"),
    # campaigns that cannot fit and samples outside a campaign: tests/verify/test_campaign_faults.py
]


def _prepare(tmp_path, source):
    model = tmp_path / "model.py"
    if isinstance(source, tuple):
        source, files = source
        for name, text in files.items():
            (tmp_path / name).write_text(text)
    if source == "DIR":
        model.mkdir()
    elif isinstance(source, bytes):
        model.write_bytes(source)
    elif source is not None:
        model.write_text(source)
    return model


def _snapshot(folder):
    return {p: open(os.path.join(folder, p), "rb").read() for p in sorted(os.listdir(folder))}


def _leftovers(parent):
    return sorted(e for e in os.listdir(parent) if e.startswith("."))


@pytest.mark.slow
@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_malformed(tmp_path, case):
    _id, source, extra, code, pattern = case
    model = _prepare(tmp_path, source)
    out = tmp_path / "generated" / "m"
    out.mkdir(parents=True)
    (out / "design.json").write_text('{"model": "m", "previous": true}\n')
    before = _snapshot(out)
    r = subprocess.run(CMD + [str(model)] + extra, capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert r.returncode == code, (r.returncode, r.stderr)
    assert _snapshot(out) == before
    assert _leftovers(out.parent) == [] and not (tmp_path / "reports").exists()
    lines = r.stderr.strip().splitlines()
    assert "Traceback" not in r.stderr
    if code == 2 and pattern is None:  # argparse usage error: usage line + error line
        assert lines[-1].startswith("esiac-design: error:")
        return
    assert len(lines) == 1, r.stderr
    m = re.match(r"^esiac-design: error: (?P<file>[^:]+)(?::\d+)?: (?P<rest>.+)$", lines[0])
    assert m and m.group("file") == str(model), lines[0]
    assert re.search(pattern, m.group("rest")), lines[0]


def test_catalogue_size():
    assert len(CASES) >= 30


@pytest.mark.slow
def test_sigint_while_writing_keeps_previous_output(tmp_path):
    """Interrupt runs at a range of moments: the folder is always the old or the new output, whole."""
    model = _prepare(tmp_path, sysdef())
    out = tmp_path / "generated" / "m"
    assert subprocess.run(CMD + [str(model)], cwd=tmp_path, capture_output=True).returncode == 0
    good = _snapshot(out)
    for delay in (0.2, 0.5, 0.8, 1.1, 1.4, 1.7, 2.0):
        p = subprocess.Popen(CMD + [str(model)], cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        time.sleep(delay)
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=60)
        err = err.decode(errors="replace")
        # a SIGINT that lands while the interpreter itself starts (a loaded machine: the delay runs out before
        # `site` is imported) is Python's fatal error and abort, before any of the tool's code runs
        early = p.returncode == -signal.SIGABRT and "Fatal Python error" in err and "init" in err
        assert p.returncode in (0, 1, 130, -signal.SIGINT) or early, (delay, p.returncode, err[-400:])
        assert _snapshot(out).keys() == good.keys()
        assert sorted(e for e in os.listdir(out.parent) if e.startswith(".")) == []


def test_interrupt_between_the_two_renames_keeps_the_previous_output(tmp_path, monkeypatch):
    """SIGINT after the old folder is moved aside and before the new one is moved in: the old one comes back."""
    from esiac_sym import artifacts

    out = tmp_path / "generated" / "m"
    out.mkdir(parents=True)
    (out / "design.json").write_text('{"model": "m", "previous": true}\n')
    before = _snapshot(out)
    real_rename, calls = os.rename, []

    def rename(src, dst):
        calls.append((src, dst))
        if len(calls) == 2:  # the new folder's rename: interrupted
            raise KeyboardInterrupt
        real_rename(src, dst)

    monkeypatch.setattr(artifacts.os, "rename", rename)
    with pytest.raises(KeyboardInterrupt):
        artifacts.write_folder(str(out), {"design.json": '{"files": ["design.json", "m.c"], "model": "m"}\n',
                                          "m.c": "int m;\n"}, model="m")
    monkeypatch.undo()
    assert len(calls) == 3 and calls[2] == (calls[0][1], str(out))  # moved back
    assert _snapshot(out) == before
    assert sorted(os.listdir(out.parent)) == ["m"]  # no temporary folder left


# -- a well-formed model that crashed: |L| of eq. case2 is not differentiable where L = 0 -----------------------

VANISHING_L = """import casadi as ca
import esiac_sym as es
x = ca.SX.sym('x', 4)
system = es.System(name='dd', x=x, f=ca.vertcat(x[1], 0, x[3], 0),
                   g=ca.vertcat(ca.horzcat(0, 0), ca.horzcat(1, 0), ca.horzcat(0, 0), ca.horzcat(0, 1)),
                   h=ca.vertcat(x[0], x[2]), domain=([-2, -2, -2, -2], [2, 2, 2, 2]))
t = ca.SX.sym('t')
design = es.Design(reference=es.Reference.symbolic(t, ca.vertcat(ca.sin(t), ca.cos(t))),
                   gains=es.ExplicitGains([[1, 2], [1, 2]]), uncertainty=es.StateDependent(L=ca.vertcat(x[0], x[2])),
                   switching=es.BoundaryLayer(0.1), mes=es.DiscreteMES(a=[0.05, 0.04], omega=[7.4, 7.5], t_f=2.0),
                   scenarios=[es.Scenario('s', delta=(0.5, -0.5), x0=(0.1, 0.0, 0.2, 0.0), iterations=2, sil=True)])
"""


def test_spectral_radius_where_the_jacobian_is_not_defined(tmp_path):
    """At L = 0 d|L|/dx is 0/0 (NaN); rho is taken next to such states and agrees with finite differences."""
    import numpy as np

    import esiac_sym as es
    from esiac_sym.synthesis.lie import LinearizationOptions, sample_domain
    from esiac_sym.verify.closed_loop import build_closed_loop, spectral_radius

    path = tmp_path / "dd.py"
    path.write_text(VANISHING_L)
    mf = es.load_model_file(str(path))
    res = es.design(mf.system, mf.design)
    cl = build_closed_loop(res, res.spec.scenarios[0])
    dh = np.array([0.3, -0.2])
    lo, up = (np.asarray(b, float) for b in res.system.domain)
    pts = sample_domain(lo, up, LinearizationOptions(random_points=256, grid_points=81, max_corners=16, seed=7))
    X = np.hstack([np.array(cl.x0)[:, None], pts])
    taus = np.linspace(0.0, cl.t_f, 5)[np.arange(X.shape[1]) % 5]
    undefined = [j for j in range(X.shape[1]) if not np.all(np.isfinite(np.array(cl.jac(X[:, j], taus[j], dh, 0))))]
    assert undefined  # the premise: some sampled state has L = 0 (the centre of the domain)
    rho = spectral_radius(res, cl, dh)
    fd, h = 0.0, 1e-6  # central differences of the right-hand side: finite at L = 0 too
    for j in range(X.shape[1]):
        J = np.column_stack([(np.array(cl.rhs(X[:, j] + e, taus[j], dh, 0)) - np.array(cl.rhs(X[:, j] - e, taus[j], dh, 0)))
                             .ravel() / (2 * h) for e in h * np.eye(4)])
        fd = max(fd, float(np.max(np.abs(np.linalg.eigvals(J)))))
    assert np.isfinite(rho) and abs(rho - fd) <= 1e-6 * fd


@pytest.mark.slow
def test_software_in_the_loop_with_a_vanishing_L(tmp_path):
    import shutil

    if not any(shutil.which(c) for c in ("gcc", "cc", "clang")):
        pytest.skip("no C compiler")
    (tmp_path / "dd.py").write_text(VANISHING_L)
    r = subprocess.run(CMD + ["dd.py", "--verify"], capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "internal error" not in r.stderr and "verification of dd: PASSED" in r.stdout
    assert "< 1e-12" in r.stdout  # the SIL deviation column: the compiled loop ran
