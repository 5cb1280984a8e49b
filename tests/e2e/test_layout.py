"""The package layout: one folder per pipeline stage, imports only in the direction of the data.

A syntax-tree walk of every module of ``esiac_sym/`` (imports inside functions
included, relative imports resolved) holds the rules that the stage folders'
``__init__`` docstrings state:

* ``model/`` imports nothing of the package but ``errors``;
* the design stage (``synthesis/``) does not import codegen, verify or report;
* ``codegen/`` does not import verify or report; ``verify/`` does not import
  report (verification returns data, the report stage alone renders it);
* only the ``workflow`` knows every stage; nothing imports the CLI or
  the package root;
* inside verification, a folder per concern: ``plants/`` imports nothing else of
  verification; ``targets/`` the simulation core and the plants, not the verification of
  a scenario or the campaigns; ``campaigns/`` the core, the plants and the targets;
* a private name (a leading underscore) is not used outside its module: neither
  imported (``from .x import _y``) nor read from an imported module (``x._y``);
* no folder holds more than a fifth of the package's lines in its own modules.

The checker itself is tested on planted violations, so it cannot pass vacuously.
"""

from __future__ import annotations

import ast
import os
import re

import pytest

import esiac_sym as es

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
PKG = os.path.join(ROOT, "esiac_sym")

STAGES = ("model", "synthesis", "codegen", "verify", "tuning", "report", "library", "interop", "workflow")
TOP_LEVEL = ("errors", "version", "numbers", "artifacts", "modelfile")
_BASE = {"errors", "version", "numbers", "artifacts"}
#: What each part of the package may import (besides itself and third-party packages).
ALLOWED = {
    "errors": set(),
    "version": set(),
    "numbers": set(),
    "artifacts": {"errors", "version", "numbers"},
    "model": {"errors"},
    "library": {"errors", "model"},
    "synthesis": _BASE | {"model"},
    "codegen": _BASE | {"model", "synthesis"},
    "verify": _BASE | {"model", "synthesis", "codegen"},
    "tuning": _BASE | {"model", "synthesis", "codegen", "verify"},
    "report": _BASE | {"model", "synthesis", "verify", "tuning"},
    "interop": _BASE | {"model", "synthesis", "verify"},
    "modelfile": {"errors", "model", "synthesis"},
    "workflow": _BASE | {"model", "synthesis", "codegen", "verify", "tuning", "report", "modelfile"},
}


def module_name(path: str) -> str:
    rel = os.path.relpath(path, ROOT)[:-3].split(os.sep)
    return ".".join(rel[:-1] if rel[-1] == "__init__" else rel)


def part_of(module: str) -> str:
    """The stage or top-level module a dotted name belongs to ("root" for the package itself)."""
    parts = module.split(".")
    if parts[0] in ("esiac_cli", "cli"):
        return "cli"
    if parts[0] != "esiac_sym":
        return "external"
    return "root" if len(parts) == 1 else parts[1]


def imports(source: str, module: str, is_package: bool, exists=None):
    """(line, imported module, imported names) of every import in ``source``, relative ones resolved.

    ``from pkg import name`` where ``pkg.name`` is a module counts as importing that module.
    """
    exists = exists or (lambda m: False)
    package = module if is_package else module.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name, ()) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module
            names = tuple(a.name for a in node.names)
            subs = [n for n in names if exists(f"{target}.{n}")]
            out += [(node.lineno, f"{target}.{n}", ()) for n in subs]
            rest = tuple(n for n in names if n not in subs)
            if rest or not subs:
                out.append((node.lineno, target, rest))
    return out


#: The folders inside verification and what each may import of verification (besides itself); "core" is the
#: simulation core, the modules directly in verify/.
VERIFY_ALLOWED = {
    "plants": set(),
    "core": {"plants", "targets"},
    "targets": {"core", "plants"},
    "campaigns": {"core", "plants", "targets"},
}
#: The core modules a target may not import: the verification of a scenario runs the targets, not the reverse.
VERIFY_TOP = {"esiac_sym.verify.verification"}


