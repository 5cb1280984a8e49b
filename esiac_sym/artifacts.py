"""Writing output folders atomically, comparing them with what a run makes, and the records' provenance.

Folders (:func:`write_folder`): built in a temporary sibling, then swapped in.
A failure (or SIGINT) at any point leaves the previous folder as it was; the
swap itself is two ``os.rename`` calls on one file system. The folder's marker
(``design.json``, ``report.json``) lists the files written, and a folder that
holds anything else is never replaced: the tool deletes only files it wrote.

Freshness (:func:`compare_files`): the files are written with the digits of
:mod:`esiac_sym.numbers`, so two machines write the same bytes unless a value
lies within one unit of the last kept digit of a rounding boundary; the check
(:func:`compare_numbers`) tells such a flip from a real change, and a record's
provenance (:func:`provenance`) from its results.
"""

from __future__ import annotations

import contextlib
import fnmatch
import json
import math
import os
import re
import shutil
import signal
import sys
import tempfile
import threading
from typing import Callable, Dict, Iterable, Mapping, Optional, Sequence, Set, Tuple, Union

from .errors import CodegenError
from .numbers import DIAGNOSTIC_DIGITS, EXACT_DIGITS

__all__ = ["write_folder", "check_folder", "dumps_json", "MARKER", "compare_numbers", "compare_texts", "compare_files",
           "read_folder", "available_cores", "provenance", "PROVENANCE_KEYS"]

#: Top-level keys of a JSON record that say what made it (library releases), not what it found. The freshness
#: check compares them as provenance: a difference there alone is no change of the results (it is named beside
#: the differences of the results, as their likely cause).
PROVENANCE_KEYS = ("provenance", "tool")
#: The distributions whose releases decide what the records hold, in this order (the optional ones when installed).
PROVENANCE_DISTRIBUTIONS = ("casadi", "numpy", "scipy", "control", "matplotlib", "adam-robotics", "mujoco", "dask",
                            "distributed")


