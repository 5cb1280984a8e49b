"""The template files and their one renderer (esiac_sym.codegen.render).

The bytes the templates render are held by the README's main job (tests/e2e/test_readme.py: every committed
generated/ and reports/ file, byte for byte) and by the builds of the generated folders; here: the table
lists every template, the renderer refuses a missing or an unused value, leaves C's own characters alone,
and a template that is C without the model's headers compiles as C.
"""

from __future__ import annotations

import shutil
import subprocess
from importlib import resources

import pytest

from esiac_sym.codegen import render as r
from esiac_sym.errors import CodegenError

TEMPLATE_DIR = resources.files("esiac_sym.codegen").joinpath("templates")


def test_the_table_lists_every_template_file_and_nothing_else():
    files = sorted(p.name for p in TEMPLATE_DIR.iterdir() if p.is_file())
    assert files == sorted(r.TEMPLATES), (files, sorted(r.TEMPLATES))
    for name, (output, module) in r.TEMPLATES.items():
        assert output and module.split(".")[0] in ("codegen", "verify"), name


def test_every_placeholder_needs_a_value_and_every_value_a_placeholder():
    with pytest.raises(CodegenError, match=r"template sincosf\.c: no value for @\{fn\}"):
        r.render("sincosf.c")
    with pytest.raises(CodegenError, match=r"template sincosf\.c: no placeholder for stray"):
        r.render("sincosf.c", fn="f", stray=1)
    with pytest.raises(CodegenError, match="no template 'nope.c'"):
        r.render("nope.c")


def test_c_make_and_xml_characters_pass_through():
    text = r.render("Makefile", n="m", cflags="-O2", rt_rule="", objs="m.o", headers="m.h")
    assert "$(CC) $(CPPFLAGS) $(CFLAGS) -c -o m.o m.c" in text and "@{" not in text
    cm = r.render("CMakeLists.txt", n="m", runtime_source="", warn="-Wall")
    assert "${CMAKE_CURRENT_SOURCE_DIR}" in cm
    assert r._Template("a@b @@{x} @{x}").substitute(x="1") == "a@b @{x} 1"  # '@@' is a literal '@'


@pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")
def test_the_self_contained_c_template_compiles_as_c(tmp_path):
    src = tmp_path / "sincosf.c"
    src.write_text("#include <math.h>\n" + r.render("sincosf.c", fn="t_sincosf")
                   + "void t_use(float x, float* s, float* c) { t_sincosf(x, s, c); }\n")
    p = subprocess.run(["gcc", "-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-Wdouble-promotion",
                        "-c", str(src), "-o", str(tmp_path / "s.o")], capture_output=True, text=True)
    assert p.returncode == 0 and not p.stderr, p.stderr
