"""The layout's figures for issue 17: module sizes, long parameter lists, cosim's top level, import cycles.

Usage: ``python benchmarks/architecture.py [ROOT]`` (default: the checkout this file is in). Reads the
sources with ``ast`` only (nothing is imported), so it runs on any revision of the tree.
"""

import ast
import sys
from pathlib import Path

PACKAGES = ("plant_fmu", "regulator_fmu", "cosim")
MAX_LINES = 500
MAX_PARAMS = 10


def modules(root):
    for pkg in PACKAGES:
        for path in sorted((root / pkg).rglob("*.py")):
            yield path


def module_name(root, path):
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def n_params(fn):
    a = fn.args
    names = [x.arg for x in a.posonlyargs + a.args + a.kwonlyargs]  # self and cls count, as in the issue
    return len(names) + (a.vararg is not None) + (a.kwarg is not None)


def module_imports(root, path, tree, lazy=False):
    """Project modules imported at module level (with ``lazy``: inside functions too)."""
    name = module_name(root, path)
    is_pkg = path.name == "__init__.py"
    base = name.split(".") if is_pkg else name.split(".")[:-1]
    found = set()
    for node in tree.body:
        stmts = [node]
        if lazy or isinstance(node, (ast.If, ast.Try)):
            stmts = list(ast.walk(node))
        for s in stmts:
            if isinstance(s, ast.Import):
                found.update(a.name for a in s.names)
            elif isinstance(s, ast.ImportFrom):
                if s.level:
                    mod = ".".join(base[:len(base) - s.level + 1] + ([s.module] if s.module else []))
                else:
                    mod = s.module or ""
                found.add(mod)
                found.update(f"{mod}.{a.name}" for a in s.names)
    return {m for m in found if m.split(".")[0] in PACKAGES}


def cycles(graph):
    seen, stack, on, out = set(), [], set(), []

    def visit(v):
        seen.add(v)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in graph:
                continue
            if w in on:
                out.append(stack[stack.index(w):] + [w])
            elif w not in seen:
                visit(w)
        stack.pop()
        on.discard(v)

    for v in sorted(graph):
        if v not in seen:
            visit(v)
    return out


def main(root):
    root = Path(root)
    big, long_fns, graph, lazy_graph = [], [], {}, {}
    for path in modules(root):
        text = path.read_text()
        tree = ast.parse(text)
        lines = len(text.splitlines())
        rel = path.relative_to(root)
        if lines > MAX_LINES:
            big.append((lines, str(rel)))
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and n_params(node) > MAX_PARAMS:
                long_fns.append((n_params(node), f"{rel}:{node.lineno} {node.name}"))
        graph[module_name(root, path)] = module_imports(root, path, tree)
        lazy_graph[module_name(root, path)] = module_imports(root, path, tree, lazy=True)
    # an import of a package attribute that is a module counts as that module; a package's own
    # re-export of its submodules is not a cycle
    def edges(g):
        return {k: {m for m in v if m in g and m != k and not m.startswith(k + ".") and not k.startswith(m + ".")}
                for k, v in g.items()}
    graph, lazy_graph = edges(graph), edges(lazy_graph)
    top = sorted(p.name for p in (root / "cosim").glob("*.py"))
    print(f"product modules over {MAX_LINES} lines: {len(big)}")
    for n, p in sorted(big, reverse=True):
        print(f"  {n:5d}  {p}")
    print(f"functions over {MAX_PARAMS} parameters: {len(long_fns)}")
    for n, f in sorted(long_fns, reverse=True):
        print(f"  {n:5d}  {f}")
    print(f"modules at cosim's top level: {len(top)} ({', '.join(top)})")
    found = cycles(graph)
    print(f"import cycles (module-level imports): {len(found)}")
    for c in found:
        print("  " + " -> ".join(c))
    found = cycles(lazy_graph)
    print(f"import cycles (every import, those inside functions too): {len(found)}")
    for c in found:
        print("  " + " -> ".join(c))


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else Path(__file__).resolve().parents[1])
