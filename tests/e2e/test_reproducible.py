"""Committed files are the same on every machine: last-bit perturbations change nothing written.

LAPACK, BLAS and libm give different last bits on different CPUs, BLAS builds
and thread counts. These tests perturb the *inputs* of every such computation
of the design by one ulp (as another machine's rounding would, :mod:`lastbit`)
and check that every written file stays byte-identical; that numbers are
written to the digits their computation fixes (:func:`round_to`, the estimator
analysis' eigenvectors and minimizers); then that the freshness check
(:func:`esiac_sym.artifacts.compare_files`) tells a rounding flip from a real
change. The whole main job of every committed example (design, verification,
estimator analysis, MuJoCo runs, campaigns) under the same perturbation, against
the committed files byte for byte: ``tests/e2e/test_readme.py``.
"""

from __future__ import annotations

import dataclasses
import json
import os
from fractions import Fraction

import casadi as ca
import numpy as np
import pytest

import esiac_sym as es
import lastbit
from esiac_sym.artifacts import compare_files, compare_numbers, compare_texts
from esiac_sym.numbers import round_sig, round_to, roundoff
from esiac_sym.workflow.stages import output_files
from esiac_sym.synthesis import lie, lyapunov
from esiac_sym.synthesis.lyapunov import error_matrices, exact_lyapunov_block

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


@pytest.fixture
def perturbed(monkeypatch):
    """Every LAPACK and BLAS call (SVD, solve, eigvalsh, det, roots, lyap, lqr, ...) sees inputs one ulp off."""
    lastbit.perturb(monkeypatch, integrators=False)


def _files(path):
    mf = es.load_model_file(path)
    return output_files(es.design(mf.system, mf.design), os.path.basename(path))


def _lqr_model():
    x = ca.SX.sym("x", 3)
    system = es.System(name="lqr3", x=x, f=ca.vertcat(x[1], x[2] + 0.3 * ca.sin(x[0]), -x[2]),
                       g=ca.vertcat(0, 0, 1 + 0.2 * ca.cos(x[0])), h=x[0], domain=([-1, -2, -2], [1, 2, 2]))
    return system, es.Design(gains=es.LQRGains(Q=[[1.0, 2.0, 3.0]], R=0.7))


@pytest.mark.parametrize("name", ["manipulator_time_varying", "manipulator_state_dependent"])
def test_examples_write_the_same_bytes_when_lapack_rounds_differently(name, request):
    path = os.path.join(ROOT, "examples", f"{name}.py")
    ref = _files(path)
    request.getfixturevalue("perturbed")  # from here on
    new = _files(path)
    assert sorted(new) == sorted(ref)
    for k in ref:
        assert new[k] == ref[k], f"{k} changed when LAPACK's inputs moved by one ulp"


def test_lqr_design_writes_the_same_bytes_when_lapack_rounds_differently(request):
    system, spec = _lqr_model()
    ref = output_files(es.design(system, spec), "lqr3.py")
    raw = es.design(system, spec).gains.K[0]
    assert all(v == float(f"{v:.11e}") for v in raw)  # 12 significant digits, the rounding in force
    request.getfixturevalue("perturbed")
    new = output_files(es.design(system, spec), "lqr3.py")
    for k in ref:
        assert new[k] == ref[k], f"{k} changed when LAPACK's inputs moved by one ulp"


def test_the_perturbation_is_real():
    """Without the rounding, a one-ulp input change does move LAPACK's results (so the test above can fail)."""
    system, spec = _lqr_model()
    res = es.design(system, spec)
    At, _ = error_matrices((3,), res.gains.K)
    P1 = lyapunov.control_lyap(At.T, np.eye(3))
    P2 = lyapunov.control_lyap(np.nextafter(At.T, np.inf), np.eye(3))
    assert not np.array_equal(P1, P2)
    s1 = np.linalg.svd(np.array([[1.0, 0.3], [0.2, 0.7]]), compute_uv=False)
    s2 = np.linalg.svd(np.nextafter(np.array([[1.0, 0.3], [0.2, 0.7]]), np.inf), compute_uv=False)
    assert not np.array_equal(s1, s2) and np.array_equal(round_sig(s1.tolist()), round_sig(s2.tolist()))


