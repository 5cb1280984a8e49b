"""Every public name of ``esiac_sym`` has a numpydoc docstring, and its examples run.

In the spirit of python-control's ``control/tests/docstrings_test.py``: for
each name in ``esiac_sym.__all__``

* a docstring exists and starts with a one-line summary;
* for a function or class, every parameter of its signature (a class: of its
  constructor; ``self`` skipped) is named in the ``Parameters`` section, as a
  line ``name : type`` or ``name1, name2 : type``; a ``*args`` or ``**kwargs``
  needs no entry there but must be mentioned somewhere in the docstring;
* a function whose return annotation is not ``None`` has a ``Returns`` section;
* a function (or a class's ``__init__``/``__post_init__``) that itself raises
  one of the package's errors (:mod:`esiac_sym.errors`) names it under ``Raises``;
* the main entry points have an ``Examples`` section;
* exceptions need only a summary and a sentence on when they are raised, data
  (``__version__``, the ``library`` module) only a summary.

Then every example of those docstrings (and of the module ``esiac_sym.library``)
runs under :mod:`doctest` in a temporary working directory. The checker is run
on planted, badly documented functions, so it cannot pass vacuously.
"""

from __future__ import annotations

import ast
import dataclasses
import doctest
import inspect
import re
import sys
import textwrap
import types
from typing import Optional

import esiac_sym as es
from esiac_sym import errors

#: The main entry points: their docstrings must have an ``Examples`` section.
ENTRY_POINTS = ("load_model_file", "linearize", "design", "simulate", "verify_design", "analyse_estimator",
                "tune_mes", "to_control", "System", "Design", "Scenario", "Campaign", "library")

#: The package's own errors, by name (a ``raise`` of one of them needs a ``Raises`` entry).
PACKAGE_ERRORS = tuple(errors.__all__)

_HEADER = re.compile(r"^\s*-{3,}\s*$")
#: A parameter line of a numpydoc ``Parameters`` section: ``name : type`` or ``name1, name2 : type``.
_PARAM_LINE = re.compile(r"^(\*{0,2}[A-Za-z_]\w*(?:\s*,\s*\*{0,2}[A-Za-z_]\w*)*)\s+:(?:\s.*)?$")


def sections(doc: str) -> dict:
    """The numpydoc sections of a (cleaned) docstring: title -> its lines; ``""`` holds the text before the first."""
    lines = inspect.cleandoc(doc).splitlines()
    out, title, body = {}, "", []
    i = 0
    while i < len(lines):
        if i + 1 < len(lines) and lines[i].strip() and _HEADER.match(lines[i + 1]) \
                and len(lines[i + 1].strip()) >= len(lines[i].strip()) - 1:
            out[title] = body
            title, body = lines[i].strip(), []
            i += 2
            continue
        body.append(lines[i])
        i += 1
    out[title] = body
    return out


def documented_parameters(doc: str) -> set:
    """The names a ``Parameters`` (or ``Other Parameters``) section documents, leading stars removed."""
    names = set()
    for title in ("Parameters", "Other Parameters"):
        for line in sections(doc).get(title, ()):
            if line[:1].isspace():  # a description line
                continue
            m = _PARAM_LINE.match(line.rstrip())
            if m:
                names.update(n.strip().lstrip("*") for n in m.group(1).split(","))
    return names


def _function_raises(fn) -> set:
    """The package's errors that ``fn``'s own body raises (``raise ModelError(...)``, not those of its callees)."""
    try:
        src = textwrap.dedent(inspect.getsource(fn))
    except (OSError, TypeError):
        return set()
    found = set()
    for node in ast.walk(ast.parse(src)):
        if isinstance(node, ast.Raise) and node.exc is not None:
            exc = node.exc.func if isinstance(node.exc, ast.Call) else node.exc
            name = exc.attr if isinstance(exc, ast.Attribute) else getattr(exc, "id", None)
            if name in PACKAGE_ERRORS:
                found.add(name)
    return found


def _returns_something(fn) -> bool:
    """Whether ``fn`` returns a value: by its return annotation, else by a ``return <value>`` in its body."""
    ann = inspect.signature(fn).return_annotation
    if ann is not inspect.Signature.empty:
        return ann not in (None, "None", type(None))
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(fn)))
    except (OSError, TypeError):
        return False
    return any(isinstance(n, ast.Return) and n.value is not None for n in ast.walk(tree))


