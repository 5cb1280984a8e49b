"""Gains: explicit, pole placement (acker/place), LQR; every polynomial Hurwitz."""

import numpy as np
import pytest
import scipy.linalg

import esiac_sym as es
from esiac_sym.synthesis.gains import chain_matrices, hurwitz_roots


def _routh_hurwitz(coeffs):
    """Independent Hurwitz test: all first-column entries of the Routh array positive."""
    c = list(map(float, coeffs))
    n = len(c) - 1
    rows = [c[0::2], c[1::2]]
    width = len(rows[0])
    rows = [r + [0.0] * (width - len(r)) for r in rows]
    for _ in range(n - 1):
        a, b = rows[-2], rows[-1]
        if b[0] == 0:
            return False
        new = [(b[0] * a[k + 1] - a[0] * b[k + 1]) / b[0] for k in range(width - 1)] + [0.0]
        rows.append(new)
    return all(r[0] > 0 for r in rows[: n + 1])


def test_explicit_paper_gains():
    g = es.design_gains((2, 2), es.ExplicitGains([[1, 1], [1, 1]]))
    assert g.K == ((1.0, 1.0), (1.0, 1.0))
    for roots in g.roots:
        np.testing.assert_allclose(sorted(np.array(roots).imag), [-np.sqrt(3) / 2, np.sqrt(3) / 2])
        np.testing.assert_allclose(np.array(roots).real, [-0.5, -0.5])


@pytest.mark.parametrize("K", [[1, -1], [-1, 1], [0, 1], [5, 1, 1]])
def test_explicit_non_hurwitz_is_an_error(K):
    rd = (len(K),)
    assert not _routh_hurwitz([1.0] + list(map(float, K[::-1])))
    with pytest.raises(es.DesignError, match=r"output y1: gains K = .* non-Hurwitz error polynomial"):
        es.design_gains(rd, es.ExplicitGains([K]))


def test_explicit_wrong_length():
    with pytest.raises(es.DesignError, match=r"output y2: needs r = 2 gains"):
        es.design_gains((2, 2), es.ExplicitGains([[1, 1], [1]]))
    with pytest.raises(es.DesignError, match=r"has 1 entries but there are m = 2"):
        es.design_gains((2, 2), es.ExplicitGains([[1, 1]]))


@pytest.mark.parametrize("poles", [[-1, -2, -3], [-1, -1, -1], [-2, -1 + 1j, -1 - 1j], [-0.5, -0.5, -4]])
def test_pole_placement_matches_characteristic_polynomial(poles):
    g = es.design_gains((3,), es.PoleGains([poles]))
    # independent: the coefficients of prod (s - p_k) are [1, K_3, K_2, K_1]
    expected = np.real(np.poly(poles))[1:][::-1]
    np.testing.assert_allclose(g.K[0], expected, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(np.sort_complex(np.array(g.roots[0])), np.sort_complex(np.array(poles, complex)),
                               atol=1e-5)
    assert _routh_hurwitz([1.0] + list(g.K[0][::-1]))


def test_place_refuses_repeated_poles_acker_accepts():
    with pytest.raises(es.DesignError, match=r"control.place cannot place a pole more often"):
        es.design_gains((2,), es.PoleGains([[-2, -2]], method="place"))
    g = es.design_gains((2,), es.PoleGains([[-2, -2]], method="acker"))
    np.testing.assert_allclose(g.K[0], [4.0, 4.0])
    g = es.design_gains((2,), es.PoleGains([[-2, -3]], method="place"))
    np.testing.assert_allclose(g.K[0], [6.0, 5.0])


@pytest.mark.parametrize("poles, msg", [
    ([[1, -2]], "not in the open left half plane"),
    ([[0, -2]], "not in the open left half plane"),
    ([[-1 + 1j, -2]], "conjugate pairs"),
    ([[-1, -2, -3]], "needs r = 2 poles"),
])
def test_bad_poles(poles, msg):
    with pytest.raises(es.DesignError, match=msg):
        es.design_gains((2,), es.PoleGains(poles))


def test_lqr_matches_riccati():
    Q = np.diag([2.0, 1.0, 0.5])
    g = es.design_gains((3, 1), es.LQRGains(Q=[Q, None], R=[0.5, 2.0]))
    for K, r, Qi, R in ((g.K[0], 3, Q, 0.5), (g.K[1], 1, np.eye(1), 2.0)):
        A0, B0 = chain_matrices(r)
        X = scipy.linalg.solve_continuous_are(A0, B0, Qi, np.array([[R]]))
        np.testing.assert_allclose(K, (B0.T @ X / R).ravel(), rtol=1e-8)
        assert np.all(np.real(hurwitz_roots(K)) < 0)


def test_default_is_lqr():
    g = es.design_gains((2,))
    assert g.method == "lqr"
    np.testing.assert_allclose(g.K[0], [1.0, np.sqrt(3.0)], rtol=1e-10)  # chain of 2, Q = I, R = 1


def test_lqr_bad_weights():
    """Refused where the spec is made; a Q of the wrong size for r_i waits for the design."""
    with pytest.raises(es.DesignError, match="LQRGains R must be a positive number"):
        es.LQRGains(R=0.0)
    with pytest.raises(es.DesignError, match=r"LQRGains R\[1\] must be a positive number"):
        es.LQRGains(R=[1.0, -2.0])
    with pytest.raises(es.DesignError, match="symmetric positive semidefinite"):
        es.LQRGains(Q=[[[1, 0], [0, -1]]])
    with pytest.raises(es.DesignError, match="symmetric positive semidefinite"):
        es.LQRGains(Q=[[1.0, -0.5]])
    with pytest.raises(es.DesignError, match="LQR Q must be 2 x 2"):
        es.design_gains((2,), es.LQRGains(Q=[[1.0, 1.0, 1.0]]))
