"""Import rules across hgcli: layers point down, and no module imports itself round a cycle.

Every ``import`` in the package counts (at module level, inside functions and under
``TYPE_CHECKING``): a lazy import is still a dependency, and a cycle of them still means no
module of the cycle can be understood, tested or moved without the others. The graph is
read with :mod:`ast`, without importing anything.

A module that is new to a layered package fails here until it is given a layer: that is
the moment to decide what it may import.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "hgcli"

# Top-level parts of hgcli, lowest first: each may import only parts of a lower rank (and
# itself). io's live writers serve guidance's real-time loop, hence io below guidance.
PACKAGE_RANK = {
    "hgcli": 0, "hgcli.errors": 0, "hgcli.arrays": 0,
    "hgcli.atomic": 1, "hgcli.containment": 1, "hgcli.config": 1, "hgcli.frames": 1,
    "hgcli.scheduling": 1,
    "hgcli.console": 1,
    "hgcli.render": 1,
    "hgcli.robot": 2,
    "hgcli.session": 3,
    "hgcli.registration": 4, "hgcli.sim": 4,
    "hgcli.io": 5,
    "hgcli.guidance": 6,
    "hgcli.batch": 7, "hgcli.live": 7,
    "hgcli.cli": 8,
    "hgcli.__main__": 9,
}

# Inside guidance, lowest first: vocabulary, the paper's steps, the features built on
# them, the drivers (docs/guidance-map.md).
GUIDANCE_LAYERS = {
    0: {"_jit", "config", "types", "kinematics"},
    1: {"filters", "engagement", "zones", "decomposition", "speed", "stop", "scaling",
        "watchdog"},
    2: {"solver", "trajectory", "safety", "collision", "collision_kernels", "collision_scene",
        "collision_scaler", "ee_kernels", "ee_drag", "hooks", "lead"},
    3: {"", "setup", "offline", "pipeline", "fidelity", "report", "stream", "stream_input",
        "realtime", "release", "realtime_clock", "realtime_loop", "realtime_report",
        "realtime_sources", "warmup"},
}
# The bottom of guidance imports nothing of guidance but the jit wrapper.
GUIDANCE_LEAVES = {"config", "types"}


def module_files(root: Path = ROOT) -> dict[str, Path]:
    """Dotted module name → file, for every module of the package at ``root``."""
    out = {}
    for path in root.rglob("*.py"):
        parts = list(path.relative_to(root.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = path
    return out


def import_graph(files: dict[str, Path]) -> dict[str, set[str]]:
    """Module → the package's modules it imports anywhere in its file."""
    def resolve(name: str) -> str | None:
        while name and name not in files:
            name = name.rpartition(".")[0]
        return name or None

    graph: dict[str, set[str]] = {m: set() for m in files}
    for mod, path in files.items():
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [f"{node.module}.{a.name}" for a in node.names]
            else:
                continue
            for name in names:
                target = resolve(name)
                if target is not None and target != mod:
                    graph[mod].add(target)
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle (``[a, b, ..., a]``), or None (depth-first, colours)."""
    state: dict[str, int] = {}      # 1 on the path, 2 done
    path: list[str] = []

    def visit(v: str) -> list[str] | None:
        state[v] = 1
        path.append(v)
        for w in sorted(graph.get(v, ())):
            if state.get(w) == 1:
                return [*path[path.index(w):], w]
            if w not in state and (found := visit(w)) is not None:
                return found
        path.pop()
        state[v] = 2
        return None

    for v in sorted(graph):
        if v not in state and (found := visit(v)) is not None:
            return found
    return None


def package_of(module: str) -> str:
    return ".".join(module.split(".")[:2])


GRAPH = import_graph(module_files())


def test_the_checker_finds_a_cycle_and_only_a_cycle() -> None:
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == ["a", "b", "c",
                                                                             "a"]
    assert find_cycle({"a": {"b", "c"}, "b": {"c"}, "c": set()}) is None


def test_the_checker_sees_lazy_and_type_checking_imports(tmp_path: Path) -> None:
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
                              "    from pkg.b import X\n")
    (pkg / "b.py").write_text("def f():\n    import pkg.a\n")
    graph = import_graph(module_files(pkg))
    assert graph["pkg.a"] == {"pkg.b"} and graph["pkg.b"] == {"pkg.a"}
    assert find_cycle(graph) == ["pkg.a", "pkg.b", "pkg.a"]


def test_hgcli_has_no_import_cycle() -> None:
    assert find_cycle(GRAPH) is None


def test_every_part_of_hgcli_has_a_rank() -> None:
    assert {package_of(m) for m in GRAPH} <= set(PACKAGE_RANK), \
        "give the new part of hgcli a rank in PACKAGE_RANK"


def test_parts_of_hgcli_import_only_lower_parts() -> None:
    upward = sorted((a, b) for a, targets in GRAPH.items() for b in targets
                    if PACKAGE_RANK[package_of(b)] > PACKAGE_RANK[package_of(a)])
    assert upward == []


def _guidance(module: str) -> str | None:
    if module == "hgcli.guidance":
        return ""
    return module[len("hgcli.guidance."):] if module.startswith("hgcli.guidance.") else None


@pytest.fixture(scope="module")
def guidance_layer() -> dict[str, int]:
    return {name: layer for layer, names in GUIDANCE_LAYERS.items() for name in names}


def test_every_guidance_module_has_a_layer(guidance_layer: dict[str, int]) -> None:
    modules = {g for m in GRAPH if (g := _guidance(m)) is not None}
    assert modules - set(guidance_layer) == set(), "give it a layer in GUIDANCE_LAYERS"


def test_guidance_layers_point_down(guidance_layer: dict[str, int]) -> None:
    upward = []
    for a, targets in GRAPH.items():
        ga = _guidance(a)
        if ga is None:
            continue
        for b in targets:
            gb = _guidance(b)
            if gb is not None and guidance_layer[gb] > guidance_layer[ga]:
                upward.append((ga, gb))
    assert sorted(upward) == []


def test_the_bottom_of_guidance_imports_no_guidance_module() -> None:
    for leaf in GUIDANCE_LEAVES:
        inside = {b for b in GRAPH[f"hgcli.guidance.{leaf}"] if _guidance(b) is not None}
        assert inside == set(), leaf


def test_only_the_cli_imports_typer() -> None:
    users = set()
    for mod, path in module_files().items():
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import | ast.ImportFrom):
                names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                         else [node.module or ""])
                if any(n.split(".")[0] == "typer" for n in names):
                    users.add(mod)
    assert users == {"hgcli.cli"}


def test_numpy_aliases_have_one_home() -> None:
    """``F64 = NDArray[np.float64]`` and its kind are written only in hgcli/arrays.py."""
    homes = set()
    for mod, path in module_files().items():
        for node in ast.parse(path.read_text(encoding="utf-8")).body:
            if (isinstance(node, ast.Assign) and isinstance(node.value, ast.Subscript)
                    and ast.unparse(node.value.value).endswith("NDArray")):
                homes.add(mod)
    assert homes == {"hgcli.arrays"}
