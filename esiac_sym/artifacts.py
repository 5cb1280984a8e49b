"""Writing output folders atomically, and the numbers in them reproducibly.

Folders: built in a temporary sibling, then swapped in. A failure (or SIGINT)
at any point leaves the previous folder as it was; the swap itself is two
``os.rename`` calls on one file system.

Numbers: a diagnostic that is the result of floating-point computation (a
singular value from LAPACK, an eigenvalue, a cost integrated over a cycle)
differs in its last bits between CPUs, BLAS builds and thread counts. Written
files carry such values rounded to :data:`DIAGNOSTIC_DIGITS` significant digits
(:func:`round_sig`); values at round-off level (residuals, deviations between
two evaluations of one formula) are written as ``"< floor"`` below
:data:`ROUNDOFF_FLOOR` (:func:`roundoff`). Two machines then write the same
bytes unless a value lies within one unit of the last kept digit of a rounding
boundary; the freshness check (:func:`compare_numbers`) tells such a flip from
a real change.
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import tempfile
from typing import Callable, Dict, Mapping, Optional, Tuple, Union

from .errors import CodegenError

__all__ = ["write_folder", "dumps_json", "MARKER", "DIAGNOSTIC_DIGITS", "ROUNDOFF_FLOOR", "EXACT_DIGITS", "round_sig",
           "roundoff", "compare_numbers", "compare_texts", "compare_files", "read_folder"]

#: Significant digits of every floating-point diagnostic written to a file.
DIAGNOSTIC_DIGITS = 6
#: Values below this (in absolute value) are round-off and written as ``"< 1e-12"``.
ROUNDOFF_FLOOR = 1e-12
#: Digits to which a full-precision number (a gain, an entry of ``P``, a C literal) must agree.
EXACT_DIGITS = 12


def round_sig(value, digits: int = DIAGNOSTIC_DIGITS):
    """``value`` with every float rounded to ``digits`` significant digits (lists, tuples, dicts recursively).

    Integers, bools, strings, None and non-finite floats are kept as they are.
    """
    if isinstance(value, bool) or value is None or isinstance(value, (int, str)):
        return value
    if isinstance(value, float) or hasattr(value, "dtype") and getattr(value, "ndim", 1) == 0:
        v = float(value)
        if not math.isfinite(v) or v == 0.0:
            return v
        return float(f"{v:.{digits - 1}e}")
    if isinstance(value, dict):
        return {k: round_sig(v, digits) for k, v in value.items()}
    if isinstance(value, (list, tuple)) or hasattr(value, "tolist"):
        seq = value.tolist() if hasattr(value, "tolist") else value
        if not isinstance(seq, list):
            return round_sig(seq, digits)
        return [round_sig(v, digits) for v in seq]
    return value


def roundoff(value: float, floor: float = ROUNDOFF_FLOOR, digits: int = 2):
    """A round-off-level quantity for a file: ``"< floor"`` below ``floor``, else rounded to ``digits``."""
    v = float(value)
    if math.isfinite(v) and abs(v) < floor:
        return f"< {floor:g}"
    return round_sig(v, digits)


def _significant(v: float) -> int:
    """Significant digits of the shortest repr of ``v``."""
    mant = repr(float(v)).lower().split("e")[0].lstrip("-").replace(".", "").lstrip("0")
    return len(mant.rstrip("0")) or 1


def _numbers_agree(x: float, y: float, digits: Optional[int]) -> bool:
    if x == y or (math.isnan(x) and math.isnan(y)):
        return True
    if digits is None:  # a rounded diagnostic (few digits) or a full-precision number?
        digits = DIAGNOSTIC_DIGITS if max(_significant(x), _significant(y)) <= DIAGNOSTIC_DIGITS else EXACT_DIGITS
    scale = max(abs(x), abs(y))
    return math.isfinite(scale) and abs(x - y) <= 1.000001 * 10.0 ** (math.floor(math.log10(scale)) - digits + 1)


def compare_numbers(a, b, digits: Optional[int] = None, path: str = "") -> list:
    """Differences between two JSON values, floats compared to rounding at ``digits`` significant digits.

    Two floats agree when they differ by at most one unit in the ``digits``-th
    significant digit (a rounding boundary crossed by a last-bit change). With
    ``digits=None``: :data:`DIAGNOSTIC_DIGITS` when both are written with at
    most that many digits (a rounded diagnostic), else :data:`EXACT_DIGITS` (a
    gain, an entry of ``P``). Everything else (strings, integers, structure,
    larger differences) must be equal. Returns ``["path: a != b", ...]``,
    empty when they agree.
    """
    out: list = []
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                out.append(f"{path}/{k}: only in {'the new' if k not in a else 'the old'} version")
            else:
                out += compare_numbers(a[k], b[k], digits, f"{path}/{k}")
        return out
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{path}: length {len(a)} != {len(b)}"]
        for i, (x, y) in enumerate(zip(a, b)):
            out += compare_numbers(x, y, digits, f"{path}[{i}]")
        return out
    num = lambda v: isinstance(v, (int, float)) and not isinstance(v, bool)  # noqa: E731
    if num(a) and num(b) and (isinstance(a, float) or isinstance(b, float)):
        return [] if _numbers_agree(float(a), float(b), digits) else [f"{path}: {a!r} != {b!r}"]
    return [] if a == b else [f"{path}: {a!r} != {b!r}"]


# a C or text float literal: digits with a point or an exponent (integers must match exactly)
_FLOAT = re.compile(r"(?<![\w.])[-+]?(?:\d+\.\d*|\.\d+|\d+(?=[eE]))(?:[eE][-+]?\d+)?[fF]?(?![\w.])")


def compare_texts(a: str, b: str, name: str = "") -> list:
    """Differences between two text files whose float literals may differ by rounding (see :func:`compare_numbers`).

    The text around the literals must be identical; each pair of literals must
    agree to rounding. Returns one line per difference (at most 5 per file).
    """
    if a == b:
        return []
    sa, sb = _FLOAT.split(a), _FLOAT.split(b)
    na, nb = _FLOAT.findall(a), _FLOAT.findall(b)
    if sa != sb or len(na) != len(nb):
        la, lb = a.splitlines(), b.splitlines()
        line = next((i for i, (x, y) in enumerate(zip(la, lb)) if x != y), min(len(la), len(lb)))
        return [f"{name}:{line + 1}: text differs"]
    out = []
    for x, y in zip(na, nb):
        if not _numbers_agree(float(x.rstrip("fF")), float(y.rstrip("fF")), None):
            out.append(f"{name}: {x} != {y}")
            if len(out) == 5:
                break
    return out


def _png_agree(a: bytes, b: bytes) -> bool:
    """Two PNGs that show the same plot: same size, at most 0.1 % of the pixels differ (antialiasing)."""
    import io

    try:
        from matplotlib.image import imread

        x, y = imread(io.BytesIO(a), format="png"), imread(io.BytesIO(b), format="png")
    except Exception:  # noqa: BLE001 - not a readable PNG: bytes decide
        return False
    if x.shape != y.shape:
        return False
    diff = (abs(x - y) > 1e-6).reshape(-1, x.shape[-1] if x.ndim == 3 else 1).any(axis=1)
    return float(diff.mean()) <= 1e-3


def read_folder(folder: str, skip: Tuple[str, ...] = ()) -> Dict[str, bytes]:
    """Every file under ``folder`` (relative name -> bytes), hidden files and ``skip`` names left out."""
    out: Dict[str, bytes] = {}
    for root, dirs, files in os.walk(folder):
        dirs[:] = sorted(d for d in dirs if not d.startswith("."))
        for f in sorted(files):
            rel = os.path.relpath(os.path.join(root, f), folder)
            if f.startswith(".") or f in skip:
                continue
            with open(os.path.join(root, f), "rb") as fh:
                out[rel.replace(os.sep, "/")] = fh.read()
    return out


def compare_files(new: Mapping[str, Union[str, bytes]], folder: str, skip: Tuple[str, ...] = ()) -> list:
    """What differs between the files a run would write (``new``) and ``folder``, rounding apart.

    Missing and extra files, text outside float literals, JSON structure,
    strings and integers must be identical; floats may differ by rounding at
    the digits they are written with (:func:`compare_numbers`); figures may
    differ in antialiased pixels only. Returns one line per difference,
    ``"name: what"`` with ``name`` relative to ``folder`` (empty for the folder
    itself), empty when ``folder`` is current.
    """
    if not os.path.isdir(folder):
        return [": does not exist"]  # the folder itself (each entry is "relative name: what")
    old = read_folder(folder, skip)
    enc = {k: v.encode("utf-8") if isinstance(v, str) else v for k, v in new.items() if k not in skip}
    out = [f"{k}: missing" for k in sorted(set(enc) - set(old))]
    out += [f"{k}: not written by this run" for k in sorted(set(old) - set(enc))]
    for k in sorted(set(enc) & set(old)):
        a, b = old[k], enc[k]
        if a == b:
            continue
        if k.endswith(".png"):
            if not _png_agree(a, b):
                out.append(f"{k}: figure differs")
            continue
        try:
            ta, tb = a.decode("utf-8"), b.decode("utf-8")
        except UnicodeDecodeError:
            out.append(f"{k}: differs")
            continue
        if k.endswith(".json"):
            try:
                ja, jb = json.loads(ta), json.loads(tb)
            except ValueError:
                out += compare_texts(ta, tb, k)
                continue
            out += [f"{k}: {d.lstrip('/')}" for d in compare_numbers(ja, jb)][:5]
        else:
            out += compare_texts(ta, tb, k)
    return out


def dumps_json(obj) -> str:
    """Deterministic JSON: sorted keys, 2-space indent, trailing newline."""
    return json.dumps(obj, indent=2, sort_keys=True, allow_nan=True) + "\n"


#: The file that marks a folder as esiac_sym output (and names its model).
MARKER = "design.json"


def _owner(target: str):
    """The model whose output ``target`` holds, "" for an empty folder, None for a foreign one."""
    entries = [e for e in os.listdir(target) if not e.startswith(".")]
    if not entries:
        return ""
    try:
        with open(os.path.join(target, MARKER), encoding="utf-8") as fh:
            return str(json.load(fh).get("model", ""))
    except (OSError, ValueError, AttributeError):
        return None


def _check_target(target: str, model: Optional[str] = None, force: bool = False) -> str:
    target = os.path.abspath(target)
    parent = os.path.dirname(target)
    if os.path.exists(target) and not os.path.isdir(target):
        raise CodegenError(f"{target}: exists and is not a folder; will not replace it")
    if os.path.isdir(target) and model is not None and not force:
        owner = _owner(target)
        if owner is None:
            raise CodegenError(
                f"{target}: output folder holds files that esiac_sym did not write (no {MARKER}); "
                "refusing to replace it (choose another --out, or --force)"
            )
        if owner and owner != model:
            raise CodegenError(
                f"{target}: output folder holds the output of model {owner!r}, not {model!r}; "
                "refusing to replace it (choose another --out, or --force)"
            )
    probe = parent
    while not os.path.exists(probe):
        probe = os.path.dirname(probe)
    if not os.path.isdir(probe):
        raise CodegenError(f"{probe}: is a file where a folder of the output path should be")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise CodegenError(f"{probe}: output folder is not writable")
    return target


def write_folder(target: str, files: Union[Mapping[str, Union[str, bytes]], Callable[[str], None]],
                 model: Optional[str] = None, force: bool = False) -> str:
    """Replace folder ``target`` by one holding ``files`` (name -> content), atomically.

    ``files`` may also be a callable that fills a given temporary folder.
    With ``model`` given, an existing non-empty target is replaced only if it
    holds that model's earlier output (its ``design.json`` says so), unless
    ``force``. Returns the absolute target path.

    Raises
    ------
    CodegenError
        If the target is a file, holds foreign files or another model's output,
        its parent is not writable, or writing fails.
    """
    target = _check_target(target, model, force)
    parent = os.path.dirname(target)
    try:
        os.makedirs(parent, exist_ok=True)
    except OSError as exc:
        raise CodegenError(f"{parent}: cannot create output folder: {exc.strerror}") from None
    base = os.path.basename(target)
    try:
        tmp = tempfile.mkdtemp(prefix=f".{base}.tmp-", dir=parent)
    except OSError as exc:  # e.g. /proc or a read-only file system, where os.access says yes to root
        raise CodegenError(f"{parent}: output folder is not writable ({exc.strerror})") from None
    old = None
    try:
        if callable(files):
            files(tmp)
        else:
            for rel, content in sorted(files.items()):
                path = os.path.join(tmp, rel)
                os.makedirs(os.path.dirname(path), exist_ok=True)
                mode = "wb" if isinstance(content, bytes) else "w"
                with open(path, mode, **({} if mode == "wb" else {"encoding": "utf-8", "newline": "\n"})) as fh:
                    fh.write(content)
        os.chmod(tmp, 0o755)
        if os.path.isdir(target):
            old = tempfile.mkdtemp(prefix=f".{base}.old-", dir=parent)
            os.rmdir(old)
            os.rename(target, old)
        os.rename(tmp, target)
        tmp = None
    except BaseException as exc:  # OSError, or SIGINT (KeyboardInterrupt) between the two renames
        if old is not None and not os.path.exists(target):
            os.rename(old, target)
            old = None
        if isinstance(exc, OSError):
            raise CodegenError(f"{target}: writing the output failed: {exc.strerror or exc}") from None
        raise
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    return target
