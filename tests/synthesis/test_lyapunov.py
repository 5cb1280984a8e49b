"""At, Bt (eqs. tildA, tildB) and P solving eq. lyap, against independent solutions."""

import numpy as np
import pytest
import scipy.linalg

import esiac_sym as es


def test_paper_gains_closed_form():
    g = es.design_gains((2, 2), es.ExplicitGains([[1, 1], [1, 1]]))
    c = es.lyapunov_certificate((2, 2), g)
    # by hand: A = [[0, 1], [-1, -1]], A' P + P A = -I gives P = [[1.5, 0.5], [0.5, 1]]
    block = np.array([[1.5, 0.5], [0.5, 1.0]])
    np.testing.assert_allclose(c.P, scipy.linalg.block_diag(block, block), atol=1e-12)
    np.testing.assert_allclose(c.eigenvalues, sorted([(2.5 - np.sqrt(1.25)) / 2] * 2 + [(2.5 + np.sqrt(1.25)) / 2] * 2))
    assert c.residual < 1e-12


@pytest.mark.parametrize("rd, spec", [
    ((3, 1, 2), es.PoleGains([[-1, -2, -3], [-0.5], [-1 + 2j, -1 - 2j]])),
    ((4,), es.LQRGains()),
    ((1, 1), es.ExplicitGains([[3], [0.2]])),
])
def test_certificate_against_scipy(rd, spec):
    g = es.design_gains(rd, spec)
    c = es.lyapunov_certificate(rd, g)
    n = sum(rd)
    P_ref = scipy.linalg.solve_continuous_lyapunov(c.At.T, -np.eye(n))
    np.testing.assert_allclose(c.P, P_ref, rtol=1e-9, atol=1e-11)
    np.testing.assert_allclose(c.At.T @ c.P + c.P @ c.At, -np.eye(n), atol=1e-10)
    assert min(c.eigenvalues) > 0
    # tildA block structure and tildB selection of the last row of each block
    row = 0
    for i, r in enumerate(rd):
        blk = c.At[row:row + r, row:row + r]
        np.testing.assert_array_equal(blk[:-1, 1:], np.eye(r - 1))
        np.testing.assert_allclose(blk[-1], -np.array(g.K[i]))
        expected_B = np.zeros((r, len(rd)))
        expected_B[-1, i] = 1.0
        np.testing.assert_array_equal(c.Bt[row:row + r], expected_B)
        row += r
    assert np.count_nonzero(c.At) == np.count_nonzero(scipy.linalg.block_diag(*[
        c.At[sum(rd[:i]):sum(rd[:i + 1]), sum(rd[:i]):sum(rd[:i + 1])] for i in range(len(rd))]))


@pytest.mark.slow
def test_control_lyap_without_package_import_equals_control_lyap():
    """The light loader runs python-control's own mateqn.lyap: same P as `import control; control.lyap`."""
    import subprocess
    import sys

    code = ("import sys, numpy as np\n"
            "from esiac_sym.synthesis.lyapunov import control_lyap\n"
            "A = np.array([[0., 1, 0], [0, 0, 1], [-6, -11, -6]])\n"
            "P = control_lyap(A.T, np.eye(3))\n"
            "assert 'control' not in sys.modules, 'control/__init__ was imported'\n"
            "import control\n"
            "Q = control.lyap(A.T, np.eye(3))\n"
            "assert np.array_equal(P, Q), (P, Q)\n"
            "print('ok')\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr
