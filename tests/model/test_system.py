"""System validation and model-file loading: every malformed field is a ModelError naming it."""

import re

import casadi as ca
import numpy as np
import pytest

import esiac_sym as es


def _ok(**over):
    x = ca.SX.sym("x", 2)
    kw = dict(name="plant", x=x, f=ca.vertcat(x[1], -x[0]), g=ca.vertcat(0, 1), h=x[0],
              domain=([-1, -1], [1, 1]))
    kw.update({k: (v(x) if callable(v) else v) for k, v in over.items()})
    return es.System(**kw)


def test_valid_system_and_defaults():
    s = _ok()
    assert (s.n, s.m, s.p) == (2, 1, 1)
    assert s.state_names == ("x1", "x2") and s.output_names == ("y1",) and s.input_names == ("u1",)
    assert s.domain == ((-1.0, -1.0), (1.0, 1.0))


@pytest.mark.parametrize("over, msg", [
    (dict(f=lambda x: ca.vertcat(x[1], -x[0], 0)), r"f must be n x 1 = 2 x 1"),
    (dict(g=lambda x: ca.vertcat(0, 1, 2)), r"g must have n = 2 rows"),
    (dict(h=lambda x: ca.horzcat(x[0], x[1])), r"h must be a column"),
    (dict(h=lambda x: ca.vertcat(x[0], x[1])), r"g has p = 1 columns but h has m = 2 rows"),
    (dict(h=lambda x: ca.SX(0, 1)), r"h is empty"),
    (dict(h=lambda x: x[0] + ca.SX.sym("k")), r"h uses symbol\(s\) k that are not elements of the state x"),
    (dict(f=lambda x: ca.vertcat(x[1] * ca.SX.sym("mass"), 0)), r"f uses symbol\(s\) mass"),
    (dict(f=lambda x: ca.vertcat(x[1] + float("nan"), 0)), r"f contains a non-finite constant"),
    (dict(g=lambda x: ca.vertcat(0, float("inf") * x[0])), r"g contains a non-finite constant"),
    (dict(h=lambda x: ca.MX.sym("m")), r"h is a casadi.MX expression"),
    (dict(x=ca.MX.sym("x", 2)), r"x is a casadi.MX symbol"),
    (dict(domain=([-1], [1])), r"domain lower bound has 1 entries but the state has n = 2"),
    (dict(domain=([-1, 1], [1, 1])), r"domain of state 2: lower 1.0 is not below upper 1.0"),
    (dict(domain=([-1, -np.inf], [1, 1])), r"domain lower bound of state 2 is not finite"),
    (dict(domain=([-1, -1], [1, np.nan])), r"domain upper bound of state 2 is not finite"),
    (dict(domain=[-1, 1, 3]), r"domain must be a pair"),
    (dict(name="2link"), r"model name '2link' is not a valid C identifier"),
    (dict(name="my-arm"), r"not a valid C identifier"),
    (dict(name="static"), r"model name 'static' is a C keyword"),
    (dict(name="_arm"), r"starts with '_'"),
    (dict(state_names=["a"]), r"state_names has 1 entries but there are 2"),
    (dict(output_names=["y", "z"]), r"output_names has 2 entries but there are 1"),
])
def test_malformed_system(over, msg):
    with pytest.raises(es.ModelError, match=msg):
        _ok(**over)


def test_model_error_is_a_value_error():
    assert issubclass(es.ModelError, ValueError) and issubclass(es.LinearizationError, ValueError)
    assert issubclass(es.ModelError, es.EsiacError)


@pytest.mark.parametrize("content, msg", [
    ("x = (", r"bad.py:1: not a valid Python model file"),
    ("raise RuntimeError('boom')", r"bad.py:1: model file raised RuntimeError: boom"),
    ("y = 3", r"defines no module-level 'system'"),
    ("system = 3", r"'system' must be an esiac_sym.System, got int"),
    ("\x00\x01binary", r"not a valid Python model file"),
])
def test_bad_model_files(tmp_path, content, msg):
    p = tmp_path / "bad.py"
    p.write_text(content)
    with pytest.raises(es.ModelError, match=msg):
        es.load_model(str(p))


def test_missing_and_directory(tmp_path):
    with pytest.raises(es.ModelError, match="does not exist"):
        es.load_model(str(tmp_path / "nope.py"))
    with pytest.raises(es.ModelError, match="is a directory"):
        es.load_model(str(tmp_path))


def test_load_examples(example_files):
    for path in example_files.values():
        mf = es.load_model_file(path)
        assert isinstance(mf.system, es.System) and isinstance(mf.design, es.Design)
        assert es.load_model(path).name == mf.system.name


def test_lists_of_expressions_are_accepted():
    x = ca.SX.sym("x", 2)
    s = es.System(name="lists", x=x, f=[x[1], -x[0]], g=[[0], [1]], h=x[0], domain=([-1, -1], [1, 1]))
    assert s.f.shape == (2, 1) and s.g.shape == (2, 1)


@pytest.mark.parametrize("kw, match", [
    ({"state_units": ["rad"]}, "state_units has 1 entries but there are 2"),
    ({"input_units": "N m"}, "input_units must be a list of 1 strings"),
    ({"output_units": ["rad */"]}, "output_units must hold one-line strings"),
    ({"time_unit": "s\nx"}, "time_unit must be a one-line string"),
    ({"input_limits": ([1.0], [1.0])}, "input_limits of input 1: lower 1.0 is not below upper 1.0"),
    ({"input_limits": ([1.0, 2.0], [3.0, 4.0])}, "input_limits lower has 2 entries but there are p = 1"),
    ({"input_limits": ([float("nan")], [1.0])}, "input_limits lower holds NaN"),
    ({"input_limits": 5.0}, "input_limits must be a pair"),
])
def test_units_and_limits_are_checked(kw, match):
    x = ca.SX.sym("x", 2)
    with pytest.raises(es.ModelError, match=re.escape(match)):
        es.System(name="u", x=x, f=ca.vertcat(x[1], 0), g=ca.vertcat(0, 1), h=x[0], domain=([-1, -1], [1, 1]), **kw)


def test_units_and_limits_reach_the_record():
    x = ca.SX.sym("x", 2)
    s = es.System(name="u", x=x, f=ca.vertcat(x[1], 0), g=ca.vertcat(0, 1), h=x[0], domain=([-1, -1], [1, 1]),
                  state_units=["m", "m/s"], input_units=["N"], time_unit="ms", input_limits=([-np.inf], [5.0]))
    d = s.to_dict()
    assert d["state_units"] == ["m", "m/s"] and d["input_units"] == ["N"] and d["output_units"] == [""]
    assert d["time_unit"] == "ms" and d["input_limits"] == {"lower": ["-inf"], "upper": [5.0]}
    assert es.System(name="v", x=x, f=ca.vertcat(x[1], 0), g=ca.vertcat(0, 1), h=x[0],
                     domain=([-1, -1], [1, 1])).to_dict()["time_unit"] == "s"
