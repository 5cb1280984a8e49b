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
    # usage
    ("bad_option", sysdef(), ["--frobnicate"], 2, None),
]


def _prepare(tmp_path, source):
    model = tmp_path / "model.py"
    if source == "DIR":
        model.mkdir()
    elif isinstance(source, bytes):
        model.write_bytes(source)
    elif source is not None:
        model.write_text(source)
    return model


def _snapshot(folder):
    return {p: open(os.path.join(folder, p), "rb").read() for p in sorted(os.listdir(folder))}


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
        p.communicate(timeout=60)
        assert p.returncode in (0, 1, 130, -signal.SIGINT)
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
        artifacts.write_folder(str(out), {"design.json": '{"model": "m"}\n', "m.c": "int m;\n"}, model="m")
    monkeypatch.undo()
    assert len(calls) == 3 and calls[2] == (calls[0][1], str(out))  # moved back
    assert _snapshot(out) == before
    assert sorted(os.listdir(out.parent)) == ["m"]  # no temporary folder left