def check_docstring(obj, name: str, doc: Optional[str] = None, examples: bool = False) -> list:
    """What is missing from the docstring of ``obj`` (published as ``name``): one message per problem.

    ``doc`` overrides the docstring (for data, whose docstring is in its module's source);
    ``examples`` requires an ``Examples`` section.
    """
    if doc is None:
        doc = obj.__doc__ if isinstance(obj, (type, types.ModuleType)) or callable(obj) else None
        if dataclasses.is_dataclass(obj) and doc and doc.startswith(obj.__name__ + "("):
            doc = None  # what @dataclass writes when the class has no docstring
    if not doc or not doc.strip():
        return [f"{name}: no docstring"]
    problems = []
    secs = sections(doc)
    intro = secs.get("", [])
    if not intro or not intro[0].strip():
        problems.append(f"{name}: the docstring does not start with a summary line")
    elif len(intro) > 1 and intro[1].strip():
        problems.append(f"{name}: the summary is not one line (no blank line after its first)")
    if examples and not any(">>>" in ln for ln in secs.get("Examples", ())):
        problems.append(f"{name}: no Examples section with a doctest (>>>)")
    if isinstance(obj, type) and issubclass(obj, BaseException):
        if not re.search(r"\braised?\b", doc, re.IGNORECASE):
            problems.append(f"{name}: the exception does not say when it is raised")
        return problems
    if not (inspect.isclass(obj) or inspect.isfunction(obj) or inspect.ismethod(obj)):
        return problems
    try:
        sig = inspect.signature(obj)
    except (TypeError, ValueError):
        return problems + [f"{name}: no signature to check"]
    documented = documented_parameters(doc)
    for p in sig.parameters.values():
        if p.name in ("self", "cls"):
            continue
        if p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
            star = "*" if p.kind is p.VAR_POSITIONAL else "**"
            if p.name not in documented and star + p.name not in doc:
                problems.append(f"{name}: {star}{p.name} is not mentioned in the docstring")
            continue
        if p.name not in documented:
            problems.append(f"{name}: parameter {p.name!r} is not in the Parameters section")
    for extra in sorted(documented - set(sig.parameters)):
        if not any(p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD) for p in sig.parameters.values()):
            problems.append(f"{name}: the Parameters section names {extra!r}, which is not a parameter")
    if inspect.isclass(obj):
        raisers = [getattr(obj, m) for m in ("__init__", "__post_init__") if m in vars(obj)]
    else:
        raisers = [obj]
        if _returns_something(obj) and "Returns" not in secs and "Yields" not in secs:
            problems.append(f"{name}: returns a value but has no Returns section")
    raised = set().union(*(_function_raises(f) for f in raisers)) if raisers else set()
    listed = " ".join(secs.get("Raises", ()))
    for err in sorted(raised):
        if not re.search(rf"\b{err}\b", listed):
            problems.append(f"{name}: raises {err} but its Raises section does not name it")
    return problems


def data_docstring(name: str):
    """The docstring of a module-level constant: the string literal right after its assignment, in the module
    that defines it (``esiac_sym.version`` for ``__version__``)."""
    for mod_name, mod in sorted(sys.modules.items()):
        ours = mod_name == "esiac_sym" or mod_name.startswith("esiac_sym.")
        if not ours or name not in getattr(mod, "__all__", ()):
            continue
        try:
            tree = ast.parse(inspect.getsource(mod))
        except (OSError, TypeError):
            continue
        body = tree.body
        for node, after in zip(body, body[1:]):
            targets = node.targets if isinstance(node, ast.Assign) else [getattr(node, "target", None)]
            if any(isinstance(t, ast.Name) and t.id == name for t in targets) and isinstance(after, ast.Expr) \
                    and isinstance(after.value, ast.Constant) and isinstance(after.value.value, str):
                return after.value.value
    return None


def public_problems() -> list:
    """Every problem :func:`check_docstring` finds in ``esiac_sym.__all__``."""
    problems = []
    for name in es.__all__:
        obj = getattr(es, name)
        is_data = not (inspect.isclass(obj) or inspect.isroutine(obj) or inspect.ismodule(obj))
        doc = data_docstring(name) if is_data else None
        if is_data and doc is None:
            problems.append(f"{name}: no docstring (a string literal after its assignment)")
            continue
        problems += check_docstring(obj, name, doc=doc, examples=name in ENTRY_POINTS)
    return problems


def test_public_names_are_documented():
    assert len(es.__all__) == 81  # issue 28 added Parameters, PhysicalParameters and tune_over_prior
    problems = public_problems()
    assert problems == [], f"{len(problems)} docstring problem(s):\n" + "\n".join(problems)


def test_entry_points_are_public():
    assert set(ENTRY_POINTS) <= set(es.__all__)


# --- the checker can fail ------------------------------------------------------------------------------------------

