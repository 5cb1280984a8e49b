"""The compile cache of the closed loops (esiac_sym.codegen.compile_cache): keyed by the generated source, safe to share."""

from __future__ import annotations

import os
import shutil

import casadi as ca
import numpy as np
import pytest

from esiac_sym.codegen import compile_cache as jit

CC = shutil.which("gcc") or shutil.which("cc") or shutil.which("clang")
pytestmark = pytest.mark.skipif(CC is None and not os.environ.get("CI"), reason="no C compiler")


def _fn(k: float) -> ca.Function:
    x = ca.SX.sym("x", 2)
    return ca.Function("esiac_test_fn", [x], [ca.vertcat(ca.sin(x[0]) * k, x[1] ** 2)], ["x"], ["y"])


def test_second_build_is_a_cache_hit_and_agrees_with_casadi(tmp_path, monkeypatch):
    monkeypatch.setenv(jit.CACHE_ENV, str(tmp_path / "cache"))
    f = _fn(3.0)
    c1, hit1, lib1 = jit.compile_function(f, CC)
    c2, hit2, lib2 = jit.compile_function(_fn(3.0), CC)  # another object, the same source
    assert (hit1, hit2) == (False, True) and lib1 == lib2 and os.path.dirname(lib1) == str(tmp_path / "cache")
    x = np.array([0.3, -1.2])
    assert np.array_equal(np.array(c1(x)), np.array(f(x))) and np.array_equal(np.array(c2(x)), np.array(f(x)))
    c3, hit3, lib3 = jit.compile_function(_fn(4.0), CC)  # another source: another library
    assert not hit3 and lib3 != lib1 and float(c3(x)[0]) == pytest.approx(4.0 * np.sin(0.3), rel=1e-15)
    assert sorted(p for p in os.listdir(tmp_path / "cache") if not p.startswith(".")) == \
        sorted([os.path.basename(lib1), os.path.basename(lib3)])  # nothing half-written left


def test_unwritable_cache_falls_back_to_a_private_folder(tmp_path, monkeypatch):
    blocker = tmp_path / "not_a_folder"
    blocker.write_text("x")
    monkeypatch.setenv(jit.CACHE_ENV, str(blocker / "cache"))
    monkeypatch.setattr(jit, "_FALLBACK", {})
    c, hit, lib = jit.compile_function(_fn(2.0), CC)
    assert c is not None and not hit and not lib.startswith(str(blocker))
    assert float(c(np.array([0.5, 0.0]))[0]) == pytest.approx(2.0 * np.sin(0.5), rel=1e-15)


def test_a_compiler_failure_is_reported_not_raised(tmp_path, monkeypatch):
    monkeypatch.setenv(jit.CACHE_ENV, str(tmp_path / "cache"))
    c, hit, why = jit.compile_function(_fn(5.0), "false")
    assert c is None and not hit and "false failed" in why
    assert [p for p in os.listdir(tmp_path / "cache")] == []  # no library, no leftover source