def test_exact_lyapunov_matches_hand_derivation_and_control_lyap():
    # K = (1, 1): At = [[0, 1], [-1, -1]]; At' P + P At = -I by hand: P = [[3/2, 1/2], [1/2, 1]]
    P = exact_lyapunov_block(np.array([[0.0, 1.0], [-1.0, -1.0]]))
    assert P == [[Fraction(3, 2), Fraction(1, 2)], [Fraction(1, 2), Fraction(1)]]
    rng = np.random.default_rng(4)
    for r in (1, 3, 5, 8):
        roots = -rng.uniform(0.5, 3.0, r)
        K = np.poly(roots)[1:][::-1]
        A = np.eye(r, k=1)
        A[-1, :] = -K
        exact = np.array([[float(v) for v in row] for row in exact_lyapunov_block(A)])
        lap = lyapunov.control_lyap(A.T, np.eye(r))
        assert np.allclose(exact, lap, rtol=1e-9, atol=1e-12)
        # exact means: the residual in rational arithmetic is below the rounding of P to double
        Af = [[Fraction(v) for v in row] for row in A]
        Pf = [[Fraction(v) for v in row] for row in exact]
        res = max(abs(sum(Af[k][i] * Pf[k][j] + Pf[i][k] * Af[k][j] for k in range(r)) + (i == j))
                  for i in range(r) for j in range(r))
        assert float(res) <= 8 * r * np.finfo(float).eps * max(1.0, np.abs(exact).max() * np.abs(A).max())


def test_worst_condition_point_is_the_first_of_tied_samples():
    v = np.array([3.0, 1.0 + 1e-15, 1.0, 2.0, 1.0])
    assert lie.first_near_min(v) == 1
    assert lie.first_near_min(v[::-1]) == 0


# ------------------------------------------------------------------------------------- freshness check
@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    d = tmp_path_factory.mktemp("gen")
    path = os.path.join(ROOT, "examples", "manipulator_time_varying.py")
    files = _files(path)
    for k, v in files.items():
        (d / k).write_text(v, encoding="utf-8")
    return str(d), files


def _with(files, name, old, new):
    assert old in files[name], (name, old)
    return {**files, name: files[name].replace(old, new, 1)}


def test_freshness_check_accepts_rounding_flips(folder):
    d, files = folder
    assert compare_files(files, d) == []
    rec = json.loads(files["design.json"])
    v = rec["linearization"]["checks"]["decoupling_min_singular_value"]
    flipped = float(f"{v * (1 + 1.2e-6):.5e}")  # the neighbour at 6 significant digits
    assert flipped != v and compare_numbers(v, flipped) == []
    rec["linearization"]["checks"]["decoupling_min_singular_value"] = flipped
    assert compare_files({**files, "design.json": json.dumps(rec, indent=2, sort_keys=True) + "\n"}, d) == []
    assert compare_texts("P = 1.5;", "P = 1.4999999999999996;") == []


@pytest.mark.parametrize("change", ["diagnostic", "literal_in_c", "P_entry", "manifest_string", "c_token", "file"])
def test_freshness_check_reports_real_changes(folder, change):
    d, files = folder
    name = "manipulator_time_varying"
    if change == "diagnostic":
        rec = json.loads(files["design.json"])
        rec["linearization"]["checks"]["decoupling_min_singular_value"] *= 1.001
        new = {**files, "design.json": json.dumps(rec, indent=2, sort_keys=True) + "\n"}
    elif change == "literal_in_c":  # omega_1 = 9.9 of the MES, moved at the 10th digit
        new = _with(files, f"{name}.c", "9.9000000000000004e+00", "9.9000000010000004e+00")
    elif change == "P_entry":
        rec = json.loads(files["design.json"])
        rec["lyapunov"]["P"][0][0] *= 1 + 1e-7
        new = {**files, "design.json": json.dumps(rec, indent=2, sort_keys=True) + "\n"}
    elif change == "manifest_string":
        new = _with(files, "manifest.json", '"controller"', '"controllerX"')
    elif change == "c_token":
        new = _with(files, f"{name}.c", "return 0;", "return 1;")
    else:
        new = {k: v for k, v in files.items() if k != "README.md"}
    assert compare_files(new, d), f"a real change ({change}) was taken for rounding"


# ------------------------------------------------------------------------------------------- reports
@pytest.mark.slow
def test_report_is_the_same_when_the_simulation_moves_by_one_ulp(tmp_path):
    x = ca.SX.sym("x", 2)
    system = es.System(name="pend", x=x, f=ca.vertcat(x[1], -9.8 * ca.sin(x[0])), g=ca.vertcat(0, 1), h=x[0],
                       domain=([-1.5, -5], [1.5, 5]))
    t = ca.SX.sym("t")
    x0 = (0.1, 0.2)
    spec = es.Design(reference=es.Reference.symbolic(t, ca.sin(t)), gains=es.PoleGains([[-2, -2]]),
                     mes=es.DiscreteMESGen(alpha=[0.05], kappa=[0.05], omega=[9.9], t_f=4.0),
                     scenarios=[es.Scenario("s", delta=[2.0], x0=x0, iterations=4)])
    res = es.design(system, spec)
    nudged = tuple(float(np.nextafter(v, np.inf)) for v in x0)
    a = es.verify_design(res, out_dir=str(tmp_path / "a"), sil=None, probes=False)
    b = es.verify_design(res, out_dir=str(tmp_path / "b"), sil=None, probes=False,
                         scenarios=[es.Scenario("s", delta=[2.0], x0=nudged, iterations=4)])
    ja = json.loads((tmp_path / "a" / "report.json").read_text())
    jb = json.loads((tmp_path / "b" / "report.json").read_text())
    assert nudged != x0
    # the perturbation reaches the simulation: the raw measured values move in their last bits
    assert not np.array_equal(a.scenarios[0].metrics.J, b.scenarios[0].metrics.J)
    for f in ("report.md",):
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes(), f"{f} moved with one ulp of x0"
    per_a, per_b = ja["scenarios"][0]["per_iteration"], jb["scenarios"][0]["per_iteration"]
    assert per_a == per_b, "report.json's measured series moved with one ulp of x0"


# ------------------------------------------------------------------------- digits the computation fixes
def test_round_to_writes_a_number_to_its_absolute_accuracy():
    # by hand: the place value is the power of ten at or below the accuracy
    assert round_to(0.654812345, 6.5e-7) == 0.654812 and round_to(1.23456, 6.5e-3) == 1.235  # 6 digits at most
    assert round_to(0.654812345, 1e-6) == 0.654812
    assert round_to(-1e-14, 1e-6) == 0.0 and str(round_to(-1e-14, 1e-6)) == "0.0"  # no "-0.0"
    assert round_to([9.557e-06, -5.198e-11], 5e-7) == [9.6e-06, 0.0]
    assert round_to(123456.789, 40) == 123460.0 and round_to(123456.789, 1e-3) == 123457.0  # 6 digits at most
    assert round_to(12.3456789, 1e-9) == 12.3457  # never more than 6 significant digits
    assert round_to({"a": [0.30000000004]}, 1e-4) == {"a": [0.3]}
    assert round_to(float("inf"), 1e-3) == float("inf") and round_to(None, 1e-3) is None


def test_roundoff_writes_round_off_as_its_decade():
    assert roundoff(3e-13) == "< 1e-12"
    assert roundoff(1.9e-12, ceiling=1e-9) == "< 1e-11" == roundoff(1.8e-12, ceiling=1e-9)
    assert roundoff(7.4e-10, ceiling=1e-9) == "< 1e-09"
    assert roundoff(3.7e-8, ceiling=1e-9) == 3.7e-8  # above the ceiling: 2 digits
    assert roundoff(1.9e-12) == 1.9e-12  # without a ceiling, as before


def test_eigenvectors_are_written_to_the_accuracy_their_gap_allows():
    from esiac_sym.tuning.identifiability import _written_vectors

    rng = np.random.default_rng(3)
    Q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    vals = np.array([1.0, 1.0, 3.0])  # a double eigenvalue: only its subspace is fixed
    H = Q @ np.diag(vals) @ Q.T
    ev, V = np.linalg.eigh(H)
    ev2, V2 = np.linalg.eigh(np.nextafter(H, np.inf))
    # a last-bit change moves the vectors of the close pair completely (so the written form must not show them)
    assert np.max(np.abs(np.abs(V[:, :2]) - np.abs(V2[:, :2]))) > 1e-3
    w, w2 = _written_vectors(ev, V, 1e-6), _written_vectors(ev2, V2, 1e-6)
    assert w[0] is None and w[1] is None and w == w2  # only their subspace is fixed
    q = Q[:, 2] * np.sign(Q[np.argmax(np.abs(Q[:, 2])), 2])  # the separated one, largest entry positive
    assert np.allclose(w[2], q, atol=1e-4) and max(abs(x) for x in w[2]) == max(w[2])


def test_estimator_analysis_writes_the_same_record_when_its_inputs_move_by_one_ulp(monkeypatch):
    """The Case 1 arm's cost Hessian has two equal eigenvalues: its eigenvectors are pure rounding."""
    from esiac_sym.tuning.identifiability import analyse_estimator
    from esiac_sym.verify.closed_loop import scenario_design

    mf = es.load_model_file(os.path.join(ROOT, "examples", "manipulator_time_varying.py"))
    res = es.design(mf.system, mf.design)
    sc = dataclasses.replace(mf.design.scenarios[0], iterations=4)
    d = scenario_design(res, sc)
    a = analyse_estimator(d, sc)
    with monkeypatch.context() as mp:
        lastbit.perturb(mp)
        b = analyse_estimator(d, sc)
    assert json.dumps(a.to_dict(), sort_keys=True) == json.dumps(b.to_dict(), sort_keys=True)
    pa, pb = a.first, b.first
    assert pa.eigenvalues[1] - pa.eigenvalues[0] < 1e-9 * pa.eigenvalues[1]  # degenerate: equal curvatures
    assert not np.allclose(np.abs(pa.eigenvectors), np.abs(pb.eigenvectors), atol=1e-3)  # the raw ones moved
    assert a.to_dict()["points"][0]["hessian_eigenvectors"] == [None, None]
