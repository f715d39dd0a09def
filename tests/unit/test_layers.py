"""The architecture holds: imports only run downward through the layers, and no module imports itself
back through others (read from the source with ``ast``, every import, also those inside functions).

The layer table below lists the highest layer first; a module belongs to the row of the longest prefix
it starts with (``=name``: that module alone). The README's "Architecture" section shows it.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("hil", "plant_emulator", "controller")

# (layer, module prefixes), highest layer first
LAYERS: list[tuple[str, tuple[str, ...]]] = [
    ("cli", ("hil.cli",)),
    ("run", ("hil.run",)),
    ("processes", ("plant_emulator.process", "controller.process")),
    ("nodes", ("plant_emulator.node", "controller.node")),
    ("process plumbing", ("hil.process",)),
    ("edge", ("hil.wire", "hil.bus", "hil.log", "hil.clock", "hil.vcan", "hil.scenario")),
    # the seam (hil.wire.profile) and the plain frame values are pure; the rest of wire (codec, profiles) is edge
    (
        "domain",
        (
            "plant_emulator",
            "controller",
            "hil.wire.profile",
            "hil.wire.frames",
            "=hil.wire",
            "hil.metrics",
            "hil.batch_metrics",
            "hil.config",
            "hil.keyvalue",
            "=hil",
        ),
    ),
]
RANK = {name: len(LAYERS) - i for i, (name, _) in enumerate(LAYERS)}  # higher rank: higher layer

PURE_MATH = ("plant_emulator.friction", "controller.laws")
FORBIDDEN_IN_PURE = ("hil", "can", "cantools", "rerun")  # nor the clock: hil.clock is in "hil"
# While hil/config.py still holds the Section machinery itself, the two registries read their tables
# through it; the "config" work moves it into the pure layer, and then these edges stop being allowed.
_CONFIG_IN_HIL = "class Section" in (ROOT / "hil" / "config.py").read_text()
KNOWN_EXCEPTIONS = (
    {("plant_emulator.friction.registry", "hil.config"), ("controller.laws.registry", "hil.config")}
    if _CONFIG_IN_HIL
    else set()
)


def _modules() -> dict[str, Path]:
    found = {}
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            found[".".join(parts)] = path
    return found


MODULES = _modules()


def _resolve(name: str) -> str | None:
    """The module of ours that importing ``name`` runs (a.b.c -> the longest a.b.c prefix we have)."""
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


def _imports(module: str, path: Path) -> set[str]:
    """Everything ``module`` imports: our modules by name, third-party ones by their top name."""
    out: set[str] = set()
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        targets: list[str] = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative: from the package upward
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            # `from pkg import sub` imports the submodule; `from mod import name` the module
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in MODULES else base for a in node.names]
        for target in targets:
            if target.split(".")[0] in PACKAGES:
                ours = _resolve(target)
                if ours and ours != module:
                    out.add(ours)
            else:
                out.add(target.split(".")[0])
    return out


GRAPH = {m: _imports(m, p) for m, p in MODULES.items()}


def layer_of(module: str) -> str | None:
    best: tuple[int, str] | None = None
    for name, prefixes in LAYERS:
        for p in prefixes:
            exact = p.startswith("=")
            hit = module == p[1:] if exact else module == p or module.startswith(p + ".")
            key = len(p) + 1000 * exact  # an exact name beats every prefix
            if hit and (best is None or key > best[0]):
                best = (key, name)
    return best[1] if best else None


def test_every_module_is_in_a_layer() -> None:
    assert [m for m in MODULES if layer_of(m) is None] == []


def test_imports_only_go_to_the_same_or_a_lower_layer() -> None:
    upward = []
    for module, imported in GRAPH.items():
        for target in imported:
            if target in MODULES and RANK[layer_of(target)] > RANK[layer_of(module)]:  # type: ignore[index]
                upward.append(f"{module} ({layer_of(module)}) imports {target} ({layer_of(target)})")
    assert sorted(upward) == []


def test_friction_models_and_control_laws_import_nothing_of_the_rig() -> None:
    bad = []
    for module, imported in GRAPH.items():
        if not any(module == p or module.startswith(p + ".") for p in PURE_MATH):
            continue
        for target in imported:
            top = target.split(".")[0]
            if top in FORBIDDEN_IN_PURE and (module, target) not in KNOWN_EXCEPTIONS:
                bad.append(f"{module} imports {target}")
    assert sorted(bad) == []


def test_no_import_cycle_between_modules() -> None:
    # Tarjan's strongly connected components over our modules; any component of two or more is a cycle
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(GRAPH[v] & MODULES.keys()):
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

    for module in sorted(MODULES):
        if module not in index:
            visit(module)
    assert cycles == []


def test_the_checks_see_real_imports() -> None:
    """The parser finds what is there (a check that finds nothing would pass for the wrong reason)."""
    assert "hil.process.loop" in GRAPH["controller.process"]
    assert "hil.wire.profile" in GRAPH["hil.wire.profiles.canhil"]
    assert "cantools" in GRAPH["hil.wire.codec"]
    assert layer_of("plant_emulator.friction.lugre") == "domain" and layer_of("hil.run.offline") == "run"
    assert RANK["cli"] > RANK["run"] > RANK["processes"] > RANK["nodes"] > RANK["process plumbing"]
    assert RANK["process plumbing"] > RANK["edge"] > RANK["domain"]
