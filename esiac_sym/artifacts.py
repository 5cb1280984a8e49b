"""Writing output folders atomically: build in a temporary sibling, then swap it in.

A failure (or SIGINT) at any point leaves the previous folder as it was; the
swap itself is two ``os.rename`` calls on one file system.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from typing import Callable, Mapping, Optional, Union

from .errors import CodegenError

__all__ = ["write_folder", "dumps_json", "MARKER"]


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
