"""Another machine's rounding, in this process: the inputs of every floating-point kernel one ulp off.

LAPACK and BLAS (OpenBLAS picks its kernels by CPU), the thread count and libm decide the last bits of
what the tool computes; the committed files must not depend on them. :func:`perturb` moves, by one ulp,
the inputs of every such computation the tool's results pass through, as another CPU's rounding would:

* LAPACK and BLAS through NumPy (``numpy.linalg``: SVD, solve, inverse, determinant, least squares, the
  eigenvalue routines, norms) and ``numpy.roots``; python-control's ``lqr``, ``acker``, ``place`` and the
  Lyapunov solver; SciPy's minimizer (its starting point);
* the integrators: every closed loop's initial state (the continuous-time run, the compiled sampled run,
  software in the loop and MuJoCo all start from it);
* the estimator analysis: the Hessian and gradient of the cycle cost and the input-sensitivity Gram matrix,
  as computed, before anything is derived from them.

A test then requires the written files to be byte-identical to the unperturbed ones (or the committed ones).
"""

from __future__ import annotations

import dataclasses

import numpy as np

__all__ = ["nudge", "perturb", "LINALG"]

#: The numpy.linalg entry points the tool uses (each through LAPACK or BLAS).
LINALG = ("svd", "solve", "det", "slogdet", "inv", "pinv", "lstsq", "eig", "eigh", "eigvals", "eigvalsh", "norm",
          "qr", "cholesky", "matrix_rank", "cond")


def nudge(a, zeros: bool = False):
    """``a`` with every nonzero float entry one ulp up (zeros too with ``zeros=True``); other values unchanged.

    Zeros stay: a structural zero (of a block-diagonal matrix, a Hessian entry below its accuracy) is zero on
    every machine, and one ulp of zero is a denormal that no rounding produces.
    """
    if isinstance(a, (list, tuple)) and a and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in a):
        a = np.asarray(a, dtype=float)
    if isinstance(a, np.ndarray) and a.dtype.kind == "f":
        up = np.nextafter(a, np.inf)
        return up if zeros else np.where(a == 0, a, up)
    if isinstance(a, float) and (zeros or a != 0.0):
        return float(np.nextafter(a, np.inf))
    return a


def _inputs_nudged(fn):
    def wrapped(*args, **kwargs):
        return fn(*[nudge(a) for a in args], **kwargs)

    wrapped.__wrapped__ = fn
    return wrapped


def perturb(monkeypatch, integrators: bool = True) -> None:
    """Apply every perturbation of the module docstring for the rest of the test (``monkeypatch`` undoes it).

    ``integrators=False`` leaves the closed loops' initial states alone (LAPACK, BLAS and the Hessians only).
    """
    import control
    import scipy.optimize

    from esiac_sym.synthesis import lyapunov
    from esiac_sym.tuning import landscape
    from esiac_sym.verify import closed_loop, verification as run, simulate
    from esiac_sym.verify.targets import mujoco as mujoco_run, sampled
    from esiac_sym.interop import pycontrol

    for name in LINALG:
        monkeypatch.setattr(np.linalg, name, _inputs_nudged(getattr(np.linalg, name)))
    monkeypatch.setattr(np, "roots", _inputs_nudged(np.roots))
    for name in ("lqr", "acker", "place", "lyap"):
        monkeypatch.setattr(control, name, _inputs_nudged(getattr(control, name)))
    monkeypatch.setattr(lyapunov, "control_lyap", _inputs_nudged(lyapunov.control_lyap))
    monkeypatch.setattr(scipy.optimize, "minimize", _inputs_nudged(scipy.optimize.minimize))

    build = closed_loop.build_closed_loop

    def built(*args, **kwargs):
        cl = build(*args, **kwargs)
        return dataclasses.replace(cl, x0=tuple(float(v) for v in nudge(np.asarray(cl.x0, float))))

    for mod in (closed_loop, simulate, sampled, mujoco_run, run, pycontrol) if integrators else ():
        if hasattr(mod, "build_closed_loop"):
            monkeypatch.setattr(mod, "build_closed_loop", built)

    derivatives, gram = landscape.CycleCost.derivatives, landscape.CycleCost.input_gram

    def derivatives_nudged(self, *args, **kwargs):
        d = derivatives(self, *args, **kwargs)
        return dataclasses.replace(d, gradient=tuple(nudge(np.asarray(d.gradient, float)).tolist()),
                                   hessian=tuple(map(tuple, nudge(np.asarray(d.hessian, float)).tolist())))

    monkeypatch.setattr(landscape.CycleCost, "derivatives", derivatives_nudged)
    monkeypatch.setattr(landscape.CycleCost, "input_gram", lambda self, *a, **k: nudge(gram(self, *a, **k)))
