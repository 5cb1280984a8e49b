"""Design stage, step 2b: the error dynamics ``z' = At z + Bt delta`` and the Lyapunov certificate.

``At`` is eq. ``tildA`` (block diagonal companion matrices), ``Bt`` eq.
``tildB``, and ``P`` solves eq. ``lyap``, ``At' P + P At = -I``, through
``control.lyap`` (which solves ``A X + X A' + Q = 0``, so it is called with
``A = At'``). The certificate keeps ``P``, its eigenvalues and the residual.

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
from typing import Sequence, Tuple

import importlib
import importlib.util
import os
import sys
import types

import numpy as np

from ..errors import DesignError
from .gains import Gains

__all__ = ["Certificate", "error_matrices", "lyapunov_certificate", "control_lyap", "RESIDUAL_TOL"]

#: Largest accepted ``max |At' P + P At + I|``.
RESIDUAL_TOL = 1e-10


@dataclass(frozen=True)
class Certificate:
    """``V(z) = z' P z`` with ``At' P + P At = -I`` (eq. ``lyap``)."""

    At: np.ndarray = field(repr=False)
    Bt: np.ndarray = field(repr=False)
    P: np.ndarray
    eigenvalues: Tuple[float, ...]
    residual: float
    method: str = "control.lyap"

    def to_dict(self) -> dict:
        return {
            "method": self.method,
            "At": self.At.tolist(),
            "Bt": self.Bt.tolist(),
            "P": self.P.tolist(),
            "P_eigenvalues": list(self.eigenvalues),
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
    """``At`` (eq. ``tildA``) and ``Bt`` (eq. ``tildB``) for the given gains."""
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


def lyapunov_certificate(relative_degree: Sequence[int], gains: Gains) -> Certificate:
    """Solve eq. ``lyap`` for ``P`` and certify it.

    Raises
    ------
    DesignError
        If ``P`` is not symmetric positive definite or the residual exceeds
        :data:`RESIDUAL_TOL` (which would mean ``At`` is not Hurwitz or is
        badly conditioned).
    """
    At, Bt = error_matrices(relative_degree, gains.K)
    n = At.shape[0]
    P = control_lyap(At.T, np.eye(n))
    asym = float(np.max(np.abs(P - P.T)))
    if asym > 1e-9 * max(1.0, float(np.max(np.abs(P)))):
        raise DesignError(f"Lyapunov solution P is not symmetric (max |P - P'| = {asym:.3g})")
    P = 0.5 * (P + P.T)
    residual = float(np.max(np.abs(At.T @ P + P @ At + np.eye(n))))
    if residual > RESIDUAL_TOL:
        raise DesignError(
            f"Lyapunov equation At' P + P At = -I solved with residual {residual:.3g} > {RESIDUAL_TOL:g}"
            " (gains too large or badly conditioned)"
        )
    eig = np.linalg.eigvalsh(P)
    if eig.min() <= 0:
        raise DesignError(f"Lyapunov solution P is not positive definite (smallest eigenvalue {eig.min():.3g})")
    return Certificate(At=At, Bt=Bt, P=P, eigenvalues=tuple(float(e) for e in eig), residual=residual)
