"""Guards of the layout, read from the sources with ``ast`` (nothing of swreg is imported to scan it).

- the layers: ``plant_fmu`` (base) <- ``regulator_fmu`` (design) <- ``cosim`` (run); nothing flows back, in
  any import, those inside functions too;
- no import cycle between modules;
- errors: the SwregError tree, and no bare built-in exception raised anywhere;
- start-up: the command line imports only the standard library, and commands without LMIs never load cvxpy.

The pythonfmu slaves (``slave.py``) are excepted from the layer and error scans: they run inside the FMUs,
without swreg, and report faults through the FMI logger.
"""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

from plant_fmu import errors as exc_module
from plant_fmu.errors import SwregError

ROOT = Path(__file__).resolve().parents[1]
#: the layers, base first: a module may import its own layer and those before it
LAYERS = ("plant_fmu", "regulator_fmu", "cosim")
BUILTIN_ERRORS = {"ValueError", "TypeError", "RuntimeError", "Exception", "KeyError", "IndexError"}
#: known today, being removed on other branches; each guard fails on anything else
KNOWN_BARE_RAISES = {("regulator_fmu/solvability.py", "KeyError")}  # the certificates engineer's branch
KNOWN_CYCLES = {frozenset({"cosim.master.fmi2", "cosim.master.fmi3"})}  # the master engineer's branch (lazy imports)


def _sources(skip_slaves=True):
    for package in LAYERS:
        for path in sorted((ROOT / package).rglob("*.py")):
            if not (skip_slaves and path.name == "slave.py"):
                yield path


