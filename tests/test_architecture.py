"""The import graph of treegen/, read with ast: no cycles, and no forbidden edges (docs/ARCHITECTURE.md).

Every import counts, at module level or inside a function, since a lazy import is still a dependency.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "treegen"
HEAVY = {"torch", "sklearn"}
# the readers of the tree file: they may not reach scikit-learn or torch, directly or through treegen modules
TREE_READERS = ("treegen.export", "treegen.verification", "treegen.cosim", "treegen.report")


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def modules() -> dict[str, Path]:
    return {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def imports_of(name: str, path: Path, known: set[str]) -> set[str]:
    """Every module `name` imports: treegen modules by full name, others by their top-level package."""
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            # `from treegen import tree` imports the module treegen.tree
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base for a in node.names]
        else:
            continue
        for t in targets:
            if t.split(".")[0] != "treegen":
                out.add(t.split(".")[0])
                continue
            while t not in known and "." in t:
                t = t.rpartition(".")[0]
            if t in known and t != name:
                out.add(t)
    return out


def import_graph() -> dict[str, set[str]]:
    mods = modules()
    known = set(mods)
    return {name: imports_of(name, path, known) for name, path in mods.items()}


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle among treegen modules (a package importing its own submodules is not one), or None."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def edges(m):
        # a package's __init__ re-exporting its submodules is how Python packages work, not a cycle
        return sorted(t for t in graph.get(m, ()) if t in graph and not t.startswith(m + "."))

    def visit(m):
        state[m] = 1
        stack.append(m)
        for t in edges(m):
            if state.get(t) == 1:
                return stack[stack.index(t):] + [t]
            if t not in state:
                found = visit(t)
                if found:
                    return found
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state:
            found = visit(m)
            if found:
                return found
    return None


def reaches(graph: dict[str, set[str]], start: str, targets: set[str]) -> list[str] | None:
    """A chain of imports from start to one of targets, or None."""
    seen, frontier = {start}, [[start]]
    while frontier:
        chain = frontier.pop(0)
        for t in sorted(graph.get(chain[-1], ())):
            if t in targets:
                return chain + [t]
            if t in graph and t not in seen:
                seen.add(t)
                frontier.append(chain + [t])
    return None


def test_the_graph_reader_sees_real_edges():
    graph = import_graph()
    assert "treegen.tree" in graph["treegen.export"] or "treegen.tree" in graph["treegen.export.ir"]
    assert "torch" in graph["treegen.teacher"] and "sklearn" in graph["treegen.distill"] | graph["treegen.sklearn_reader"]
    assert "treegen.stages" in graph["treegen.pipeline"]


def test_no_import_cycles():
    assert find_cycle(import_graph()) is None, " -> ".join(find_cycle(import_graph()))


def test_a_cycle_is_found_when_there_is_one():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None
    assert find_cycle({"p": {"p.x"}, "p.x": {"p"}}) is None  # a package and its own submodule


@pytest.mark.parametrize("reader", TREE_READERS)
def test_the_tree_file_readers_never_reach_sklearn_or_torch(reader):
    graph = import_graph()
    starts = [m for m in graph if m == reader or m.startswith(reader + ".")]
    if not starts:
        pytest.skip(f"{reader} does not exist in this checkout")
    for m in starts:
        chain = reaches(graph, m, HEAVY)
        assert chain is None, " -> ".join(chain)


def test_tree_imports_nothing_else_of_treegen():
    assert sorted(t for t in import_graph()["treegen.tree"] if t.startswith("treegen")) == []


def test_only_the_cli_reads_argparse_namespaces():
    """No function outside cli.py takes an argparse Namespace (the stages take configs)."""
    offenders = []
    for name, path in modules().items():
        if name == "treegen.cli":
            continue
        text = path.read_text(encoding="utf-8")
        tree = ast.parse(text)
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                for arg in node.args.args:
                    ann = ast.unparse(arg.annotation) if arg.annotation else ""
                    if "Namespace" in ann or arg.arg in ("args", "a") and _reads_flags(node, arg.arg):
                        offenders.append(f"{name}.{node.name}({arg.arg})")
    assert offenders == []


def _reads_flags(fn, arg: str) -> bool:
    """Whether fn reads attributes of its parameter `arg` the way a handler reads parsed flags (a.out, a.seed)."""
    flags = {"out", "seed", "episodes", "teacher", "report", "tree", "spec", "smt2", "no_progress"}
    return any(isinstance(n, ast.Attribute) and isinstance(n.value, ast.Name) and n.value.id == arg
               and n.attr in flags for n in ast.walk(fn))


def test_every_package_is_listed_in_pyproject():
    """A subpackage pyproject.toml does not list would be missing from the wheel."""
    if sys.version_info >= (3, 11):
        import tomllib
    else:
        import tomli as tomllib
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    packages = {module_name(p.parent / "__init__.py") for p in PACKAGE.rglob("__init__.py")}
    assert packages - listed == set()


# the one literal plant id outside treegen/plants/: tree.py imports nothing of treegen, and a tree file without a
# "plant" field means this plant (every file written before plants existed)
PLANT_ID_LITERALS_ALLOWED = {("treegen.tree", "InvertedPendulum-v5")}


def plant_id_literals(source: str, ids) -> list[tuple[int, str]]:
    """(line, id) of every string constant in source that is a registered plant id, docstrings left out."""
    tree = ast.parse(source)
    docstrings = {id(n.body[0].value) for n in ast.walk(tree)
                  if isinstance(n, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and n.body
                  and isinstance(n.body[0], ast.Expr) and isinstance(n.body[0].value, ast.Constant)}
    return [(n.lineno, n.value) for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)
            and n.value in ids and id(n) not in docstrings]


def test_the_literal_finder_sees_a_plant_keyed_branch():
    ids = {"CartPole-v1", "Hopper-v5"}
    found = plant_id_literals('"""CartPole-v1 docs."""\nif p.id == "CartPole-v1":\n    x = {"Hopper-v5": 1}\n'
                              'y = f"{p.id} is not CartPole-v1"\n', ids)
    assert found == [(2, "CartPole-v1"), (3, "Hopper-v5")]


def test_no_module_outside_the_plants_keys_on_a_plant_id():
    """What differs by plant is data on the Plant value (treegen/plants/), never a branch or a table keyed by its id."""
    from treegen import plants

    ids = set(plants.ids())
    offenders = [f"{name}:{line}: {pid!r}" for name, path in modules().items()
                 if name != "treegen.plants" and not name.startswith("treegen.plants.")
                 for line, pid in plant_id_literals(path.read_text(encoding="utf-8"), ids)
                 if (name, pid) not in PLANT_ID_LITERALS_ALLOWED]
    assert offenders == [], "key the behaviour on a Plant field instead: " + ", ".join(offenders)


def test_only_the_default_plants_old_view_imports_a_plant_module():
    """A plant's constants reach the stages on the Plant value; treegen/plant.py, InvertedPendulum-v5's view under
    its old names, is the one module outside treegen/plants/ that imports one (docs/ARCHITECTURE.md)."""
    plant_modules = {name for name, path in modules().items()
                     if name.startswith("treegen.plants.") and "\nPLANT = " in path.read_text(encoding="utf-8")}
    assert "treegen.plants.inverted_pendulum" in plant_modules and "treegen.plants.base" not in plant_modules
    offenders = sorted(f"{name} imports {sorted(t & plant_modules)}" for name, t in import_graph().items()
                       if t & plant_modules and not name.startswith("treegen.plants") and name != "treegen.plant")
    assert offenders == []
