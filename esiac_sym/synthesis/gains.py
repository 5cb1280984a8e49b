"""Design stage, step 2a: the feedback gains ``K^i_1 .. K^i_{r_i}`` of eq. ``feedback``.

Three ways to choose them, one spec class each:

* :class:`ExplicitGains` -- the numbers themselves (the paper's example uses all ones);
* :class:`PoleGains` -- desired closed-loop poles per output, placed on the
  integrator chain with ``control.acker`` (handles repeated poles) or
  ``control.place`` (refuses a pole repeated more often than rank B = 1);
* :class:`LQRGains` -- ``control.lqr`` on each integrator chain (the default,
  with ``Q = I`` and ``R = 1``).

Whatever the source, each polynomial of eq. ``error``,
``s^r + K_r s^(r-1) + ... + K_1``, is checked Hurwitz. ``control`` is imported
only inside the functions that need it (it costs over a second).

Computed gains (poles, LQR) are rounded to :data:`GAIN_DIGITS` = 12 significant
digits: LAPACK and BLAS give different last bits on different CPUs, and the
rounded gains make the same controller, ``P`` and C code everywhere (the
Hurwitz check and the certificate are made on the rounded gains).
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass
from typing import Any, Optional, Sequence, Tuple, Union

import numpy as np

from ..numbers import round_sig
from ..errors import DesignError
from ..model.expressions import check_numbers

__all__ = ["ExplicitGains", "PoleGains", "LQRGains", "Gains", "GainSpec", "GAIN_DIGITS", "design_gains",
           "chain_matrices", "hurwitz_roots"]


@dataclass(frozen=True)
class ExplicitGains:
    """Gains given directly: ``K[i] = (K^i_1, ..., K^i_{r_i})`` for output i.

    ``K^i_1`` multiplies the tracking error ``e_i``, ``K^i_{r_i}`` its
    ``(r_i - 1)``-th derivative (eq. ``feedback``).

    Parameters
    ----------
    K : sequence of sequence of float
        One list of ``r_i`` finite gains per output (e.g. ``[[1, 1]]``),
        stored as a tuple of tuples of float.

    Raises
    ------
    DesignError
        ``K`` is not one list of numbers per output, or holds a value that is
        not a finite number. Its sizes and the Hurwitz check wait for the
        relative degree (:func:`design_gains`).

    Examples
    --------
    >>> import esiac_sym as es
    >>> es.ExplicitGains([[1, 1]]).K
    ((1.0, 1.0),)
    """

    K: Sequence[Sequence[float]]

    def __post_init__(self) -> None:
        rows = _rows(self.K, "ExplicitGains K", "gains", "[[1, 1]]")
        object.__setattr__(self, "K", tuple(check_numbers(r, f"ExplicitGains K[{i}]", DesignError)
                                            for i, r in enumerate(rows)))


@dataclass(frozen=True)
class PoleGains:
    """Gains placing the roots of each eq. ``error`` polynomial at ``poles[i]`` (r_i each).

    ``method`` is ``"acker"`` (default, any multiplicity) or ``"place"``.
    Complex poles must come in conjugate pairs and lie in the open left half plane.

    Parameters
    ----------
    poles : sequence of sequence of complex
        One list of ``r_i`` desired roots per output (e.g. ``[[-2, -2]]``).
    method : {"acker", "place"}
        ``control.acker`` (default, handles repeated poles) or
        ``control.place`` (refuses a pole repeated more often than rank B = 1).

    Raises
    ------
    DesignError
        An unknown ``method``, or ``poles`` not one list of finite numbers per
        output. The count per output, the half plane and the conjugate pairs
        are checked by :func:`design_gains`.

    Examples
    --------
    >>> import esiac_sym as es
    >>> es.design_gains([2], es.PoleGains([[-2, -2]])).K
    ((4.0, 4.0),)
    """

    poles: Sequence[Sequence[complex]]
    method: str = "acker"

    def __post_init__(self) -> None:
        if not isinstance(self.method, str) or self.method not in ("acker", "place"):
            raise DesignError(f"PoleGains method must be 'acker' or 'place', got {self.method!r}")
        rows = _rows(self.poles, "PoleGains poles", "poles", "[[-1, -2]]")
        object.__setattr__(self, "poles", tuple(_complex_row(r, f"PoleGains poles[{i}]") for i, r in enumerate(rows)))


@dataclass(frozen=True)
class LQRGains:
    """Gains from ``control.lqr`` on each integrator chain ``e^(r_i) = v_i``.

    ``Q`` is a weight per output (an r_i x r_i matrix or r_i diagonal entries),
    default identity; ``R`` a positive scalar per output or for all, default 1.

    Parameters
    ----------
    Q : sequence, optional
        One state weight per output: an ``r_i x r_i`` symmetric positive
        semidefinite matrix, ``r_i`` nonnegative diagonal entries, or None
        for the identity. Default: the identity for every output.
    R : float or sequence of float
        The input weight: one positive number for every output, or one per
        output (default 1).

    Raises
    ------
    DesignError
        ``Q`` not one weight per output, a weight that is not symmetric
        positive semidefinite, or an ``R`` that is not positive.

    Examples
    --------
    >>> import esiac_sym as es
    >>> es.design_gains([1], es.LQRGains(R=1.0)).K
    ((1.0,),)
    """

    Q: Optional[Sequence] = None
    R: Union[float, Sequence[float]] = 1.0

    def __post_init__(self) -> None:
        if self.Q is not None:
            rows = _rows(self.Q, "LQRGains Q", "weights", "[[1, 1]] or [np.eye(2)]")
            object.__setattr__(self, "Q", tuple(None if q is None else _weight(q, f"LQRGains Q[{i}]")
                                                for i, q in enumerate(rows)))
        if isinstance(self.R, (numbers.Real, np.number)) and not isinstance(self.R, (bool, np.bool_)):
            if not np.isfinite(float(self.R)) or not float(self.R) > 0:
                raise DesignError(f"LQRGains R must be a positive number, got {self.R!r}")
            object.__setattr__(self, "R", float(self.R))
        else:
            object.__setattr__(self, "R",
                               check_numbers(self.R, "LQRGains R (a number, or one per output)", DesignError))
            bad = [i for i, r in enumerate(self.R) if not r > 0]
            if bad:
                raise DesignError(f"LQRGains R[{bad[0]}] must be a positive number, got {self.R[bad[0]]!r}")
        for i, q in enumerate(self.Q or ()):  # each Q_i symmetric positive semidefinite (its size waits for r_i)
            if q is None:
                continue
            Qm = np.diag(np.asarray(q, dtype=float)) if np.ndim(q) == 1 else np.asarray(q, dtype=float)
            if Qm.ndim != 2 or Qm.shape[0] != Qm.shape[1] or not np.allclose(Qm, Qm.T) \
                    or np.linalg.eigvalsh(0.5 * (Qm + Qm.T)).min() < -1e-12 * max(1.0, float(np.abs(Qm).max())):
                raise DesignError(f"LQRGains Q[{i}] must be symmetric positive semidefinite (or nonnegative diagonal "
                                  "entries)")


def _rows(value: Any, what: str, noun: str, example: str) -> list:
    """``value`` as a non-empty list with one entry per output (each a list, array or None)."""
    if value is None or isinstance(value, (str, bytes)) or not isinstance(value, (list, tuple, np.ndarray)):
        raise DesignError(f"{what} must be a list with one list of {noun} per output (e.g. {example}), "
                          f"got {type(value).__name__}")
    rows = list(value)
    if not rows:
        raise DesignError(f"{what} is empty; it needs one list of {noun} per output")
    if all(isinstance(r, (numbers.Number, np.number)) for r in rows):
        raise DesignError(f"{what} must be a list with one list of {noun} per output (e.g. {example}), "
                          "got a flat list of numbers")
    return rows


def _complex_row(row: Any, what: str) -> Tuple[complex, ...]:
    """Finite (complex) numbers: floats for the real ones, complex otherwise."""
    if isinstance(row, (str, bytes)) or not isinstance(row, (list, tuple, np.ndarray)):
        raise DesignError(f"{what} must be a list of poles, got {type(row).__name__}")
    out = []
    for v in np.asarray(row, dtype=object).ravel():
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, (numbers.Number, np.number)) \
                or not np.isfinite(complex(v)):
            raise DesignError(f"{what} must hold finite numbers, got {v!r}")
        c = complex(v)
        out.append(c.real if c.imag == 0 else c)
    if not out:
        raise DesignError(f"{what} is empty")
    return tuple(out)


def _weight(q: Any, what: str) -> tuple:
    """An LQR weight: r diagonal entries or an r x r matrix of finite numbers, as (nested) tuples.

    Its size, symmetry and sign are checked per output by :func:`design_gains`.
    """
    if isinstance(q, (numbers.Number, np.number)) and not isinstance(q, (bool, np.bool_)):
        q = [q]
    vals = check_numbers(q, what, DesignError)
    shape = np.shape(q)
    if len(shape) > 2 or len(shape) == 2 and shape[0] != shape[1]:
        raise DesignError(f"{what} must be r diagonal entries or an r x r matrix, got shape {shape}")
    if len(shape) == 2:
        n = shape[0]
        return tuple(vals[i * n:(i + 1) * n] for i in range(n))
    return vals


GainSpec = Union[ExplicitGains, PoleGains, LQRGains]


@dataclass(frozen=True)
class Gains:
    """Chosen gains with the roots of each error polynomial.

    Made by :func:`design_gains`.

    Parameters
    ----------
    K : tuple of tuple of float
        ``K[i] = (K^i_1, ..., K^i_{r_i})`` for output i (eq. ``feedback``).
    roots : tuple of tuple of complex
        The roots of each eq. ``error`` polynomial
        ``s^r + K_r s^(r-1) + ... + K_1``, sorted; all in the open left half plane.
    method : str
        Where the gains came from: ``"explicit"``, ``"poles (acker)"``,
        ``"poles (place)"`` or ``"lqr"``.
    """

    K: Tuple[Tuple[float, ...], ...]
    roots: Tuple[Tuple[complex, ...], ...]
    method: str

    def to_dict(self) -> dict:
        """The gains as computed; the roots (eigenvalues, LAPACK) rounded to 6 significant digits."""
        roots = [sorted(({"re": round_sig(float(np.real(r))), "im": round_sig(float(np.imag(r)))} for r in rs),
                        key=lambda z: (z["re"], z["im"])) for rs in self.roots]
        return {"method": self.method, "K": [list(k) for k in self.K], "roots": roots}


#: Significant digits of computed gains (pole placement, LQR): every machine designs the same controller.
GAIN_DIGITS = 12


def chain_matrices(r: int) -> Tuple[np.ndarray, np.ndarray]:
    """The integrator chain of length r: ``A0`` (shift) and ``B0 = e_r``."""
    A0 = np.eye(r, k=1)
    B0 = np.zeros((r, 1))
    B0[-1, 0] = 1.0
    return A0, B0


def hurwitz_roots(K: Sequence[float]) -> np.ndarray:
    """Roots of ``s^r + K_r s^(r-1) + ... + K_1`` for ``K = (K_1, ..., K_r)``."""
    return np.roots(np.concatenate([[1.0], np.asarray(K, dtype=float)[::-1]]))


def _check_hurwitz(K: Sequence[float], output: str) -> Tuple[complex, ...]:
    roots = hurwitz_roots(K)
    if not np.all(np.real(roots) < 0):
        bad = roots[np.real(roots) >= 0][0]
        poly = f"s^{len(K)}"
        for j, k in reversed(list(enumerate(K))):
            poly += f" {'-' if k < 0 else '+'} {abs(k):g}" + ("" if j == 0 else " s" if j == 1 else f" s^{j}")
        raise DesignError(
            f"output {output}: gains K = {[float(k) for k in K]} give a non-Hurwitz error polynomial {poly} "
            f"(root {bad:.4g} has real part >= 0)"
        )
    return tuple(complex(r) for r in sorted(roots, key=lambda z: (z.real, z.imag)))


def _per_output(values, relative_degree, what: str):
    if values is None or isinstance(values, (str, bytes)):
        raise DesignError(f"{what} must be a list with one entry per output")
    values = list(values)
    if len(values) != len(relative_degree):
        raise DesignError(f"{what} has {len(values)} entries but there are m = {len(relative_degree)} outputs")
    return values


def _explicit(spec: ExplicitGains, rd, names):
    K = []
    for i, (k, r) in enumerate(zip(_per_output(spec.K, rd, "gains K"), rd)):
        try:
            arr = np.asarray(k, dtype=float).ravel()
        except (TypeError, ValueError):
            raise DesignError(f"output {names[i]}: gains must be numbers, got {k!r}") from None
        if arr.size != r:
            raise DesignError(f"output {names[i]}: needs r = {r} gains K_1..K_{r}, got {arr.size}")
        if not np.all(np.isfinite(arr)):
            raise DesignError(f"output {names[i]}: gains must be finite, got {list(arr)}")
        K.append(arr)
    return K


def _poles(spec: PoleGains, rd, names):
    if spec.method not in ("acker", "place"):
        raise DesignError(f"pole placement method must be 'acker' or 'place', got {spec.method!r}")
    import control

    K = []
    for i, (poles, r) in enumerate(zip(_per_output(spec.poles, rd, "poles"), rd)):
        try:
            pl = np.asarray(poles, dtype=complex).ravel()
        except (TypeError, ValueError):
            raise DesignError(f"output {names[i]}: poles must be numbers, got {poles!r}") from None
        if pl.size != r:
            raise DesignError(f"output {names[i]}: needs r = {r} poles, got {pl.size}")
        if not np.all(np.isfinite(pl)):
            raise DesignError(f"output {names[i]}: poles must be finite")
        if np.any(pl.real >= 0):
            bad = pl[pl.real >= 0][0]
            raise DesignError(f"output {names[i]}: pole {bad:.4g} is not in the open left half plane")
        if not np.allclose(np.sort_complex(pl), np.sort_complex(pl.conj()), rtol=1e-12, atol=1e-12):
            raise DesignError(f"output {names[i]}: complex poles must come in conjugate pairs, got {list(pl)}")
        A0, B0 = chain_matrices(r)
        if spec.method == "place":
            _, counts = np.unique(np.round(pl, 10), return_counts=True)
            if counts.max() > 1:
                raise DesignError(
                    f"output {names[i]}: control.place cannot place a pole more often than rank B = 1 "
                    f"(poles {list(pl)}); use method='acker'"
                )
            k = np.asarray(control.place(A0, B0, pl), dtype=float).ravel()
        else:
            k = np.asarray(control.acker(A0, B0, pl), dtype=float).ravel()
        K.append(k)
    return K


def _lqr(spec: LQRGains, rd, names):
    import control

    Qs = [None] * len(rd) if spec.Q is None else _per_output(spec.Q, rd, "LQR Q")
    Rs = [spec.R] * len(rd) if np.ndim(spec.R) == 0 else _per_output(spec.R, rd, "LQR R")
    K = []
    for i, r in enumerate(rd):
        A0, B0 = chain_matrices(r)
        Q = np.eye(r) if Qs[i] is None else np.asarray(Qs[i], dtype=float)
        if Q.ndim == 1:
            Q = np.diag(Q)
        if Q.shape != (r, r) or not np.all(np.isfinite(Q)):
            raise DesignError(f"output {names[i]}: LQR Q must be {r} x {r} (or {r} diagonal entries) and finite")
        if not np.allclose(Q, Q.T) or np.linalg.eigvalsh(0.5 * (Q + Q.T)).min() < 0:
            raise DesignError(f"output {names[i]}: LQR Q must be symmetric positive semidefinite")
        R = float(Rs[i])
        if not R > 0 or not np.isfinite(R):
            raise DesignError(f"output {names[i]}: LQR R must be a positive number, got {Rs[i]!r}")
        try:
            k, _, _ = control.lqr(A0, B0, Q, np.array([[R]]))
        except Exception as exc:  # noqa: BLE001 - python-control raises several types
            raise DesignError(f"output {names[i]}: LQR failed: {exc}") from None
        K.append(np.asarray(k, dtype=float).ravel())
    return K


def design_gains(relative_degree: Sequence[int], spec: Optional[GainSpec] = None,
                 output_names: Optional[Sequence[str]] = None) -> Gains:
    """Gains per output for eq. ``feedback``, each error polynomial (eq. ``error``) Hurwitz.

    Parameters
    ----------
    relative_degree : sequence of int
        ``(r_1, ..., r_m)``.
    spec : ExplicitGains, PoleGains or LQRGains, optional
        Default ``LQRGains()``.
    output_names : sequence of str, optional
        For messages.

    Returns
    -------
    Gains
        The gains (computed ones rounded to :data:`GAIN_DIGITS` significant
        digits) and the roots of each error polynomial.

    Raises
    ------
    DesignError
        Wrong sizes, non-finite values, poles not in the open left half plane,
        repeated poles with ``place``, or a non-Hurwitz polynomial.

    Examples
    --------
    >>> import esiac_sym as es
    >>> g = es.design_gains([2], es.ExplicitGains([[1, 1]]))
    >>> g.K, g.method
    (((1.0, 1.0),), 'explicit')
    """
    rd = tuple(int(r) for r in relative_degree)
    names = tuple(output_names) if output_names else tuple(f"y{i + 1}" for i in range(len(rd)))
    spec = LQRGains() if spec is None else spec
    if isinstance(spec, ExplicitGains):
        K, method = _explicit(spec, rd, names), "explicit"
    elif isinstance(spec, PoleGains):
        K, method = _poles(spec, rd, names), f"poles ({spec.method})"
    elif isinstance(spec, LQRGains):
        K, method = _lqr(spec, rd, names), "lqr"
    else:
        raise DesignError(f"gains must be ExplicitGains, PoleGains or LQRGains, got {type(spec).__name__}")
    if method != "explicit":
        # LAPACK (place, lqr) and BLAS (acker's matrix powers) differ in the last bits between CPUs
        K = [[float(f"{v:.{GAIN_DIGITS - 1}e}") for v in np.asarray(k, dtype=float)] for k in K]
    roots = tuple(_check_hurwitz(k, names[i]) for i, k in enumerate(K))
    return Gains(K=tuple(tuple(float(v) for v in k) for k in K), roots=roots, method=method)