def _module_name(path, root=ROOT):
    parts = list(path.relative_to(root).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _statements(tree, lazy):
    """Every node (``lazy``), or only those run when the module is imported (function bodies left out)."""
    if lazy:
        yield from ast.walk(tree)
        return
    todo = list(tree.body)
    while todo:
        node = todo.pop()
        yield node
        if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
            todo.extend(ast.iter_child_nodes(node))


def _imports(path, lazy, root=ROOT):
    """``{(module imported, line)}`` of swreg's own modules; ``from a import b`` counts as ``a`` and ``a.b``."""
    name = _module_name(path, root)
    package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    found = set()
    for node in _statements(ast.parse(path.read_text()), lazy):
        if isinstance(node, ast.Import):
            found.update((a.name, node.lineno) for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package[:len(package) - node.level + 1] + ([node.module] if node.module else []))
            found.add((base, node.lineno))
            found.update((f"{base}.{a.name}", node.lineno) for a in node.names)
    return {(m, line) for m, line in found if m.split(".")[0] in LAYERS}


def _graph(lazy):
    """Module -> the swreg modules it imports (a package's own submodules and parents are not edges)."""
    modules = {_module_name(p): p for p in _sources(skip_slaves=False)}
    graph = {}
    for name, path in modules.items():
        graph[name] = {m for m, _ in _imports(path, lazy) if m in modules and m != name
                       and not m.startswith(name + ".") and not name.startswith(m + ".")}
    return graph


def _cycles(graph):
    """The strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = set()
            while True:
                w = stack.pop()
                on.discard(w)
                comp.add(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(frozenset(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


# --- layers and cycles -------------------------------------------------------------------------------------------

def test_imports_flow_from_cosim_to_regulator_fmu_to_plant_fmu():
    wrong = []
    for path in _sources():
        own = LAYERS.index(path.relative_to(ROOT).parts[0])
        for module, line in sorted(_imports(path, lazy=True)):
            if LAYERS.index(module.split(".")[0]) > own:
                wrong.append(f"{path.relative_to(ROOT)}:{line} imports {module}")
    assert wrong == []


def test_the_import_scan_sees_lazy_and_relative_imports(tmp_path):
    """The scanner itself, on a made-up module: relative imports, and imports inside functions only when asked."""
    module = tmp_path / "cosim" / "master" / "fmi9.py"
    module.parent.mkdir(parents=True)
    module.write_text("import numpy\nfrom .fmi2 import FMUInstance\nfrom .. import results\n\n\n"
                      "class Loop:\n    from plant_fmu import errors\n\n\n"
                      "def run():\n    from regulator_fmu.verification import verify\n")
    eager = {m for m, _ in _imports(module, lazy=False, root=tmp_path)}
    assert eager == {"cosim.master.fmi2", "cosim.master.fmi2.FMUInstance", "cosim", "cosim.results", "plant_fmu",
                     "plant_fmu.errors"}
    assert {m for m, _ in _imports(module, lazy=True, root=tmp_path)} - eager == {
        "regulator_fmu.verification", "regulator_fmu.verification.verify"}


def test_no_import_cycle_at_module_level():
    assert _cycles(_graph(lazy=False)) == []


def test_no_import_cycle_counting_imports_inside_functions():
    found = _cycles(_graph(lazy=True))
    unknown = [sorted(c) for c in found if c not in KNOWN_CYCLES]
    assert unknown == []
    if found:
        pytest.xfail(f"known cycle {' <-> '.join(sorted(found[0]))}: cosim.master.fmi2 imports fmi3 inside "
                     "functions (the master engineer's branch makes the FMI versions siblings)")


# --- errors ------------------------------------------------------------------------------------------------------

def test_every_error_derives_from_swreg_error():
    for name in exc_module.__all__:
        obj = getattr(exc_module, name)
        if isinstance(obj, type):
            assert issubclass(obj, SwregError) and issubclass(obj, (ValueError, TypeError)) or obj is SwregError


def test_no_bare_builtin_exception_is_raised():
    """plant_fmu, regulator_fmu and cosim raise swreg's errors (they subclass ValueError/TypeError), never a bare
    built-in one; ``raise ValueError(...)`` and ``raise ValueError`` both count."""
    found = []
    for path in _sources():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Raise) and node.exc is not None:
                exc = node.exc.func if isinstance(node.exc, ast.Call) else node.exc
                name = getattr(exc, "id", None)
                if name in BUILTIN_ERRORS:
                    found.append((path.relative_to(ROOT).as_posix(), name, node.lineno))
    unknown = [f"{p}:{line} raises {name}" for p, name, line in found if (p, name) not in KNOWN_BARE_RAISES]
    assert unknown == []
    if found:
        pytest.xfail("known: " + ", ".join(f"{p}:{line} raises {name}" for p, name, line in found)
                     + " (the certificates engineer's branch removes it)")


# --- start-up ----------------------------------------------------------------------------------------------------

def test_startup_imports_only_the_standard_library():
    """Ctrl-C during start-up lands in main's handler: importing the CLI loads no numpy, fmpy or cvxpy."""
    code = ("import sys; import cosim.cli; "
            "print(sorted(m for m in ('numpy', 'cvxpy', 'fmpy', 'matplotlib') if m in sys.modules))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"


@pytest.mark.parametrize("argv", [["--help"], ["doctor"], ["simulate", "--help"], ["export", "--help"]])
def test_commands_without_lmis_do_not_import_cvxpy(argv):
    code = (f"import sys\nfrom cosim.cli import main\ntry:\n    main({argv!r})\nexcept SystemExit:\n    pass\n"
            "print('cvxpy' in sys.modules, file=sys.stderr)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False, timeout=120)
    assert r.stderr.strip().splitlines()[-1] == "False", r.stderr


def test_simulate_and_export_do_not_import_cvxpy(short_fmus, tmp_path, example_design):
    design = example_design.save(tmp_path / "d.json")
    child = (f"import sys\nfrom cosim.cli import main\n"
             f"c1 = main(['simulate', {str(short_fmus['plant.fmu'])!r}, {str(short_fmus['regulator.fmu'])!r}, "
             "'--sigma', '1,2'])\n"
             f"c2 = main(['export', {str(design)!r}, '-o', {str(tmp_path / 'x')!r}, '--sigma', '1,2'])\n"
             "print(c1, c2, 'cvxpy' in sys.modules)")
    r = subprocess.run([sys.executable, "-c", child], capture_output=True, text=True, check=False, timeout=300)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().splitlines()[-1] == "0 0 False", r.stdout + r.stderr


# --- the suite's own machinery -----------------------------------------------------------------------------------

def test_every_tool_marker_is_registered_and_checked(pytestconfig):
    """conftest.TOOLS and the markers registered in pyproject.toml name the same tools."""
    from conftest import TOOLS

    registered = {line.split(":")[0].strip() for line in pytestconfig.getini("markers")}
    assert set(TOOLS) <= registered
    assert {"libcosim", "dask", "compiler", "valgrind", "omsimulator", "wine", "qemu", "lief", "sanitizers",
            "pythonfmu"} <= set(TOOLS)
