"""The package's import graph: no cycle, no upward import, imports at the top of modules.

Read with ``ast`` from the source (nothing is imported), so the test sees every import, lazy
ones included. The layers are README's "Architecture" section (bottom to top); a module may
import its own layer and the layers below, never one above.
"""
import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "openess_lite"

# top-level module or sub-package of openess_lite -> layer (0 = bottom)
LAYERS = {
    "": 0, "events": 0, "safe_io": 0, "_simulate_numba": 0, "paper_numbers": 0,
    "simulate": 1, "encodings": 1, "datasets": 1, "synthetic": 1,
    "clip": 2, "superpixels": 2, "models": 2, "losses": 2, "_loss_checks": 2,
    "cache": 3, "frozen_teachers": 3, "train": 3, "train_config": 3, "distill_data": 3, "distributed": 3, "evaluate": 3,
    "experiments": 4, "recipes": 4,
    "viz": 5, "widgets": 5, "cli": 5, "commands": 5, "reproduce": 5, "assignments": 5, "grade": 5,
}
LAYER_NAMES = ("events, safe_io, paper_numbers", "data (simulate, encodings, datasets, synthetic)",
               "clip, superpixels, models, losses",
               "cache, frozen_teachers, train, train_config, distill_data, distributed, evaluate",
               "experiments, recipes", "viz, widgets, cli, commands, reproduce, assignments, grade")

# Imports allowed inside functions: heavy or optional dependencies only, each with its reason.
LAZY_OK = {
    "numba": "optional fast path (pip install numba); compiles on first use",
    "_simulate_numba": "the simulator's numba kernels: imported only when numba is there",
    "_voxel_numba": "the voxel grid's numba kernel: imported only when numba is there",
    "segment_anything": "optional SAM superpixels (pip install segment_anything)",
    "hdf5plugin": "registers HDF5's Blosc filter; real DSEC files need it, others open without",
}


def module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(["openess_lite", *parts])


def package_modules() -> dict:
    return {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def resolve(module: str, is_package: bool, node: ast.ImportFrom) -> str:
    """The absolute module name of a relative ``from`` import."""
    base = module.split(".") if is_package else module.split(".")[:-1]
    if node.level > 1:
        base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def imports_of(path: Path, modules: dict):
    """``(target module, line, inside a function)`` for every import of the package's own modules,
    and ``(top name, line)`` of every third-party / stdlib import made inside a function."""
    module = module_name(path)
    tree = ast.parse(path.read_text(), filename=str(path))
    own, lazy = [], []
    in_function = set()
    for fn in ast.walk(tree):
        if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
            in_function.update(id(n) for n in ast.walk(fn) if n is not fn)
    for node in ast.walk(tree):
        inner = id(node) in in_function
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] == "openess_lite":
                    own.append((alias.name, node.lineno, inner))
                elif inner:
                    lazy.append((alias.name.split(".")[0], node.lineno))
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0 and (node.module or "").split(".")[0] != "openess_lite":
                if inner and node.module != "__future__":
                    lazy.append((node.module.split(".")[0], node.lineno))
                continue
            target = resolve(module, path.name == "__init__.py", node) if node.level else node.module
            for alias in node.names:   # `from . import clip` imports a module, `from . import X` a name
                sub = f"{target}.{alias.name}"
                own.append((sub if sub in modules else target, node.lineno, inner))
                if inner and (sub if sub in modules else target).split(".")[-1] in LAZY_OK:
                    lazy.append(((sub if sub in modules else target).split(".")[-1], node.lineno))
    return own, lazy


def layer(module: str) -> int:
    top = module.split(".")[1] if "." in module else ""
    if top not in LAYERS:
        raise KeyError(top)
    return LAYERS[top]


@pytest.fixture(scope="module")
def graph():
    modules = package_modules()
    edges, lazy = {}, {}
    for name, path in modules.items():
        own, lz = imports_of(path, modules)
        edges[name] = own
        lazy[name] = lz
    return modules, edges, lazy


def test_every_module_has_a_layer(graph):
    modules, _, _ = graph
    unknown = sorted({m.split(".")[1] for m in modules if "." in m} - set(LAYERS))
    assert not unknown, (f"new top-level module(s) {unknown}: give each a layer in LAYERS here and in "
                         "README's Architecture section")


def test_no_upward_import(graph):
    _, edges, _ = graph
    upward = [f"{src}:{line} imports {dst} (layer {layer(dst)} '{LAYER_NAMES[layer(dst)]}' is above "
              f"layer {layer(src)} '{LAYER_NAMES[layer(src)]}')"
              for src, targets in edges.items() for dst, line, _ in targets if layer(dst) > layer(src)]
    assert not upward, "upward imports:\n" + "\n".join(upward)


def strongly_connected(nodes, succ):
    """Tarjan's algorithm: the strongly connected components of a directed graph."""
    index, low, stack, on_stack, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in succ.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            out.append(sorted(comp))

    for v in nodes:
        if v not in index:
            visit(v)
    return out


def test_no_import_cycle(graph):
    modules, edges, _ = graph
    succ = {src: {dst for dst, _, _ in targets if dst in modules and dst != src} for src, targets in edges.items()}
    cycles = [c for c in strongly_connected(sorted(modules), succ) if len(c) > 1]
    assert not cycles, "import cycles:\n" + "\n".join(" <-> ".join(c) for c in cycles)


def test_imports_at_module_top(graph):
    _, edges, lazy = graph
    inner = [f"{src}:{line} imports {dst} inside a function" for src, targets in edges.items()
             for dst, line, is_inner in targets
             if is_inner and dst.split(".")[-1] not in LAZY_OK]
    inner += [f"{src}:{line} imports {name} inside a function" for src, names in lazy.items()
              for name, line in names if name not in LAZY_OK]
    assert not inner, ("imports belong at the top of the module (lazy only for a heavy optional "
                       "dependency: add it to LAZY_OK with its reason):\n" + "\n".join(inner))


def test_the_checks_can_fail():
    # the cycle finder and the layer map on hand-made examples (so the tests above are not vacuous)
    assert strongly_connected(["a", "b", "c"], {"a": {"b"}, "b": {"a"}, "c": {"a"}}) == [["a", "b"], ["c"]]
    assert layer("openess_lite.cli") > layer("openess_lite.experiments.study") > layer("openess_lite.train")
    assert layer("openess_lite.models.event_seg") > layer("openess_lite.datasets.splits") > layer("openess_lite.events")
