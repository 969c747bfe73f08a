"""The host package's imports flow one way: from the commands down to the device code.

Every ``import`` of every module is read from its source (those inside functions too),
so an import placed in a function cannot hide a cycle.  The layers, lowest first:

* ``kernels``: device code (``dpwarp.kernels``), which imports no host module;
* ``base``: parameters, devices, the host grid, files, colours, text, progress, memory;
* ``jobs``: what a tile job is and the map kinds' jobs (and trajectories);
* ``engine``: the scheduler, the tile store, Dask;
* ``kinds``: the map kinds (``dpwarp.kinds``: one module a kind with its options, colour
  scale, legend, arguments and description, and their registry);
* ``outputs``: results with pictures, figures, atlases, pyramids, videos, tiled runs;
* ``cli``: the commands, the benchmark, the explorer, the package's lazy facade.

A module may import its own layer or any layer below it, and no import cycle may exist.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

LAYERS = ["kernels", "base", "jobs", "engine", "kinds", "outputs", "cli"]

#: layer of each host module (a package's modules take the package's entry unless named)
LAYER_OF = {
    "dpwarp.kernels": "kernels",
    "dpwarp.version": "base",
    "dpwarp.params": "base",
    "dpwarp.lagrangian": "base",
    "dpwarp.systems": "base",
    "dpwarp.devices": "base",
    "dpwarp.grid": "base",
    "dpwarp.progress": "base",
    "dpwarp.memory": "base",
    "dpwarp.output": "base",
    "dpwarp.render": "base",
    "dpwarp.typeset": "base",
    "dpwarp.videofile": "base",
    "dpwarp.tile_job": "jobs",
    "dpwarp.map_jobs": "jobs",
    "dpwarp.trajectory": "jobs",
    "dpwarp.engine": "engine",
    "dpwarp.tilestore": "engine",
    "dpwarp.cluster": "engine",
    "dpwarp.kinds": "kinds",
    "dpwarp.figure": "outputs",
    "dpwarp.result": "outputs",
    "dpwarp.maps": "outputs",
    "dpwarp.flipmap": "outputs",
    "dpwarp.pyramid": "outputs",
    "dpwarp.tiled_run": "outputs",
    "dpwarp.atlas": "outputs",
    "dpwarp.animate": "outputs",
    "dpwarp.volume": "outputs",
    "dpwarp.boundary": "outputs",
    "dpwarp.section": "outputs",
    "dpwarp.cli": "cli",
    "dpwarp.bench": "cli",
    "dpwarp.explore": "cli",
    "dpwarp.__main__": "cli",
    "dpwarp": "cli",
}


def host_modules() -> dict[str, Path]:
    """``{module name: source file}`` of dpwarp/ and of kernels/ (shipped as dpwarp.kernels)."""
    out = {}
    for base, pkg in ((ROOT / "dpwarp", "dpwarp"), (ROOT / "kernels", "dpwarp.kernels")):
        for f in sorted(base.rglob("*.py")):
            parts = list(f.relative_to(base).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            if "kernels" in parts and base.name == "dpwarp":
                continue  # a source checkout's link dpwarp/kernels -> ../kernels
            out[".".join([pkg, *parts])] = f
    return out


def imports_of(name: str, path: Path, known: set[str]) -> set[str]:
    """The host modules ``name`` imports anywhere in its source (module or function level)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        targets = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            # ``from pkg import sub`` imports the module pkg.sub; ``from mod import name`` imports mod
            targets = [f"{mod}.{a.name}" if f"{mod}.{a.name}" in known else mod for a in node.names]
        for t in targets:
            # the longest known module that t names (``from .maps import X`` -> dpwarp.maps)
            while t and t not in known:
                t = t.rpartition(".")[0]
            if t and t != name:
                found.add(t)
    return found


def layer(module: str) -> str:
    m = module
    while m not in LAYER_OF:
        m = m.rpartition(".")[0]
        assert m, f"{module} has no layer in LAYER_OF: give it one"
    return LAYER_OF[m]


def import_graph() -> dict[str, set[str]]:
    mods = host_modules()
    known = set(mods)
    return {m: imports_of(m, p, known) for m, p in mods.items()}


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan, iterative)."""
    index, low, on, stack, out, counter = {}, {}, set(), [], [], [0]
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter[0]
        counter[0] += 1
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            for w in it:
                if w not in index:
                    index[w] = low[w] = counter[0]
                    counter[0] += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(graph.get(w, ())))))
                    break
                if w in on:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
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
    return out


def test_the_import_graph_is_read_from_every_import():
    g = import_graph()
    # a function-level import is seen (the CLI's lazy imports, for example)
    assert "dpwarp.engine" in g["dpwarp.tiled_run"]
    assert "dpwarp.kernels.driver" in g["dpwarp.map_jobs"]
    assert g["dpwarp.version"] == set()


def test_the_cycle_finder_finds_a_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycle():
    assert cycles(import_graph()) == []


def test_imports_flow_down_the_layers():
    g = import_graph()
    upward = [f"{m} ({layer(m)}) imports {t} ({layer(t)})" for m, targets in g.items() for t in sorted(targets)
              if LAYERS.index(layer(t)) > LAYERS.index(layer(m))]
    assert upward == []


def test_device_code_imports_no_host_module():
    g = import_graph()
    assert {m: t for m, targets in g.items() if m.startswith("dpwarp.kernels")
            for t in targets if not t.startswith("dpwarp.kernels")} == {}
