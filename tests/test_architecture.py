"""The floor plan keeps (issue 16 item 6): no import cycle inside ``bowsim_core`` or
``bowsim_nodes``, no node module importing another, and no ROS in ``bowsim_core``.

The import graph is built from the modules' own source (``ast``): every ``import`` and
``from ... import``, those inside functions included, so a cycle hidden by a function-level
import is still one. Importing a package's ``__init__`` as a side effect of importing one of
its modules is not counted: only the names a module asks for are.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = {"bowsim_core": ROOT / "bowsim_core",
            "bowsim_nodes": ROOT / "bowsim_nodes" / "bowsim_nodes"}
ROS = ("rclpy", "rosidl", "rcl_interfaces", "bowsim_msgs", "std_msgs", "builtin_interfaces",
       "rosgraph_msgs", "diagnostic_msgs", "std_srvs")


def modules(package: str) -> dict[str, Path]:
    """Dotted module name -> file, for every module of ``package``."""
    root = PACKAGES[package]
    out = {}
    for path in sorted(root.rglob("*.py")):
        parts = path.relative_to(root).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join((package, *parts))] = path
    return out


ALL = {**modules("bowsim_core"), **modules("bowsim_nodes")}


def imports(name: str, path: Path) -> set[str]:
    """The modules of ``ALL`` that ``name`` imports (a name imported from a package is that
    package's submodule if there is one, else the package)."""
    found = set()
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package.split(".")[:len(package.split(".")) - node.level + 1]
                                + ([base] if base else []))
            for a in node.names:
                found.add(f"{base}.{a.name}" if f"{base}.{a.name}" in ALL else base)
    return {m for m in found if m in ALL and m != name}


GRAPH = {name: imports(name, path) for name, path in ALL.items()}


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []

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


def test_the_graph_sees_function_level_imports():
    """The checks below would miss nothing: a function-level import is an edge."""
    assert "bowsim_core.model.full" in GRAPH["bowsim_core.model.simulator"]
    assert len(ALL) > 50 and sum(map(len, GRAPH.values())) > 150
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


@pytest.mark.parametrize("package", sorted(PACKAGES))
def test_no_import_cycle(package):
    found = cycles({k: {m for m in v if m.startswith(package)}
                    for k, v in GRAPH.items() if k.startswith(package)})
    assert found == [], "import cycles: " + "; ".join(" <-> ".join(c) for c in found)


WINGS = ("top", "io", "model", "gesture", "analysis", "views", "cli")
"""bowsim_core's wings, lowest first (docs/architecture.md): each imports only from below.
"top" is ``errors`` and ``jit_cache`` (the package ``__init__`` loads its public names
lazily, by name, and is left out)."""


def wing(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[1] in WINGS else "top"


def test_each_wing_imports_only_from_the_wings_below():
    found = sorted(f"{a} -> {b}" for a, deps in GRAPH.items() for b in deps
                   if a.startswith("bowsim_core.") and b.startswith("bowsim_core.")
                   and WINGS.index(wing(b)) > WINGS.index(wing(a)))
    assert {wing(m) for m in ALL if m.startswith("bowsim_core.")} == set(WINGS)
    assert found == [], "imports from a higher wing: " + "; ".join(found)


def test_no_node_module_imports_another():
    nodes = {m for m in ALL if m.startswith("bowsim_nodes.") and m.endswith("_node")}
    assert len(nodes) == 6
    found = {m: sorted(GRAPH[m] & nodes) for m in sorted(nodes) if GRAPH[m] & nodes}
    assert found == {}, f"node modules importing node modules: {found}"


def test_bowsim_core_imports_no_ros():
    found = {}
    for name, path in ALL.items():
        if not name.startswith("bowsim_core"):
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            bad = [n for n in names if n.split(".")[0] in ROS]
            if bad:
                found.setdefault(name, []).extend(bad)
    assert found == {}, f"bowsim_core modules importing ROS packages: {found}"


def test_every_module_with_cached_kernels_keys_the_cache_first():
    """``jit_cache.configure()`` runs before the first ``cache=True`` decorator of a module."""
    users = []
    for name, path in ALL.items():
        text = path.read_text()
        if name.startswith("bowsim_core") and "njit(cache=True" in text:
            lines = text.splitlines()
            first = next(i for i, line in enumerate(lines) if "njit(cache=True" in line)
            call = next((i for i, line in enumerate(lines)
                         if line.startswith("jit_cache.configure()")), None)
            assert call is not None and call < first, name
            users.append(name)
    assert len(users) >= 10


def test_import_has_no_side_effects_and_keeps_the_public_names():
    """``import bowsim_core`` keys no cache and loads no numba; the README's names come from
    the package itself; the first kernel module keys the cache."""
    import os
    import subprocess
    import sys

    code = ("import os, sys, bowsim_core\n"
            "assert 'NUMBA_CACHE_DIR' not in os.environ and 'numba' not in sys.modules\n"
            "from bowsim_core import ModelParams, classify_run, simulate, Simulator\n"
            "assert simulate.__module__ == 'bowsim_core.model.simulator'\n"
            "print(os.environ['NUMBA_CACHE_DIR'])\n")
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "numba" in proc.stdout
    with pytest.raises(AttributeError, match="no attribute 'simulat'"):
        import bowsim_core

        bowsim_core.simulat  # noqa: B018


def test_the_controls_triple_has_one_order():
    """F, v_b, beta: the `Controls` fields, and the keyword-only controls of `simulate`,
    `Simulator.step` and `validate_controls` (a positional call would swap F and v_b)."""
    import inspect

    from bowsim_core.model.params import Controls, validate_controls
    from bowsim_core.model.simulator import Simulator, simulate

    assert Controls._fields == ("F", "v_b", "beta")
    for fn in (simulate, Simulator.step, validate_controls):
        params = inspect.signature(fn).parameters
        names = [n for n, p in params.items() if p.kind == p.KEYWORD_ONLY]
        assert names[:3] == ["F", "v_b", "beta"], fn.__qualname__
