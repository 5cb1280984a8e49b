"""Design stage, step 2b: the error dynamics ``z' = At z + Bt delta`` and the Lyapunov certificate.

``At`` is eq. ``tildA`` (block diagonal companion matrices), ``Bt`` eq.
``tildB``, and ``P`` solves eq. ``lyap``, ``At' P + P At = -I``, through
``control.lyap`` (which solves ``A X + X A' + Q = 0``, so it is called with
``A = At'``). The certificate keeps ``P``, its eigenvalues and the residual.

Reproducible bit for bit: LAPACK's ``P`` differs in its last bits between CPUs
and BLAS builds (``1.4999999999999996`` on one, ``1.5`` on another), and ``P``
is a literal of the generated C. ``At`` is block diagonal (one companion block
per output) and ``Q = I``, so ``P`` is block diagonal too; each block is solved
again in exact rational arithmetic (:func:`exact_lyapunov_block`, the entries of
``At`` are binary fractions) and rounded once to the nearest double. The
residual ``max |At' P + P At + I|`` of that ``P`` is computed exactly as well.
That residual certifies ``P`` on its own; ``control.lyap`` (python-control)
solves only blocks above :data:`EXACT_MAX_BLOCK` rows (a relative degree
above 12), its ``P`` rounded to 12 significant digits, so a design imports
SciPy's linear algebra only then. The tests check that the exact solution and
``control.lyap``'s agree to ``1e-9`` relative.

``import control`` costs over a second (its ``__init__`` imports matplotlib
and scipy.signal) for one call of ``control.lyap``. :func:`control_lyap`
therefore loads python-control's own ``control/mateqn.py`` (which needs only
``control/exception.py``) under a private package name, without running the
package ``__init__``: the same code, in a fraction of the time. When that is
not possible (another layout of python-control) it falls back to
``import control``; a test checks both give the same ``P``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from fractions import Fraction
from typing import List, Sequence, Tuple

import importlib
import importlib.util
import os
import sys
import types

import numpy as np

from ..numbers import round_sig
from ..errors import DesignError
from .gains import Gains

__all__ = ["Certificate", "error_matrices", "lyapunov_certificate", "control_lyap", "exact_lyapunov_block",
           "RESIDUAL_TOL", "EXACT_MAX_BLOCK"]

#: Largest accepted ``max |At' P + P At + I|``.
RESIDUAL_TOL = 1e-10
#: Largest block (relative degree) solved in exact rational arithmetic.
EXACT_MAX_BLOCK = 12
#: How P was found (the design record's ``lyapunov.method``).
METHOD_EXACT = "exact rational solution of each block, residual computed exactly"
METHOD_LAPACK = ("exact rational solution of each block up to 12 rows, control.lyap (rounded to 12 digits) above; "
                 "residual computed exactly")


@dataclass(frozen=True)
class Certificate:
    """``V(z) = z' P z`` with ``At' P + P At = -I`` (eq. ``lyap``).

    Made by :func:`lyapunov_certificate`.

    Parameters
    ----------
    At : numpy.ndarray
        ``n x n`` error-dynamics matrix of eq. ``tildA`` (block diagonal
        companion matrices, ``n = sum(r_i)``).
    Bt : numpy.ndarray
        ``n x m`` input matrix of eq. ``tildB``.
    P : numpy.ndarray
        ``n x n`` symmetric positive definite solution of eq. ``lyap``.
    eigenvalues : tuple of float
        The eigenvalues of ``P``, ascending.
    residual : float
        ``max |At' P + P At + I|``, computed exactly on the floats of ``P``
        (at most :data:`RESIDUAL_TOL`).
    method : str
        How ``P`` was found (the design record's ``lyapunov.method``):
        :data:`METHOD_EXACT` or :data:`METHOD_LAPACK` as made by
        :func:`lyapunov_certificate` (default ``"exact"``).
    """

    At: np.ndarray = field(repr=False)
    Bt: np.ndarray = field(repr=False)
    P: np.ndarray
    eigenvalues: Tuple[float, ...]
    residual: float
    method: str = "exact"

    def to_dict(self) -> dict:
        return {
            "method": self.method,
            "At": self.At.tolist(),
            "Bt": self.Bt.tolist(),
            "P": self.P.tolist(),
            "P_eigenvalues": round_sig(list(self.eigenvalues)),
            "residual_max_abs": self.residual,
            "residual_tol": RESIDUAL_TOL,
        }


_ALIAS = "_esiac_control"


def _mateqn():
    """python-control's ``mateqn`` module, loaded without ``control/__init__`` when possible."""
    if "control" in sys.modules:  # already paid for
        return importlib.import_module("control.mateqn")
    if _ALIAS + ".mateqn" in sys.modules:
        return sys.modules[_ALIAS + ".mateqn"]
    try:
        spec = importlib.util.find_spec("control")
        if spec is None or not spec.origin:
            raise ImportError("python-control not found")
        pkg = types.ModuleType(_ALIAS)
        pkg.__path__ = [os.path.dirname(spec.origin)]
        pkg.__package__ = _ALIAS
        sys.modules[_ALIAS] = pkg
        return importlib.import_module(_ALIAS + ".mateqn")
    except Exception:  # noqa: BLE001 - any surprise: pay for the full import
        for name in [k for k in sys.modules if k == _ALIAS or k.startswith(_ALIAS + ".")]:
            del sys.modules[name]
        return importlib.import_module("control.mateqn")


def control_lyap(A: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """``control.lyap(A, Q)``: solves ``A X + X A' + Q = 0``."""
    return np.asarray(_mateqn().lyap(A, Q), dtype=float)


def _block_diag(blocks) -> np.ndarray:
    n = sum(b.shape[0] for b in blocks)
    out = np.zeros((n, n))
    k = 0
    for b in blocks:
        r = b.shape[0]
        out[k:k + r, k:k + r] = b
        k += r
    return out


def error_matrices(relative_degree: Sequence[int], K: Sequence[Sequence[float]]) -> Tuple[np.ndarray, np.ndarray]:
    """``At`` (eq. ``tildA``) and ``Bt`` (eq. ``tildB``) for the given gains.

    Parameters
    ----------
    relative_degree : sequence of int
        ``(r_1, ..., r_m)``.
    K : sequence of sequence of float
        ``K[i] = (K^i_1, ..., K^i_{r_i})`` for output i (eq. ``feedback``),
        e.g. :attr:`Gains.K`.

    Returns
    -------
    At : numpy.ndarray
        ``n x n`` block diagonal matrix of companion blocks, ``n = sum(r_i)``:
        block i is the shift of length ``r_i`` with last row ``-K[i]``.
    Bt : numpy.ndarray
        ``n x m``, a one in the last row of each block.

    Examples
    --------
    >>> import esiac_sym as es
    >>> At, Bt = es.error_matrices([2], [[1, 1]])
    >>> At.tolist(), Bt.tolist()
    ([[0.0, 1.0], [-1.0, -1.0]], [[0.0], [1.0]])
    """
    rd = [int(r) for r in relative_degree]
    m, n = len(rd), sum(rd)
    blocks = []
    Bt = np.zeros((n, m))
    row = 0
    for i, r in enumerate(rd):
        Ai = np.eye(r, k=1)
        Ai[-1, :] = -np.asarray(K[i], dtype=float)
        blocks.append(Ai)
        row += r
        Bt[row - 1, i] = 1.0
    return _block_diag(blocks), Bt


def exact_lyapunov_block(A: np.ndarray) -> List[List[Fraction]]:
    """The exact solution ``P`` of ``A' P + P A = -I`` for a small float matrix ``A`` (rational arithmetic).

    Unknowns are the ``r (r + 1) / 2`` entries of the symmetric ``P``; Gaussian
    elimination over :class:`fractions.Fraction` with the first non-zero pivot.
    Raises :class:`~esiac_sym.errors.DesignError` when the system is singular
    (``A`` has eigenvalues ``l_i + l_j = 0``, i.e. is not Hurwitz).
    """
    r = A.shape[0]
    a = [[Fraction(float(v)) for v in row] for row in A]
    idx = {}
    for i in range(r):
        for j in range(i, r):
            idx[(i, j)] = len(idx)
    key = lambda i, j: idx[(i, j) if i <= j else (j, i)]  # noqa: E731
    nu = len(idx)
    rows = []
    for (i, j) in idx:  # (A' P + P A)[i, j] = sum_k A[k, i] P[k, j] + P[i, k] A[k, j] = -delta_ij
        row = [Fraction(0)] * (nu + 1)
        for k in range(r):
            if a[k][i]:
                row[key(k, j)] += a[k][i]
            if a[k][j]:
                row[key(i, k)] += a[k][j]
        row[nu] = Fraction(-1 if i == j else 0)
        rows.append(row)
    for c in range(nu):
        piv = next((q for q in range(c, nu) if rows[q][c] != 0), None)
        if piv is None:
            raise DesignError("Lyapunov equation At' P + P At = -I has no unique solution (At is not Hurwitz)")
        rows[c], rows[piv] = rows[piv], rows[c]
        pr = rows[c]
        inv = 1 / pr[c]
        for q in range(nu):
            if q != c and rows[q][c] != 0:
                f = rows[q][c] * inv
                rq = rows[q]
                for k in range(c, nu + 1):
                    if pr[k]:
                        rq[k] -= f * pr[k]
    sol = [rows[q][nu] / rows[q][q] for q in range(nu)]
    return [[sol[key(i, j)] for j in range(r)] for i in range(r)]


def _exact_residual(At: np.ndarray, P: np.ndarray) -> float:
    """``max |At' P + P At + I|`` in exact arithmetic on the floats given (block-diagonal At and P)."""
    n = At.shape[0]
    worst = Fraction(0)
    nz = [[k for k in range(n) if At[k, i] != 0] for i in range(n)]  # nonzero rows of column i
    for i in range(n):
        for j in range(n):
            acc = Fraction(1 if i == j else 0)
            for k in nz[i]:
                if P[k, j] != 0:
                    acc += Fraction(float(At[k, i])) * Fraction(float(P[k, j]))
            for k in nz[j]:
                if P[i, k] != 0:
                    acc += Fraction(float(P[i, k])) * Fraction(float(At[k, j]))
            worst = max(worst, abs(acc))
    return float(worst)


def lyapunov_certificate(relative_degree: Sequence[int], gains: Gains) -> Certificate:
    """Solve eq. ``lyap`` for ``P`` and certify it.

    Parameters
    ----------
    relative_degree : sequence of int
        ``(r_1, ..., r_m)``.
    gains : Gains
        The gains of eq. ``feedback`` (:func:`design_gains`).

    Returns
    -------
    Certificate
        ``At``, ``Bt``, ``P``, the eigenvalues of ``P`` and the exact residual.

    Raises
    ------
    DesignError
        If ``P`` is not symmetric positive definite or the residual exceeds
        :data:`RESIDUAL_TOL` (which would mean ``At`` is not Hurwitz or is
        badly conditioned).

    Examples
    --------
    >>> import esiac_sym as es
    >>> cert = es.lyapunov_certificate([2], es.design_gains([2], es.ExplicitGains([[1, 1]])))
    >>> cert.P.tolist(), cert.residual
    ([[1.5, 0.5], [0.5, 1.0]], 0.0)
    """
    At, Bt = error_matrices(relative_degree, gains.K)
    n = At.shape[0]
    P, k = np.zeros((n, n)), 0
    lapack = False
    for r in relative_degree:
        blk = slice(k, k + int(r))
        if int(r) <= EXACT_MAX_BLOCK:  # certified by the exact residual below; control.lyap not needed
            P[blk, blk] = np.array([[float(v) for v in row] for row in exact_lyapunov_block(At[blk, blk])])
        else:
            lapack = True
            Pb = control_lyap(At[blk, blk].T, np.eye(int(r)))
            asym = float(np.max(np.abs(Pb - Pb.T)))
            if asym > 1e-9 * max(1.0, float(np.max(np.abs(Pb)))):
                raise DesignError(f"Lyapunov solution P is not symmetric (max |P - P'| = {asym:.3g})")
            P[blk, blk] = np.vectorize(lambda v: float(f"{v:.11e}"))(0.5 * (Pb + Pb.T))
        k += int(r)
    residual = _exact_residual(At, P)
    if residual > RESIDUAL_TOL:
        raise DesignError(
            f"Lyapunov equation At' P + P At = -I solved with residual {residual:.3g} > {RESIDUAL_TOL:g}"
            " (gains too large or badly conditioned)"
        )
    eig = np.linalg.eigvalsh(P)
    if eig.min() <= 0:
        raise DesignError(f"Lyapunov solution P is not positive definite (smallest eigenvalue {eig.min():.3g})")
    method = METHOD_LAPACK if lapack else METHOD_EXACT
    return Certificate(At=At, Bt=Bt, P=P, eigenvalues=tuple(float(e) for e in eig), residual=residual, method=method)