def verify_part(module: str) -> str:
    """``plants``, ``targets``, ``campaigns`` or ``core`` for a module of esiac_sym.verify."""
    parts = module.split(".")
    return parts[2] if len(parts) > 3 and parts[2] in VERIFY_ALLOWED else "core"


def _private_reads(source: str, module: str, is_package: bool, exists) -> list:
    """``(line, "mod._name")`` for every private attribute read from a package module the source imported."""
    tree = ast.parse(source)
    package = module if is_package else module.rpartition(".")[0]
    bound = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and (node.level or (node.module or "").startswith("esiac_sym")):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module
            for a in node.names:
                if exists(f"{target}.{a.name}"):
                    bound[a.asname or a.name] = f"{target}.{a.name}"
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("esiac_sym") and a.asname:
                    bound[a.asname] = a.name
    return [(n.lineno, f"{bound[n.value.id]}.{n.attr}") for n in ast.walk(tree)
            if isinstance(n, ast.Attribute) and isinstance(n.value, ast.Name) and n.value.id in bound
            and n.attr.startswith("_") and not n.attr.startswith("__")]


def violations(source: str, module: str, is_package: bool = False, exists=None) -> list:
    """Every import of ``module`` that breaks a layout rule, as readable lines."""
    me = part_of(module)
    found = [f"{module}:{line}: reads {name}: a private name used outside its module"
             for line, name in _private_reads(source, module, is_package, exists or (lambda m: False))]
    for line, target, names in imports(source, module, is_package, exists):
        them = part_of(target)
        where = f"{module}:{line}: imports {target}"
        private = [n for n in names if n.startswith("_") and n != "__version__"]
        if them == "external":
            continue
        if private and target != module:
            found.append(f"{where} {', '.join(private)}: a private name used outside its module")
        if me == them == "verify":
            a, b = verify_part(module), verify_part(target)
            if a != b and (b not in VERIFY_ALLOWED[a] or (a == "targets" and target in VERIFY_TOP)):
                found.append(f"{where}: verify/{a if a != 'core' else ''} may import only "
                             f"{sorted(VERIFY_ALLOWED[a])} of verification")
        if them == me:
            continue
        if them == "cli":
            found.append(f"{where}: nothing in esiac_sym imports the command line")
        elif them == "root":
            if me != "root":
                found.append(f"{where}: a stage imports the package root (that is every stage)")
        elif me != "root" and them not in ALLOWED.get(me, set()):
            found.append(f"{where}: {me} may import only {sorted(ALLOWED.get(me, set()))}")
        if me != "root" and any(p.startswith("_") for p in target.split(".")[1:]):
            found.append(f"{where}: a private module used across stages")
    return found


def _sources():
    for d, _, fs in os.walk(PKG):
        for f in sorted(fs):
            if f.endswith(".py"):
                yield os.path.join(d, f)


def _exists(module: str) -> bool:
    path = os.path.join(ROOT, *module.split("."))
    return os.path.isfile(path + ".py") or os.path.isfile(os.path.join(path, "__init__.py"))


def test_imports_follow_the_pipeline():
    sources = list(_sources())
    assert len(sources) > 30
    found = []
    for path in sources:
        with open(path, encoding="utf-8") as fh:
            found += violations(fh.read(), module_name(path), path.endswith("__init__.py"), _exists)
    assert found == [], "imports against the direction of the data:\n" + "\n".join(found)


