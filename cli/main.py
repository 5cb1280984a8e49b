"""``esiac-design``: parse options, call :func:`esiac_sym.runner.run_model_file`, print.

Exit codes: 0 success; 1 model or design error (the model file, its system,
the linearization assumptions, the design choices, writing the output);
2 usage error (bad options, the model path missing or a directory);
130 interrupted.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys

EXIT_OK, EXIT_ERROR, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130

_DESCRIPTION = """\
Design an extremum-seeking-based indirect adaptive controller (Benosman and Xia)
from a model file: derive the vector relative degree, b(xi) and A(xi) by Lie
derivatives and check the assumptions on the domain; choose Hurwitz gains and
solve At' P + P At = -I; build the nominal and robust ISS controllers and the
MES estimator; emit self-contained C for the controller, the MES, the cost
integrand and the reference; print a design summary and write everything,
with the JSON design record design.json and manifest.json, to OUT (default
generated/<model name>/), replacing it atomically.

The model file is Python and runs with your rights. It defines `system`
(an esiac_sym.System) and optionally `design` (an esiac_sym.Design)."""

_EPILOG = """\
exit codes: 0 success, 1 model or design error, 2 usage error, 130 interrupted.
Errors are one line on stderr: 'esiac-design: error: FILE: QUANTITY: REASON'."""


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="esiac-design", description=_DESCRIPTION, epilog=_EPILOG,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("model", help="model file (Python) defining `system` and optionally `design`")
    p.add_argument("--out", metavar="DIR", help="output folder (default: generated/<model name>)")
    p.add_argument("--real", choices=("double", "float"), default="double",
                   help="scalar type of the generated C code (default double)")
    p.add_argument("--no-codegen", action="store_true", help="write the design record only, no C code")
    p.add_argument("--no-write", action="store_true", help="design and print only; write nothing")
    p.add_argument("--force", action="store_true",
                   help="replace the output folder even if it holds foreign files or another model's output")
    p.add_argument("--json", action="store_true", help="print the design record (JSON) instead of the summary")
    p.add_argument("--allow-internal-dynamics", action="store_true",
                   help="accept sum(r_i) < n (internal dynamics): reported, their stability not checked")
    p.add_argument("-v", "--verbose", action="store_true", help="log progress to stderr")
    p.add_argument("--debug", action="store_true", help="show the traceback of an error")
    p.add_argument("--version", action="version", version=_version())
    return p


def _version() -> str:
    try:
        from importlib.metadata import version

        return f"esiac-design {version('esiac_sym')}"
    except Exception:  # noqa: BLE001
        return "esiac-design"


def _fail(msg: str, code: int) -> int:
    first = " ".join(str(msg).split())
    print(f"esiac-design: error: {first}", file=sys.stderr)
    return code


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="esiac-design: %(message)s", stream=sys.stderr)
    if not os.path.exists(args.model):
        return _fail(f"{args.model}: model file does not exist", EXIT_USAGE)
    if os.path.isdir(args.model):
        return _fail(f"{args.model}: is a directory, not a model file", EXIT_USAGE)
    try:
        from esiac_sym import EsiacError
        from esiac_sym.artifacts import dumps_json
        from esiac_sym.runner import run_model_file

        run = run_model_file(args.model, out=args.out, write=not args.no_write,
                             allow_internal_dynamics=args.allow_internal_dynamics, force=args.force,
                             real=args.real, codegen=not args.no_codegen)
    except KeyboardInterrupt:
        if args.debug:
            raise
        return _fail("interrupted; previous output left as it was", EXIT_INTERRUPTED)
    except EsiacError as exc:
        if args.debug:
            raise
        msg = str(exc)
        if not msg.startswith(args.model):
            msg = f"{args.model}: {msg}"
        return _fail(msg, EXIT_ERROR)
    except Exception as exc:  # noqa: BLE001 - an unexpected failure still gets one line
        if args.debug:
            raise
        return _fail(f"{args.model}: internal error {type(exc).__name__}: {exc} (rerun with --debug)", EXIT_ERROR)
    if args.json:
        record = run.result.to_dict()
        sys.stdout.write(dumps_json(record))
    else:
        print(run.result.summary())
        if run.output_dir:
            what = "design record" if args.no_codegen else "design record, C code and build files"
            shown = os.path.relpath(run.output_dir)
            print(f"wrote {run.output_dir if shown.startswith('..') else shown}/ ({what})")
    return EXIT_OK


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
