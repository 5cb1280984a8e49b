"""Text in another language from a template file of that language: the one renderer and its table.

The C sources and headers, the build files, the generated folder's README, the FMU's C glue and
``modelDescription.xml``, and the drivers the verification compiles are template files in
``codegen/templates/`` (package data), written in their own language with placeholders
``@{name}``. :func:`render` fills them in-process with the standard library's
:class:`string.Template` (a ``@`` not followed by ``{`` or ``@`` is text; ``@@`` is a literal ``@``):
every placeholder needs a value and every value given must be used, else a
:class:`~esiac_sym.errors.CodegenError` names the template and the name. Loops and conditions stay in
Python: a repeated or optional part is computed there and passed as one value.

:data:`TEMPLATES` is the one table of which template makes which output file.
"""

from __future__ import annotations

import string
from functools import lru_cache
from importlib import resources

from ..errors import CodegenError

__all__ = ["TEMPLATES", "render", "template_text", "placeholders"]

#: template file -> the file it renders (``<name>``: the model's name) and the module that renders it.
TEMPLATES = {
    "runtime.h": ("generated/<name>/<name>_esiac.h: the embedded runtime's header", "codegen.runtime"),
    "runtime.c": ("generated/<name>/<name>_esiac.c: the embedded runtime", "codegen.runtime"),
    "header.h": ("generated/<name>/<name>.h: the public header", "codegen.folder_files"),
    "header_function.h": ("generated/<name>/<name>.h, one generated function's block", "codegen.folder_files"),
    "example.c": ("generated/<name>/example_<name>.c: the example program", "codegen.folder_files"),
    "example_runtime.c": ("generated/<name>/example_<name>.c, its runtime block", "codegen.folder_files"),
    "Makefile": ("generated/<name>/Makefile: lib<name>.a and example_<name> with POSIX make", "codegen.folder_files"),
    "CMakeLists.txt": ("generated/<name>/CMakeLists.txt: the library target <name> and example_<name>",
                       "codegen.folder_files"),
    "README.md": ("generated/<name>/README.md: files, build, functions, calling convention, memory",
                  "codegen.folder_files"),
    "README_single.md": ("generated/<name>/README.md, its section on single precision (float builds)",
                         "codegen.folder_files"),
    "README_runtime.md": ("generated/<name>/README.md, its section on the runtime (a discrete MES)",
                          "codegen.folder_files"),
    "sampled_loop.c": ("esiac_sampled_loop.c of the sampled run: the runtime and the plant step over the cycles",
                       "verify.targets.sampled"),
    "mujoco_loop.c": ("esiac_mujoco_loop.c of the MuJoCo run: the runtime on MuJoCo's state", "verify.targets.mujoco"),
    "replay_driver.c": ("esiac_replay.c: the runtime replayed on recorded inputs (host and Cortex-M4F)",
                        "verify.targets.replay"),
    "pil_controller_only.c": ("controller_only.c of processor in the loop: the controller's instruction count",
                              "verify.targets.pil.measure"),
    "sincosf.c": ("generated/<name>/<name>.c (float builds): the one-reduction sine and cosine helper",
                  "codegen.c_rewrite"),
    "runtime_core_symbolic.c": ("generated/<name>/<name>_esiac.c, its step with the generated reference",
                                "codegen.runtime"),
    "runtime_core_given.c": ("generated/<name>/<name>_esiac.c, its step with the reference given at run time",
                             "codegen.runtime"),
    "eval_wrapper.c": ("generated/<name>/<name>.c, the plain-array wrapper <symbol>_eval of each function",
                       "codegen.folder_files"),
    "fmu_glue.c": ("<name>.fmu: sources/fmu_<name>.c, the FMI 2.0 co-simulation glue", "codegen.fmu"),
    "fmu_modelDescription.xml": ("<name>.fmu: modelDescription.xml", "codegen.fmu"),
    "fmu_documentation.html": ("<name>.fmu: documentation/index.html", "codegen.fmu"),
}


class _Template(string.Template):
    """``@{name}`` placeholders only (C, Make, CMake, XML and Markdown use ``$`` and ``{}`` themselves)."""

    delimiter = "@"
    pattern = r"""@(?:(?P<escaped>@)|{(?P<braced>[A-Za-z_][A-Za-z0-9_]*)}|(?P<named>(?!))|(?P<invalid>(?!)))"""


@lru_cache(maxsize=None)
def template_text(name: str) -> str:
    """The text of template ``name`` (a key of :data:`TEMPLATES`)."""
    if name not in TEMPLATES:
        raise CodegenError(f"no template {name!r} (the templates are {', '.join(sorted(TEMPLATES))})")
    return resources.files(__package__).joinpath("templates", name).read_text(encoding="utf-8")


def placeholders(name: str) -> set:
    """The names of template ``name``'s placeholders."""
    t = _Template(template_text(name))
    return {m.group("braced") for m in t.pattern.finditer(t.template) if m.group("braced")}


def render(template: str, /, **values) -> str:
    """Template ``template`` with every ``@{key}`` replaced by ``str(values[key])``.

    Raises
    ------
    CodegenError
        A placeholder without a value, or a value without a placeholder.
    """
    need = placeholders(template)
    missing, unused = sorted(need - set(values)), sorted(set(values) - need)
    if missing or unused:
        raise CodegenError(f"template {template}: " + "; ".join(
            ([f"no value for {', '.join('@{' + k + '}' for k in missing)}"] if missing else []) +
            ([f"no placeholder for {', '.join(unused)}"] if unused else [])))
    return _Template(template_text(template)).substitute(values)
