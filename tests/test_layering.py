"""The package's layering holds: sim (no torch) -> envs -> transforms / models -> data -> train -> eval.

Read from the source (every ``import`` statement, function-level ones included, so a lazy import
cannot hide a cycle): no module imports a higher layer, and no two modules import each other,
directly or through others.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: module prefix -> layer (the longest matching prefix wins); a module may import its own layer and below
LAYERS = {
    "prism_rl": 0, "prism_rl.keys": 0, "prism_rl.io": 0, "prism_rl.hparams": 0, "prism_rl.validation": 0,
    "prism_rl.launch": 0, "prism_rl.invocation": 0,
    "prism_rl.sim": 1,
    "prism_rl.envs": 2, "prism_rl.gym_env": 2,
    "prism_rl.transforms": 3, "prism_rl.models": 3, "prism_rl.objectives": 3, "prism_rl.metrics": 3,
    "prism_rl.data": 4,
    "prism_rl.train": 5,
    "prism_rl.eval": 6, "prism_rl.headroom": 6,
    "prism_rl.cli": 7, "prism_rl.bench": 7, "prism_rl.commands": 7, "prism_rl.__main__": 7,
}
#: boundaries inside one layer or across it that the layer numbers do not express
FORBIDDEN = {
    "prism_rl.transforms": ("prism_rl.sim",),
    "prism_rl.models": ("prism_rl.sim", "prism_rl.envs", "prism_rl.transforms"),
}


def _modules() -> dict[str, Path]:
    mods = {}
    for path in sorted((ROOT / "prism_rl").rglob("*.py")):
        parts = list(path.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        mods[".".join(parts)] = path
    return mods


def _imports(path: Path, mods: dict[str, Path]) -> set[str]:
    """prism_rl modules that ``path`` imports (``from pkg import mod`` counts ``pkg`` and ``pkg.mod``)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
            out |= {f"{node.module}.{a.name}" for a in node.names}
    return {m for m in out if m in mods}


def _prefix(name: str, table) -> str | None:
    matches = [p for p in table if name == p or name.startswith(p + ".")]
    return max(matches, key=len) if matches else None


def _graph() -> dict[str, set[str]]:
    mods = _modules()
    return {name: _imports(path, mods) - {name} for name, path in mods.items()}


def test_every_module_has_a_layer():
    assert [m for m in _graph() if _prefix(m, LAYERS) is None] == []


def test_nothing_imports_upward_or_across_a_boundary():
    bad = []
    for mod, deps in _graph().items():
        layer = LAYERS[_prefix(mod, LAYERS)]
        for dep in sorted(deps):
            if LAYERS[_prefix(dep, LAYERS)] > layer:
                bad.append(f"{mod} -> {dep}")
            rule = _prefix(mod, FORBIDDEN)
            if rule and _prefix(dep, dict.fromkeys(FORBIDDEN[rule])):
                bad.append(f"{mod} -> {dep} (forbidden)")
    assert bad == []


def test_no_import_cycles():
    graph = _graph()
    # Tarjan's strongly connected components: a component of more than one module is a cycle
    index, low, stack, on_stack, cycles = {}, {}, [], set(), []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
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

    for v in sorted(graph):
        if v not in index:
            visit(v)
    assert cycles == []


def test_the_checker_sees_a_lazy_cycle(tmp_path, monkeypatch):
    """The checks can fail: a function-level import back into a module's importer is a cycle."""
    pkg = tmp_path / "prism_rl"
    (pkg / "eval").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "eval" / "__init__.py").write_text("")
    (pkg / "eval" / "a.py").write_text("from prism_rl.eval import b\n")
    (pkg / "eval" / "b.py").write_text("def f():\n    from prism_rl.eval.a import x\n")
    (pkg / "sim.py").write_text("def f():\n    import prism_rl.eval.a\n")
    monkeypatch.setitem(globals(), "ROOT", tmp_path)
    graph = _graph()
    assert graph["prism_rl.eval.a"] == {"prism_rl.eval", "prism_rl.eval.b"}
    assert "prism_rl.eval.a" in graph["prism_rl.eval.b"]
    with pytest.raises(AssertionError, match="prism_rl.eval.a"):
        test_no_import_cycles()
    with pytest.raises(AssertionError, match="prism_rl.sim -> prism_rl.eval.a"):
        test_nothing_imports_upward_or_across_a_boundary()
