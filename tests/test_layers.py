"""The architecture of ``certify`` (docs/api.md, "Layers"): imports go only downward, there
is no import circle, and ``sos.check`` never imports the solve path.

Every import counts, also those deferred into functions; imports under
``if TYPE_CHECKING:`` (annotations only) do not.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "certify"
LAYERS = ("errors", "poly", "sets", "sos", "bounds", "encode", "loops", "roa", "reachability",
          "synthesis", "benchmarks", "experiments", "cli")
"""Lowest first: a module may import only from its own layer or those before it."""
SOLVE_PATH = ("certify.sos.solve", "certify.sos.backends", "certify.sos.boundary",
              "certify.sos.cvx", "certify.sos.parallel", "certify.sos.program")


def _modules() -> dict[str, Path]:
    out = {}
    for p in ROOT.rglob("*.py"):
        parts = list(p.relative_to(ROOT.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = p
    return out


MODULES = _modules()


def _resolve(name: str) -> str | None:
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


def _type_checking(node: ast.AST) -> bool:
    return isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test)


def _imports(module: str) -> set[str]:
    path = MODULES[module]
    tree = ast.parse(path.read_text())
    package = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
    found: set[str] = set()

    def visit(node: ast.AST) -> None:
        if _type_checking(node):
            return
        if isinstance(node, ast.Import):
            found.update(t for a in node.names if (t := _resolve(a.name)))
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            if name.split(".")[0] == "certify":
                for a in node.names:
                    full = f"{name}.{a.name}"
                    target = full if full in MODULES else _resolve(name)
                    if target:
                        found.add(target)
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(tree)
    found.discard(module)
    return found


GRAPH = {m: _imports(m) for m in MODULES}


def _layer(module: str) -> int | None:
    parts = module.split(".")
    return LAYERS.index(parts[1]) if len(parts) > 1 and parts[1] in LAYERS else None


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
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
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_circle():
    assert _cycles(GRAPH) == []


def test_cycle_finder_finds_a_circle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_imports_go_only_downward():
    upward = [(m, t) for m, ts in GRAPH.items() for t in ts
              if _layer(m) is not None and _layer(t) is not None and _layer(t) > _layer(m)]
    assert upward == []


def test_check_never_imports_the_solve_path():
    bad = [(m, t) for m, ts in GRAPH.items() if m.startswith("certify.sos.check")
           for t in ts if t.startswith(SOLVE_PATH)]
    assert bad == []


def test_top_level_holds_only_the_entry_points_and_layers():
    files = {p.name for p in ROOT.glob("*.py")}
    assert files == {"__init__.py", "errors.py", "cli.py"}
    packages = {p.name for p in ROOT.iterdir() if (p / "__init__.py").exists()}
    assert packages == set(LAYERS) - {"errors", "cli"}


@pytest.mark.parametrize("module", sorted(MODULES))
def test_module_size_or_reason(module):
    """No module over ~500 lines without a reason in its docstring ("One piece: ...")."""
    text = MODULES[module].read_text()
    if text.count("\n") > 520:
        doc = ast.get_docstring(ast.parse(text)) or ""
        assert "One piece" in doc, f"{module}: {text.count(chr(10))} lines and no reason given"


def test_roa_and_reachability_are_siblings():
    """Regions of attraction and reachable sets both stand on ``loops``; neither imports
    the other."""
    def package(name: str) -> str:
        return (name.split(".") + [""])[1]

    across = [(m, t) for m, ts in GRAPH.items() for t in ts
              if {package(m), package(t)} == {"roa", "reachability"}]
    assert across == []


def _folders() -> dict[Path, list[str]]:
    out: dict[Path, list[str]] = {}
    for p in MODULES.values():
        if p.name != "__init__.py":
            out.setdefault(p.parent, []).append(p.stem)
    return out


@pytest.mark.parametrize("folder", sorted(_folders()), ids=lambda p: str(p.relative_to(ROOT)))
def test_folders_are_rooms(folder):
    """A folder holds at most 15 modules, and no three of them share a name prefix (the
    prefix names a concern, which belongs in a sub-package)."""
    names = _folders()[folder]
    assert len(names) <= 15, f"{folder}: {len(names)} modules"
    for prefix in {n.split("_")[0] for n in names}:
        sharing = [n for n in names if n == prefix or n.startswith(prefix + "_")]
        assert len(sharing) < 3, f"{folder}: {sharing} share the prefix {prefix!r}"