def provenance() -> dict:
    """What made a record: the releases of esiac_sym and of the libraries its numbers depend on.

    Only what the pinned environment (``constraints.txt``) fixes, so that a committed record is the
    same on any machine made from the pins: no host, no date, no Python patch release.
    """
    from importlib import metadata

    from .version import __version__

    packages = {"esiac_sym": __version__}
    for dist in PROVENANCE_DISTRIBUTIONS:
        try:
            packages[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            continue
    return {"packages": packages,
            "environment": "the releases constraints.txt pins (pip install -e '.[test]' -c constraints.txt)"}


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


def read_folder(folder: str, skip: Tuple[str, ...] = (), keep: Sequence[str] = ()) -> Dict[str, bytes]:
    """Every file under ``folder`` (relative name -> bytes), hidden files, ``skip`` names and top-level folders
    matching ``keep`` (nested outputs, see :func:`write_folder`) left out."""
    out: Dict[str, bytes] = {}
    for root, dirs, files in os.walk(folder):
        top = os.path.samefile(root, folder)
        dirs[:] = sorted(d for d in dirs if not d.startswith(".") and not (top and _kept(d, keep)))
        for f in sorted(files):
            rel = os.path.relpath(os.path.join(root, f), folder)
            if f.startswith(".") or f in skip:
                continue
            with open(os.path.join(root, f), "rb") as fh:
                out[rel.replace(os.sep, "/")] = fh.read()
    return out


def compare_files(new: Mapping[str, Union[str, bytes]], folder: str, skip: Tuple[str, ...] = (),
                  keep: Sequence[str] = ()) -> list:
    """What differs between the files a run would write (``new``) and ``folder``, rounding apart.

    Missing and extra files, text outside float literals, JSON structure,
    strings and integers must be identical; floats may differ by rounding at
    the digits they are written with (:func:`compare_numbers`); figures may
    differ in antialiased pixels only. A JSON record's provenance
    (:data:`PROVENANCE_KEYS`: the library releases that made it) is not a
    result: it is named beside the differences of a file, as their likely
    cause, and is no difference on its own. Returns one line per difference,
    ``"name: what"`` with ``name`` relative to ``folder`` (empty for the folder
    itself), empty when ``folder`` is current.
    """
    if not os.path.isdir(folder):
        return [": does not exist"]  # the folder itself (each entry is "relative name: what")
    old = read_folder(folder, skip, keep)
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
            diffs = [f"{k}: {d.lstrip('/')}" for d in compare_numbers(_results(ja), _results(jb))][:5]
            if diffs and _made_by(ja) != _made_by(jb):
                diffs.append(f"{k}: provenance: made with {_made_by(ja)}, now {_made_by(jb)} (the pinned environment "
                             "is pip install -e '.[test]' -c constraints.txt)")
            out += diffs
        else:
            out += compare_texts(ta, tb, k)
    return out


def _results(record):
    """A JSON record without its provenance (:data:`PROVENANCE_KEYS`)."""
    return {k: v for k, v in record.items() if k not in PROVENANCE_KEYS} if isinstance(record, dict) else record


def _made_by(record) -> str:
    """The releases a record names in its provenance, as ``"name version, ..."`` (empty when none)."""
    if not isinstance(record, dict):
        return ""
    found: dict = {}
    for key in PROVENANCE_KEYS:
        v = record.get(key)
        if isinstance(v, dict):
            found.update(v.get("packages", v) if isinstance(v.get("packages", v), dict) else {})
    return ", ".join(f"{k} {v}" for k, v in sorted(found.items()) if isinstance(v, str)) or "no provenance"


def dumps_json(obj) -> str:
    """Deterministic JSON: sorted keys, 2-space indent, trailing newline."""
    return json.dumps(obj, indent=2, sort_keys=True, allow_nan=True) + "\n"


#: The file that marks a folder as esiac_sym output: the JSON record that names its model (``"model"``),
#: lists every file written into the folder (``"files"``, sorted relative names, itself included) and,
#: optionally, what the folder's own generated build writes into it (``"build_products"``).
#: ``generated/<name>/`` has the design record; a report folder passes ``marker="report.json"``.
MARKER = "design.json"

#: Why an entry of an existing folder is not the tool's, per state of the folder's marker.
_WHY = {"listed": "not listed in its {marker}", "legacy": "not a file esiac_sym writes there",
        "none": "the folder has no {marker}", "invalid": "its {marker} is not an esiac_sym record"}


def _owner(folder: str, marker: str) -> Tuple[str, Optional[dict]]:
    """The state of ``folder``'s marker and its record: ``("listed"|"legacy"|"none"|"invalid", record)``."""
    path = os.path.join(folder, marker)
    if not os.path.lexists(path):
        return "none", None
    try:
        if os.path.islink(path):
            raise ValueError("a symbolic link")
        with open(path, encoding="utf-8") as fh:
            record = json.load(fh)
    except (OSError, ValueError):
        return "invalid", None
    if not isinstance(record, dict) or not isinstance(record.get("model", ""), str):
        return "invalid", None
    files = record.get("files")
    if files is None:
        return "legacy", record
    for names in (files, record.get("build_products", [])):
        if not isinstance(names, list) or not all(isinstance(f, str) for f in names):
            return "invalid", None
    return "listed", record


def _kept(name: str, keep: Sequence[str]) -> bool:
    return any(fnmatch.fnmatchcase(name, pat) for pat in keep)


def _first_foreign(folder: str, owned: Set[str], keep: Sequence[str] = ()) -> Optional[str]:
    """The first entry under ``folder`` (sorted, hidden ones included) that is not an ``owned`` regular file.

    A symbolic link, a special file, or a folder that holds no owned file is foreign
    as a whole (named with a trailing ``/`` for a folder). Top-level folders matching ``keep``
    (nested outputs, carried over by :func:`write_folder`) are not looked at.
    """
    needed = {"/".join(f.split("/")[:i]) for f in owned for i in range(1, f.count("/") + 1)}

    def walk(rel_dir: str) -> Optional[str]:
        with os.scandir(os.path.join(folder, rel_dir) if rel_dir else folder) as it:
            entries = sorted(it, key=lambda e: e.name)
        for e in entries:
            rel = f"{rel_dir}/{e.name}" if rel_dir else e.name
            if not rel_dir and e.is_dir(follow_symlinks=False) and _kept(e.name, keep):
                continue
            if e.is_symlink():
                return rel
            if e.is_dir():
                found = walk(rel) if rel in needed else rel + "/"
                if found:
                    return found
            elif not e.is_file() or rel not in owned:
                return rel
        return None

    return walk("")


def _unremovable(folder: str) -> Optional[str]:
    """A folder under ``folder`` (itself included) whose entries this process could not delete, else None."""
    for root, dirs, _files in os.walk(folder):
        if not os.access(root, os.W_OK | os.X_OK):
            return root
        dirs.sort()
    return None


def _check_existing(folder: str, shown: str, names: Optional[Sequence[str]], model: Optional[str], force: bool,
                    marker: str, legacy: Optional[Callable[[dict], Iterable[str]]], keep: Sequence[str] = ()) -> None:
    """Raise unless the existing ``folder`` (shown to the user as ``shown``) may be replaced."""
    try:
        if not os.listdir(folder):
            return  # nothing to lose
        state, record = _owner(folder, marker)
        if state == "listed":
            owned = set(record["files"]) | set(record.get("build_products", [])) | {marker}
        elif state == "legacy":  # an earlier version's folder: its marker lists no files
            owned = set(names or ()) | set(legacy(record) if legacy else ()) | {marker}
        else:
            owned = set()
        foreign = _first_foreign(folder, owned, keep)
    except OSError as exc:
        raise CodegenError(f"{shown}: cannot read the existing output folder: {exc.strerror or exc}") from None
    if foreign is not None:
        raise CodegenError(
            f"{shown}: holds {foreign}, which esiac_sym did not write ({_WHY[state].format(marker=marker)}); "
            f"refusing to replace the folder, since esiac_sym never deletes files it did not write "
            f"(move {foreign} away, or write elsewhere)"
        )
    owner = str(record.get("model", "")) if record else ""
    if model is not None and owner and owner != model and not force:
        raise CodegenError(
            f"{shown}: output folder holds the output of model {owner!r}, not {model!r}; "
            "refusing to replace it (choose another output folder, or --force)"
        )
    stuck = _unremovable(folder)
    if stuck is not None:
        rel = os.path.relpath(stuck, folder)
        raise CodegenError(f"{shown if rel == '.' else os.path.join(shown, rel)}: folder not writable, so the "
                           f"previous output in {shown} could not be removed; refusing to replace it")


def _check_target(target: str, names: Optional[Sequence[str]] = None, model: Optional[str] = None,
                  force: bool = False, marker: str = MARKER,
                  legacy: Optional[Callable[[dict], Iterable[str]]] = None,
                  keep: Sequence[str] = ()) -> Tuple[str, str]:
    """``(shown, real)``: the target as given (absolute) and the folder it resolves to; raise if it may not be
    written."""
    shown = os.path.abspath(target)
    real = os.path.realpath(shown)  # a symbolic link is followed: the folder it points to is replaced
    if os.path.lexists(real) and not os.path.isdir(real):
        raise CodegenError(f"{shown}: exists and is not a folder; will not replace it")
    if os.path.isdir(real):
        _check_existing(real, shown, names, model, force, marker, legacy, keep)
    probe = os.path.dirname(real)
    while not os.path.exists(probe):
        probe = os.path.dirname(probe)
    if not os.path.isdir(probe):
        raise CodegenError(f"{probe}: is a file where a folder of the output path should be")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise CodegenError(f"{probe}: output folder is not writable")
    return shown, real


def check_folder(target: str, names: Optional[Sequence[str]] = None, model: Optional[str] = None,
                 force: bool = False, marker: str = MARKER,
                 legacy: Optional[Callable[[dict], Iterable[str]]] = None, keep: Sequence[str] = ()) -> str:
    """Raise :class:`CodegenError` now if :func:`write_folder` would refuse ``target`` (same parameters).

    For a check before a long computation; ``write_folder`` checks again. Returns
    the absolute target path.
    """
    return _check_target(target, names, model, force, marker, legacy, keep)[0]


def _listing(folder: str) -> list:
    """Every non-folder entry under ``folder``, as sorted relative names with ``/``."""
    out = []
    for root, dirs, files in os.walk(folder):
        dirs.sort()
        rel = os.path.relpath(root, folder)
        out += [f if rel == "." else f"{rel}/{f}".replace(os.sep, "/") for f in files]
        out += [f"{rel}/{d}".replace(os.sep, "/") if rel != "." else d for d in dirs
                if os.path.islink(os.path.join(root, d))]
    return sorted(out)


def _check_record(folder: str, shown: str, written: list, marker: str) -> None:
    """The marker, when written, must list exactly the files written (else later runs could not tell them)."""
    if marker not in written:
        return
    with open(os.path.join(folder, marker), encoding="utf-8") as fh:
        try:
            listed = json.load(fh).get("files")
        except (ValueError, AttributeError):
            listed = None
    if listed != written:
        raise CodegenError(f"{shown}: the {marker} written lists {listed!r} but the files written are {written!r}")


def _remove(path: Optional[str]) -> Optional[str]:
    """Delete the folder tree ``path`` (made by this module); the reason when it cannot be, else None.

    A folder inside without write permission is made writable and the removal tried again.
    """
    if path is None or not os.path.lexists(path):
        return None
    try:
        shutil.rmtree(path)
        return None
    except OSError:
        pass
    for root, dirs, _files in os.walk(path):
        for d in dirs + ["."]:
            p = os.path.join(root, d)
            if not os.path.islink(p):
                try:
                    os.chmod(p, 0o700)
                except OSError:
                    pass  # the second attempt reports what is left
    try:
        shutil.rmtree(path)
        return None
    except OSError as exc:
        return exc.strerror or str(exc)


@contextlib.contextmanager
def _sigint_held():
    """Hold SIGINT until the block ends (main thread; a no-op elsewhere): renames and clean-up run to the end."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    got: list = []
    prev = signal.getsignal(signal.SIGINT)
    if prev is None:  # installed from C: cannot be restored from Python
        yield
        return
    signal.signal(signal.SIGINT, lambda signum, frame: got.append(frame))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, prev)
        if got and sys.exc_info()[0] is None:
            if callable(prev):
                prev(signal.SIGINT, got[0])
            elif prev == signal.SIG_DFL:  # pragma: no cover - Python installs its own handler
                os.kill(os.getpid(), signal.SIGINT)


def write_folder(target: str,
                 files: Union[Mapping[str, Union[str, bytes, Callable[[str], None]]], Callable[[str], None]],
                 model: Optional[str] = None, force: bool = False, marker: str = MARKER,
                 legacy: Optional[Callable[[dict], Iterable[str]]] = None, keep: Sequence[str] = ()) -> str:
    """Replace folder ``target`` by one holding ``files`` (name -> content), atomically.

    A content may be a callable that writes the file at the path it is given (a file
    too big to hold in memory). ``files`` may also be a callable that fills a given
    temporary folder. The
    new folder is built in a temporary sibling ``.<name>.tmp-*``; the previous
    one is renamed to ``.<name>.old-*``, the new one renamed into place, and
    the old one deleted. Any failure, or SIGINT, before the second rename
    leaves the previous folder as it was (renamed back); SIGINT during the
    renames and the clean-up is held until they are done. No ``.tmp-*`` or
    ``.old-*`` is left: if one cannot be deleted (a folder without write
    permission is made writable first) the error names it.

    Ownership: the tool deletes only files it wrote. The folder's ``marker``
    (a JSON record) lists every file written (``"files"``) and may list what
    the folder's own generated build writes into it (``"build_products"``:
    what the generated Makefile's ``make clean`` deletes); when ``files``
    contains the marker, its ``"files"`` must equal the files written. An
    existing ``target`` is replaced only when it is empty, or every entry in
    it, hidden ones such as ``.git`` included, is a regular file its marker
    lists; a folder without a marker holds nothing the tool wrote. A marker
    without a list (written before markers listed their files) vouches for
    the names written now and the names ``legacy(record)`` gives (what the
    earlier version wrote there); anything else is refused, naming the first
    such entry. With ``model`` given, a folder whose marker names another
    model is replaced only with ``force``; ``force`` never deletes a file the
    tool did not write.

    Nested outputs: top-level folders of the previous ``target`` whose names match a pattern of ``keep``
    (``fnmatch``, e.g. ``"campaign_*"``: outputs written on their own into the folder) are not the
    folder's files: they are moved into the new folder unchanged.

    Symbolic links: a ``target`` that is a symbolic link (or lies below one)
    is followed: the temporary sibling is made next to the folder the link
    points to, that folder is replaced, and the link is kept.

    Returns the absolute ``target`` path (as given, not resolved).

    Raises
    ------
    CodegenError
        If the target is a file, holds files the tool did not write or another
        model's output, cannot be written or its previous output removed, or
        writing fails.
    """
    names = None if callable(files) else sorted(files)
    shown, real = _check_target(target, names, model, force, marker, legacy, keep)
    parent, base = os.path.split(real)
    try:
        os.makedirs(parent, exist_ok=True)
    except OSError as exc:
        raise CodegenError(f"{parent}: cannot create output folder: {exc.strerror}") from None
    tmp = None
    try:
        with _sigint_held():  # SIGINT arrives before the folder exists or once its name is known
            try:
                tmp = tempfile.mkdtemp(prefix=f".{base}.tmp-", dir=parent)
            except OSError as exc:  # e.g. /proc or a read-only file system, where os.access says yes to root
                raise CodegenError(f"{parent}: output folder is not writable ({exc.strerror})") from None
        if callable(files):
            files(tmp)
        else:
            for rel, content in sorted(files.items()):
                path = os.path.join(tmp, rel)
                os.makedirs(os.path.dirname(path), exist_ok=True)
                if callable(content):  # a file too big to hold in memory: the callable writes it at path
                    content(path)
                    continue
                mode = "wb" if isinstance(content, bytes) else "w"
                with open(path, mode, **({} if mode == "wb" else {"encoding": "utf-8", "newline": "\n"})) as fh:
                    fh.write(content)
        written = _listing(tmp)
        _check_record(tmp, shown, written, marker)
        os.chmod(tmp, 0o755)
        with _sigint_held():
            _swap(tmp, real, shown, written, model, force, marker, legacy, keep)
            tmp = None
    except BaseException as exc:  # noqa: BLE001 - anything, SIGINT included: the temporary folder goes
        with _sigint_held():
            reason = _remove(tmp)
        _raise_failure(exc, shown, reason and f"the temporary folder {tmp} could not be removed ({reason})")
    return shown


def _raise_failure(exc: BaseException, shown: str, left: Optional[str] = None) -> None:
    """Re-raise ``exc`` (an OSError as a CodegenError); ``left`` says what was left behind."""
    if not left and not isinstance(exc, OSError):
        raise exc
    msg = str(exc) if isinstance(exc, CodegenError) else \
        f"{shown}: writing the output failed: {getattr(exc, 'strerror', None) or exc or type(exc).__name__}"
    if left:
        msg += f"; {left}: remove it by hand"
    raise CodegenError(msg) from (None if isinstance(exc, (OSError, CodegenError)) else exc)


def _swap(tmp: str, real: str, shown: str, written: list, model: Optional[str], force: bool, marker: str,
          legacy, keep: Sequence[str] = ()) -> None:
    """Move the previous folder aside, check it again, move ``tmp`` into place, delete the previous one.

    On a failure before ``tmp`` is in place the previous folder is moved back;
    ``tmp`` is the caller's to remove.
    """
    parent, base = os.path.split(real)
    old, moved = None, []
    try:
        if os.path.isdir(real):
            old = tempfile.mkdtemp(prefix=f".{base}.old-", dir=parent)
            os.rmdir(old)
            os.rename(real, old)
            # again, on a folder only this process knows by name: nothing can be added to it any more
            _check_existing(old, shown, written, model, force, marker, legacy, keep)
            for name in sorted(os.listdir(old)):  # nested outputs move into the new folder
                if _kept(name, keep) and os.path.isdir(os.path.join(old, name)) and \
                        not os.path.islink(os.path.join(old, name)) and not os.path.lexists(os.path.join(tmp, name)):
                    os.rename(os.path.join(old, name), os.path.join(tmp, name))
                    moved.append(name)
        os.rename(tmp, real)
    except BaseException as exc:  # noqa: BLE001 - OSError, a refusal, or SIGINT from inside a rename
        left = None
        for name in moved:  # back where they were
            try:
                os.rename(os.path.join(tmp, name), os.path.join(old, name))
            except OSError as err:
                left = f"{name}, moved to {tmp}, could not be moved back ({err.strerror})"
        if old is not None and os.path.lexists(old):
            try:
                os.rename(old, real)
            except OSError as err:
                left = f"the previous output, moved aside to {old}, could not be moved back ({err.strerror})"
        _raise_failure(exc, shown, left)  # the caller removes tmp
    reason = _remove(old)
    if reason:
        raise CodegenError(f"{shown}: written, but the previous output, moved aside to {old}, could not be removed "
                           f"({reason}): remove it by hand")


def available_cores() -> int:
    """Cores this process may run on (its CPU affinity; ``os.cpu_count()`` where that is not known)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        return os.cpu_count() or 1
