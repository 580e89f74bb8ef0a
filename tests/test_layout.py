"""The package layout (docs/architecture.md): public names resolve from the top level, and data
flows one way between the rooms (no room imports from a room downstream of it, none imports cli)."""

import ast
from pathlib import Path

import pytest

import excavator_mj

PKG = Path(excavator_mj.__file__).parent
ORDER = ["plant", "identification", "synthesis", "task", "studies", "review", "rl", "cli"]
SHARED = {"errors", "fileio", "paths", "overrides"}
# rooms a room may import besides itself and the shared helpers
ALLOWED = {
    "plant": set(),
    "identification": {"plant"},
    "synthesis": {"plant", "identification"},
    "task": {"plant", "identification", "synthesis"},
    "studies": {"plant", "identification", "synthesis", "task"},
    "review": {"plant", "identification", "synthesis", "task", "studies"},
    "rl": {"plant", "identification", "synthesis", "task", "studies", "review"},
    "cli": {"plant", "identification", "synthesis", "task", "studies", "review", "rl"},
}


@pytest.mark.parametrize("name", sorted(excavator_mj._PUBLIC))
def test_public_name_resolves(name):
    assert getattr(excavator_mj, name) is not None
    assert name in dir(excavator_mj)


def test_unknown_name_is_an_attribute_error():
    with pytest.raises(AttributeError):
        excavator_mj.no_such_name  # noqa: B018


def _imported_rooms(path: Path, room: str) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    rooms = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level == 0:
                parts = (node.module or "").split(".")
                if parts[0] != "excavator_mj":
                    continue
                target = parts[1:]
            else:
                base = [room] if room else []
                up = node.level - 1
                target = (base[: len(base) - up] if up else base) + (node.module.split(".") if node.module else [])
            if target and target[0] in ORDER:
                rooms.add(target[0])
    return rooms


@pytest.mark.parametrize("room", ORDER)
def test_rooms_import_only_upstream(room):
    for path in sorted((PKG / room).glob("*.py")):
        bad = _imported_rooms(path, room) - ALLOWED[room] - {room}
        assert not bad, f"{path.relative_to(PKG)} imports from {sorted(bad)} (downstream or cli)"


def test_shared_helpers_import_no_room():
    for name in SHARED:
        assert not _imported_rooms(PKG / f"{name}.py", ""), name


def _imported_modules(path: Path) -> set[str]:
    """The package's modules (dotted, relative to the package) that ``path`` imports anywhere in
    it, function-level imports included."""
    here = path.relative_to(PKG).with_suffix("").parts
    pkg = list(here[:-1])
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom):
            if node.level == 0:
                parts = (node.module or "").split(".")
                if parts[0] != "excavator_mj":
                    continue
                base = parts[1:]
            else:
                base = pkg[: len(pkg) - (node.level - 1)] + (node.module.split(".") if node.module else [])
            for alias in node.names:  # "from . import x" may name a module
                cand = ".".join(base + [alias.name])
                if (PKG / Path(*base, alias.name)).with_suffix(".py").is_file():
                    out.add(cand)
            if base and ((PKG / Path(*base)).with_suffix(".py").is_file()):
                out.add(".".join(base))
    return out


def test_no_import_cycles():
    """No module reaches itself through the package's imports, lazy ones included (the old
    pump_timing <-> runner <-> scenario <-> trajectory circle of task/ is gone)."""
    mods = {".".join(p.relative_to(PKG).with_suffix("").parts): p for p in PKG.rglob("*.py")
            if p.name != "__init__.py"}
    graph = {m: _imported_modules(p) & set(mods) for m, p in mods.items()}
    state: dict[str, int] = {}

    def visit(m, stack):
        state[m] = 1
        for n in sorted(graph[m]):
            if state.get(n) == 1:
                cycle = stack[stack.index(n):] + [n]
                raise AssertionError("import cycle: " + " -> ".join(cycle))
            if n not in state:
                visit(n, stack + [n])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])
