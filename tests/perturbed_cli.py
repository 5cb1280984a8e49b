"""``esiac-design`` with another machine's rounding: ``python tests/perturbed_cli.py [--lapack-only] ARGS...``.

Runs the command line's ``main(ARGS)`` in this fresh process with :func:`lastbit.perturb` in force (every LAPACK,
BLAS, Hessian and, unless ``--lapack-only``, integrator input one ulp off), and exits with its code. The README's
main job runs through it (``tests/e2e/test_readme.py``): what it writes must be byte-identical to the committed files.
"""

from __future__ import annotations

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))


def main(argv) -> int:
    import pytest

    from lastbit import perturb

    integrators = True
    if argv[:1] == ["--lapack-only"]:
        integrators, argv = False, argv[1:]
    from esiac_cli.main import main as cli

    with pytest.MonkeyPatch.context() as mp:
        perturb(mp, integrators=integrators)
        return cli(argv)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