def _planted_undocumented(system, order, *extra, **options):
    """Do something with a system.

    Parameters
    ----------
    system : System
        The system.

    Returns
    -------
    float
        A number.
    """
    return 1.0


def _planted_no_returns(a, b):
    """Add two numbers.

    Parameters
    ----------
    a, b : float
        The numbers.
    """
    return a + b


def _planted_raises(path):
    """Read a model.

    Parameters
    ----------
    path : str
        A path.
    """
    if not path:
        raise errors.ModelError("no path")


def _planted_stale(width):
    """Draw a box.

    Parameters
    ----------
    width : float
        Its width.
    height : float
        A parameter the function no longer has.
    """


class _PlantedError(errors.EsiacError):
    """Something went wrong."""


@dataclasses.dataclass(frozen=True)
class _PlantedRecord:
    name: str
    value: float = 0.0


def test_checker_reports_an_undocumented_parameter():
    problems = check_docstring(_planted_undocumented, "planted")
    assert problems == ["planted: parameter 'order' is not in the Parameters section",
                        "planted: *extra is not mentioned in the docstring",
                        "planted: **options is not mentioned in the docstring"]
    # what the check asks for, once given, silences it
    fixed = _planted_undocumented.__doc__.replace("        The system.\n", "        The system.\n    order : int\n"
                                                  "        The order; *extra and **options are passed on.\n")
    assert check_docstring(_planted_undocumented, "planted", doc=fixed) == []


def test_checker_reports_the_other_gaps():
    assert check_docstring(_planted_no_returns, "p2") == ["p2: returns a value but has no Returns section"]
    assert check_docstring(_planted_raises, "p3") == ["p3: raises ModelError but its Raises section does not name it"]
    assert check_docstring(_planted_no_returns, "p4", doc="no summary\ncontinued") == [
        "p4: the summary is not one line (no blank line after its first)",
        "p4: parameter 'a' is not in the Parameters section", "p4: parameter 'b' is not in the Parameters section",
        "p4: returns a value but has no Returns section"]
    assert check_docstring(len, "p5", doc="") == ["p5: no docstring"]
    assert "p6: no Examples section with a doctest (>>>)" in check_docstring(_planted_raises, "p6", examples=True)
    assert check_docstring(_planted_stale, "p7") == [
        "p7: the Parameters section names 'height', which is not a parameter"]
    assert check_docstring(_PlantedError, "p8") == ["p8: the exception does not say when it is raised"]
    assert check_docstring(_PlantedRecord, "p9") == ["p9: no docstring"]  # not the dataclass's own signature line
    assert data_docstring("no_such_constant") is None


def test_checker_reads_numpydoc_sections():
    doc = """Summary.

    Parameters
    ----------
    a, *b : int
        Two.
    c : float, optional
        Three; ``d : e`` in a description is not a parameter.
    e : tuple
    g
        No type: not a parameter line.
    Other Parameters
    ----------------
    f : str
        Six.

    Returns
    -------
    h : float
        A return value, not a parameter.
    """
    assert documented_parameters(doc) == {"a", "b", "c", "e", "f"}
    assert set(sections(doc)) == {"", "Parameters", "Other Parameters", "Returns"}
    assert data_docstring("__version__").startswith("The version of esiac_sym")


# --- the examples run ----------------------------------------------------------------------------------------------

def public_doctests() -> list:
    """The doctests of every public name's docstring (a class's methods included) and of ``esiac_sym.library``."""
    finder = doctest.DocTestFinder(exclude_empty=True)
    tests, seen = [], set()
    for name in es.__all__:
        obj = getattr(es, name)
        if not (inspect.isclass(obj) or inspect.isroutine(obj) or inspect.ismodule(obj)):
            continue
        # a module: its own docstring (and those of what it defines itself, not what it imports); every example
        # imports what it uses (empty globals), as a reader would who copies it
        for t in finder.find(obj, f"esiac_sym.{name}", globs={}):
            if t.name not in seen and t.examples:
                seen.add(t.name)
                tests.append(t)
    return tests


def test_examples_run(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    tests = public_doctests()
    names = {t.name.split(".")[1] for t in tests}
    assert set(ENTRY_POINTS) <= names, f"entry points without a doctest: {sorted(set(ENTRY_POINTS) - names)}"
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    for t in tests:
        runner.run(t)
    results = runner.summarize(verbose=False)
    assert results.attempted > 100
    assert results.failed == 0, f"{results.failed} doctest example(s) failed (see the captured output)"
    assert list(tmp_path.iterdir()) == [], "an example wrote into the working directory"