@pytest.mark.parametrize("module, src, n", [
    ("esiac_sym.model.system", "from ..errors import ModelError\nimport casadi as ca\n", 0),
    ("esiac_sym.model.system", "def f():\n    from ..synthesis.pipeline import Design\n", 1),
    ("esiac_sym.synthesis.lie", "from ..codegen.generate import generate\n", 1),
    ("esiac_sym.synthesis.lie", "import esiac_sym.verify.simulate\n", 1),
    ("esiac_sym.codegen.generate", "from ..verify import run\n", 1),
    ("esiac_sym.verify.verification", "from ..report.tables import summary_table\n", 1),
    ("esiac_sym.verify.verification", "from ..synthesis.lie import _private, sample_domain\n", 1),
    ("esiac_sym.verify.verification", "from .simulate import _private\n", 1),
    ("esiac_sym.verify.verification", "from . import simulate\nx = simulate._Buffered\n", 1),
    ("esiac_sym.verify.verification", "from . import simulate\nx = simulate.InPlaceFunction\n", 0),
    ("esiac_sym.verify.plants.mujoco", "from ..simulate import Simulator\n", 1),
    ("esiac_sym.verify.targets.sampled", "from ..verification import verify_scenario\n", 1),
    ("esiac_sym.verify.targets.sampled", "from ..closed_loop import build_closed_loop\n", 0),
    ("esiac_sym.verify.targets.sampled", "from ..campaigns.spec import Campaign\n", 1),
    ("esiac_sym.verify.campaigns.sample", "from ..targets.sampled import run_sampled\n", 0),
    ("esiac_sym.report.tables", "from ..verify.scenario import CostBelow\n", 0),
    ("esiac_sym.report.tables", "from ..codegen import _secret\n", 2),
    ("esiac_sym.report.markdown", "from .tables import _f\n", 1),
    ("esiac_sym.synthesis.pipeline", "from .. import __version__\n", 1),
    ("esiac_sym.workflow.stages", "from esiac_cli import main\n", 1),
    ("esiac_sym.workflow.stages", "from .report.write import write_report\nfrom .codegen.generate import generate\n", 0),
    ("esiac_sym", "from .verify.run import VerificationResult\n", 0),
])
def test_the_layout_check_is_not_vacuous(module, src, n):
    assert len(violations(src, module, module == "esiac_sym", _exists)) == n, violations(src, module)


def test_one_folder_per_stage():
    """No module outside its stage's folder but the few top-level ones; every stage says what it does."""
    flat = sorted(f[:-3] for f in os.listdir(PKG) if f.endswith(".py") and f != "__init__.py")
    assert flat == sorted(TOP_LEVEL)
    folders = sorted(d for d in os.listdir(PKG) if os.path.isfile(os.path.join(PKG, d, "__init__.py")))
    assert folders == sorted(STAGES)
    for stage in STAGES:
        doc = ast.get_docstring(ast.parse(open(os.path.join(PKG, stage, "__init__.py"), encoding="utf-8").read()))
        assert doc, f"{stage}/__init__.py has no docstring"
        if stage != "library":
            assert "May import" in doc and "Takes" in doc, f"{stage}/__init__.py must say what it takes and may import"
            for mod in sorted(f[:-3] for f in os.listdir(os.path.join(PKG, stage)) if f.endswith(".py")
                              and f != "__init__.py"):
                assert re.search(rf"^{mod}\b", doc, re.M), f"{stage}/__init__.py does not describe module {mod}"


def test_no_folder_holds_more_than_a_fifth_of_the_package():
    lines = {}
    for path in _sources():
        with open(path, encoding="utf-8") as fh:
            lines[path] = sum(1 for _ in fh)
    total = sum(lines.values())
    per = {}
    for path, n in lines.items():
        per[os.path.dirname(path)] = per.get(os.path.dirname(path), 0) + n
    big = {os.path.relpath(d, ROOT): n for d, n in per.items() if n > total / 5}
    assert not big, f"more than a fifth of the package's {total} lines: {big}"
    assert max(per.values()) > total / 20  # the rule measures something


def test_every_module_declares_all():
    for path in _sources():
        if path.endswith("__init__.py") and os.path.dirname(path) != PKG and "library" not in path:
            continue  # a stage's __init__ is its docstring only: importing one module loads no other
        tree = ast.parse(open(path, encoding="utf-8").read())
        names = {t.id for n in tree.body if isinstance(n, ast.Assign) for t in n.targets if isinstance(t, ast.Name)}
        assert "__all__" in names, f"{os.path.relpath(path, ROOT)} declares no __all__"


