"""Import cycles among the product's packages (core/, server/, storage/).

    python3 .ci/import_cycles.py [ROOT]      # exit 1 and each cycle if there is one

Counts every import that can run: at module level and inside functions (a lazy import
only hides a cycle until the function is called). Imports under ``if TYPE_CHECKING:``
never run and are not counted. ``from package import submodule`` depends on the
submodule only: the package is already being initialised by then.
"""

from __future__ import annotations

import ast
import sys
from collections.abc import Iterable
from pathlib import Path

PACKAGES = ("core", "server", "storage")


def module_files(root: Path, packages: Iterable[str] = PACKAGES) -> dict[str, Path]:
    """Dotted module name -> file, for every module of ``packages`` under ``root``."""
    out: dict[str, Path] = {}
    for package in packages:
        for path in sorted((root / package).rglob("*.py")):
            parts = path.relative_to(root).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            out[name] = path
    return out


def _typing_only_lines(tree: ast.Module) -> set[int]:
    lines: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            for child in node.body:
                lines.update(range(child.lineno, (child.end_lineno or child.lineno) + 1))
    return lines


def _owner(name: str, modules: dict[str, Path]) -> str | None:
    """The module ``name`` lives in (``a.b.C`` -> ``a.b``), if it is one of ours."""
    while name:
        if name in modules:
            return name
        name = name.rpartition(".")[0]
    return None


def imports_of(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """Our modules that importing (or calling into) ``name`` can import."""
    tree = ast.parse(path.read_text(), filename=str(path))
    skip = _typing_only_lines(tree)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(tree):
        if getattr(node, "lineno", None) in skip:
            continue
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            subs = [f"{base}.{a.name}" for a in node.names]
            if not all(s in modules for s in subs):
                found.add(base)
            found.update(s for s in subs if s in modules)
    deps = {_owner(d, modules) for d in found}
    # Importing a.b.c first runs a/__init__ and a/b/__init__ (unless they are our parents).
    for d in list(deps):
        parts = (d or "").split(".")
        for i in range(1, len(parts)):
            parent = ".".join(parts[:i])
            if parent in modules and not name.startswith(parent + "."):
                deps.add(parent)
    return {d for d in deps if d is not None and d != name}


def import_cycles(root: Path, packages: Iterable[str] = PACKAGES) -> list[list[str]]:
    """Each cycle (a strongly connected set of two or more modules), sorted."""
    modules = module_files(root, packages)
    graph = {m: imports_of(m, p, modules) for m, p in modules.items()}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []

    def visit(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10 * len(graph) + 100))
    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(cycles)


def main(argv: list[str]) -> int:
    root = Path(argv[1]) if len(argv) > 1 else Path(__file__).resolve().parent.parent
    cycles = import_cycles(root)
    print(f"{len(module_files(root))} modules, {len(cycles)} import cycles")
    for cycle in cycles:
        print("  cycle: " + " <-> ".join(cycle))
    return 1 if cycles else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
