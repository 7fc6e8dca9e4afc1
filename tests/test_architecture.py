"""The import contract, checked from the source: layers import only downward, and no module cycles.

    apps → io → scene → sim → brushes → base (errors, host, material, version) → kernels

A module may import from its own layer and any layer below it, never above; the package's
``__init__`` is the public facade and sits above every layer. Function-level imports count too.
"""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LAYERS = ["kernels", "base", "brushes", "sim", "scene", "io", "apps"]
BASE = {"errors", "host", "material", "version"}
# Imported only where used, never at module level in the core (a GPU machine may have only warp and numpy).
HEAVY = {"pxr", "trimesh", "pydantic", "pyvista", "dask", "distributed", "matplotlib"}


def modules():
    """module name -> source path, for warp_kelvin/ and kernels/ (installed as warp_kelvin.kernels)."""
    out = {}
    for path in sorted((ROOT / "warp_kelvin").rglob("*.py")):
        parts = path.relative_to(ROOT).with_suffix("").parts
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    for path in sorted((ROOT / "kernels").glob("*.py")):
        name = "warp_kelvin.kernels" + ("" if path.stem == "__init__" else f".{path.stem}")
        out[name] = path
    return out


def layer(module):
    parts = module.split(".")
    if len(parts) == 1 or parts[1] == "__main__":
        return len(LAYERS)  # the facade and ``python -m warp_kelvin``
    if parts[1] in BASE:
        return LAYERS.index("base")
    return LAYERS.index(parts[1])


def imports(module, path):
    """(imported warp_kelvin module, line, at module level?) of every import in ``path``."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = module if path.stem == "__init__" else module.rpartition(".")[0]
    top_level = {id(node) for node in tree.body}
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            known = modules()
            names = [f"{target}.{a.name}" if f"{target}.{a.name}" in known else target for a in node.names]
        else:
            continue
        for name in names:
            found.append((name, node.lineno, id(node) in top_level))
    return found


def test_every_module_is_in_a_layer():
    for module in modules():
        assert 0 <= layer(module) <= len(LAYERS), module


def test_imports_go_only_downward():
    wrong = []
    for module, path in modules().items():
        for target, line, _ in imports(module, path):
            if target.split(".")[0] != "warp_kelvin" or target == module:
                continue
            if layer(target) > layer(module):
                where = LAYERS[layer(module)] if layer(module) < len(LAYERS) else "facade"
                wrong.append(f"{path.relative_to(ROOT)}:{line}: {module} ({where}) imports {target}")
    assert not wrong, "\n".join(wrong)


def find_cycle(graph):
    """A cycle of the directed graph {node: set of nodes} as a list (first node repeated), or None."""
    state, stack = {}, []

    def visit(node):
        state[node] = "open"
        stack.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == "open":
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state:
                found = visit(nxt)
                if found:
                    return found
        stack.pop()
        state[node] = "done"
        return None

    for node in sorted(graph):
        if node not in state:
            found = visit(node)
            if found:
                return found
    return None


def test_no_import_cycles():
    graph = {module: set() for module in modules()}
    for module, path in modules().items():
        for target, _, top in imports(module, path):
            while target not in graph and "." in target:
                target = target.rpartition(".")[0]
            if top and target in graph and target != module and not module.startswith(target + "."):
                graph[module].add(target)
    assert sum(len(v) for v in graph.values()) > 50  # the graph was really built
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle: " + " → ".join(cycle)


def test_the_cycle_finder_finds_a_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]


def test_core_modules_import_heavy_dependencies_only_where_used():
    """Module-level imports of pxr, trimesh, pydantic, pyvista, dask, matplotlib are allowed only in
    the modules that exist to use them (the schema, the preview, the farm, the figures)."""
    allowed = {"warp_kelvin.scene.schema": {"pydantic"}, "warp_kelvin.io.preview": {"pyvista"},
               "warp_kelvin.apps.farm": {"dask", "distributed"}, "warp_kelvin.apps.figures": {"matplotlib"}}
    wrong = []
    for module, path in modules().items():
        tree = ast.parse(path.read_text())
        for node in tree.body:
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module or ""] if isinstance(node, ast.ImportFrom) and not node.level else []
            for name in names:
                top = name.split(".")[0]
                if top in HEAVY and top not in allowed.get(module, set()):
                    wrong.append(f"{path.relative_to(ROOT)}:{node.lineno}: {name}")
    assert not wrong, "\n".join(wrong)


def test_the_contract_catches_an_upward_import(tmp_path, monkeypatch):
    """The checker itself: an upward import in a copy of a module is reported."""
    source = (ROOT / "warp_kelvin" / "brushes" / "classic.py").read_text()
    fake = tmp_path / "classic.py"
    fake.write_text(source + "\nfrom ..sim import packing\n")
    found = [t for t, _, _ in imports("warp_kelvin.brushes.classic", fake)]
    assert "warp_kelvin.sim.packing" in found
    assert layer("warp_kelvin.sim.packing") > layer("warp_kelvin.brushes.classic")


def test_every_warp_kernel_and_function_lives_in_kernels():
    """``@wp.kernel`` and ``@wp.func`` (and ``wp.launch``'s launchers) belong in kernels/: the host
    packages only call the launchers there."""
    wrong = []
    for module, path in modules().items():
        if module.startswith("warp_kelvin.kernels"):
            continue
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                for dec in node.decorator_list:
                    target = dec.func if isinstance(dec, ast.Call) else dec
                    name = ast.unparse(target)
                    if name.startswith("wp.") and name.split(".")[-1].startswith(("kernel", "func")):
                        wrong.append(f"{path.relative_to(ROOT)}:{node.lineno}: @{name} {node.name}")
            if isinstance(node, ast.Call) and ast.unparse(node.func) == "wp.launch":
                wrong.append(f"{path.relative_to(ROOT)}:{node.lineno}: wp.launch")
    assert not wrong, "\n".join(wrong)