def test_pyproject_lists_every_stage():
    """A non-editable install takes only the listed packages: a forgotten stage would be missing from the wheel."""
    text = open(os.path.join(ROOT, "pyproject.toml"), encoding="utf-8").read()
    listed = set(re.findall(r'"([\w.]+)"', re.search(r"^packages = \[(.*?)\]", text, re.M | re.S).group(1)))
    folders = {"esiac_sym"} | {module_name(os.path.join(d, "__init__.py")) for d, _, fs in os.walk(PKG)
                               if "__init__.py" in fs}
    assert listed == folders | {"esiac_cli"}


PUBLIC = [
    "__version__",
    "EsiacError", "ModelError", "LinearizationError", "DesignError", "CodegenError", "SimulationError",
    "System", "MechanicalForm", "Parameters", "ModelFile", "load_model", "load_model_file",
    "Linearization", "LinearizationOptions", "AssumptionChecks", "linearize", "sample_domain",
    "ExplicitGains", "PoleGains", "LQRGains", "Gains", "design_gains",
    "Certificate", "error_matrices", "lyapunov_certificate",
    "Reference", "ReferenceModel", "build_reference",
    "Sign", "BoundaryLayer", "StateDependent", "Case1", "Case2", "Case3", "PhysicalParameters", "Controller",
    "build_controller",
    "ContinuousMES", "ContinuousMESGen", "DiscreteMES", "DiscreteMESGen", "FilteredMES", "NewtonMES", "MESModel", "build_mes",
    "QuadraticCost", "CustomCost", "CostModel", "build_cost",
    "Design", "DesignResult", "design",
    "Scenario", "IntegratorSpec", "MuJoCoPlant", "Claim", "ISSMargin", "InitialCost", "CostBelow", "CostDecrease",
    "CostBounded",
    "EstimateError", "TrackingErrorBelow", "simulate", "SimulationResult", "verify_design", "VerificationResult",
    "analyse_estimator", "tune_mes", "tune_over_prior",
    "library",
    "Campaign", "Uniform", "Normal", "TruncatedNormal", "Choice", "Grid",
    "to_control", "ErrorDynamics", "control_initial_state",
]


def test_public_api_is_pinned():
    assert es.__all__ == PUBLIC
    for name in PUBLIC:
        assert hasattr(es, name), name
    assert callable(es.design) and callable(es.simulate) and callable(es.verify_design)
    assert es.library.__all__ == ["TABLE_1", "ManipulatorParams", "TwoLinkManipulator", "two_link_manipulator",
                                  "PlanarManipulator", "planar_manipulator", "uniform_rod_arm", "from_urdf", "load_urdf",
                                  "URDFRobot", "URDFJoint", "Payload"]
    # the stage modules import by their paths (the design stage is not named after the function es.design)
    import esiac_sym.synthesis.lie as lie

    assert lie.linearize is es.linearize


def _resolve(dotted: str):
    """The object a dotted name of the package names: the longest importable module, then attributes."""
    import importlib

    parts = dotted.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:cut]))
        except ImportError:
            continue
        for attr in parts[cut:]:
            obj = getattr(obj, attr)
        return obj
    raise ImportError(dotted)


def test_docstring_references_resolve():
    """Every ``:mod:``/``:func:``/``:class:``/``:meth:`` reference to the package names something that exists."""
    ref = re.compile(r":(?:mod|func|class|meth|attr):`~?(esiac_sym[\w.]*)`")
    found, broken = 0, []
    for base in ("esiac_sym", "cli"):
        for d, _, fs in os.walk(os.path.join(ROOT, base)):
            for f in sorted(fs):
                if f.endswith(".py"):
                    for name in ref.findall(open(os.path.join(d, f), encoding="utf-8").read()):
                        found += 1
                        try:
                            _resolve(name)
                        except (ImportError, AttributeError):
                            broken.append(f"{os.path.relpath(os.path.join(d, f), ROOT)}: {name}")
    assert found > 50
    assert broken == [], "docstrings name what does not exist:\n" + "\n".join(broken)
    with pytest.raises(AttributeError):  # the check can fail: an old flat path
        _resolve("esiac_sym.simulate.Simulator")
