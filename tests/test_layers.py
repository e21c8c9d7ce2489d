"""The tree shows the layers (docs/design.md#where-the-code-lives): every import, at the top of a
module or inside a function, goes to a layer below or to the module's own folder, and no modules
import each other in a cycle."""

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src" / "evofeat"
# low to high; a module may import from its own layer's folder and from lower layers
LAYERS = [
    {"_version", "errors", "seeding", "processes"},
    {"messages"},
    {"es", "nets", "envs"},
    {"schema"},
    {"config"},
    {"rundir"},
    {"rollout", "features"},
    {"agent"},
    {"training"},
    {"console"},
    {"experiments", "analysis"},
    {"api"},
    {"cli"},
    {"__init__", "__main__"},
]
RANK = {part: rank for rank, parts in enumerate(LAYERS) for part in parts}


def modules() -> dict[str, Path]:
    found = {}
    for path in SRC.rglob("*.py"):
        name = ".".join(("evofeat", *path.relative_to(SRC).with_suffix("").parts))
        found[name.removesuffix(".__init__")] = path
    return found


def imports(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
            names |= {f"{node.module}.{a.name}" for a in node.names}
    return {n for n in names if n == "evofeat" or n.startswith("evofeat.")}


def part(module: str) -> str:
    pieces = module.split(".")
    return pieces[1] if len(pieces) > 1 else "__init__"


def test_every_top_level_module_and_folder_has_a_layer():
    tops = {p.stem if p.is_file() else p.name for p in SRC.iterdir() if p.suffix == ".py" or (p / "__init__.py").is_file()}
    assert tops == set(RANK), f"give these a layer: {sorted(tops - set(RANK))}; gone: {sorted(set(RANK) - tops)}"
    assert len([p for p in SRC.glob("*.py") if not p.name.startswith("__")]) <= 11


def test_imports_only_go_down():
    known = modules()
    upward = []
    for name, path in known.items():
        for target in imports(path):
            if target not in known or target == "evofeat":
                continue  # a name imported from a module, or the package's lazy API
            if part(target) != part(name) and RANK[part(target)] >= RANK[part(name)]:
                upward.append(f"{name} -> {target}")
    assert not upward, upward


def test_no_import_cycle():
    known = modules()
    graph = {name: {t for t in imports(path) if t in known and t != name and t != "evofeat"} for name, path in known.items()}
    state: dict[str, int] = {}

    def visit(node, trail):
        state[node] = 1
        for nxt in graph[node]:
            if state.get(nxt) == 1:
                raise AssertionError(" -> ".join([*trail, node, nxt]))
            if nxt not in state:
                visit(nxt, [*trail, node])
        state[node] = 2

    for node in graph:
        if node not in state:
            visit(node, [])
