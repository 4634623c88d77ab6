"""The import structure of the package (design.md §1, "Layering rules"), read with ``ast`` from
the source: every ``import`` and ``from … import`` anywhere in a module (function-level
imports included; ``TYPE_CHECKING`` blocks too) is an edge of the module graph.

Rules, each its own test so that one broken rule does not hide the others, and each reporting
every violation it finds:

* no import cycle among rhodec_mav modules;
* nothing in rhodec_mav imports sitl_mock;
* nothing outside rhodec_mav/cli (in rhodec_mav, sitl_mock, benchmarks) imports rhodec_mav.cli;
* rhodec_mav.runtime imports nothing of rhodec_mav.experiments, and experiments nothing of
  runtime (siblings);
* rhodec_mav.runtime.agent does not import rhodec_mav.runtime.ground_station, not even
  through another module;
* the layer order model → belief → policy → planners → domains → experiments / runtime → cli:
  a module never imports one of a higher layer.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: Layer of each rhodec_mav module (by the longest matching prefix); a module imports only
#: modules of its own layer or below.
LAYERS = {
    "rhodec_mav.extras": 0,  # the optional-dependency guard, imports nothing of the package
    "rhodec_mav.logs": 0,  # logging setup (stdlib only), used by every entry point
    "rhodec_mav.log_formats": 0,  # the formatters of rhodec_mav.logs (stdlib only)
    "rhodec_mav.digest": 0,  # SHA-256 objects of model_hash (stdlib only)
    "rhodec_mav.missions": 0,  # package data (the mission files) and their lookup
    "rhodec_mav.model": 0,
    "rhodec_mav.factored": 0,  # per-agent observation factors (arrays only, below model)
    "rhodec_mav.sparse": 0,  # numpy CSR transitions (arrays only, below model)
    "rhodec_mav.uncertainty": 0,  # g functions, Objective, ModelError (re-exported by model)
    "rhodec_mav.sampling": 0,
    "rhodec_mav.belief": 1,
    "rhodec_mav.returns": 1,
    "rhodec_mav.policy": 2,
    "rhodec_mav.evaluation": 2,  # evaluate_batch's and simulate_episodes' results (policy's)
    "rhodec_mav.graph_mc": 2,  # policy graphs and their batched Monte Carlo (uses policy)
    "rhodec_mav.planners": 3,
    "rhodec_mav.domains": 4,
    "rhodec_mav.mission": 4,
    "rhodec_mav.errors": 4,
    "rhodec_mav.experiments": 5,
    "rhodec_mav.runtime": 5,
    "rhodec_mav.cli": 6,
    "rhodec_mav.__main__": 6,
}
#: The package itself (``rhodec_mav/__init__.py``) is the public facade: it re-exports names of
#: every layer (imported on first use), so it sits on top, beside the CLI, and only the CLI may
#: import it. Matched exactly, so that it is no catch-all for a module missing from LAYERS.
FACADE = ("rhodec_mav", 6)
LAYER_NAMES = ("model", "belief", "policy", "planners", "domains", "experiments/runtime", "cli")


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def source_modules(*tops: str) -> dict[str, Path]:
    """Module name → file of every .py file under the given top-level folders."""
    out = {}
    for top in tops:
        for path in sorted((ROOT / top).rglob("*.py")):
            out[module_name(path)] = path
    return out


def imported(path: Path, name: str, known: set[str]) -> Iterator[tuple[str, int]]:
    """(module imported, line) for every import in the file; ``from X import Y`` names X.Y when
    that is a module of ``known``, else X. Relative imports are resolved against ``name``."""
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, node.lineno
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join([*anchor, base] if base else anchor)
            for alias in node.names:
                full = f"{base}.{alias.name}"
                yield (full if full in known else base), node.lineno


def graph(*tops: str) -> tuple[dict[str, Path], dict[str, list[tuple[str, int]]]]:
    mods = source_modules(*tops)
    known = set(mods) | set(source_modules("rhodec_mav", "sitl_mock"))
    return mods, {m: list(imported(p, m, known)) for m, p in mods.items()}


def within(name: str, prefix: str) -> bool:
    return name == prefix or name.startswith(prefix + ".")


def layer(name: str) -> int | None:
    if name == FACADE[0]:
        return FACADE[1]
    best = max((p for p in LAYERS if within(name, p)), key=len, default=None)
    return None if best is None else LAYERS[best]


def where(mods: dict[str, Path], m: str, line: int) -> str:
    return f"{mods[m].relative_to(ROOT)}:{line}"


def find_cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (or a self-import), each
    as a sorted list (Tarjan's algorithm, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = 0
    for root in sorted(edges):
        if root in index:
            continue
        work = [(root, iter(sorted(edges[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            for w in it:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(edges.get(w, ())))))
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
                    if len(comp) > 1 or v in edges.get(v, ()):
                        out.append(sorted(comp))
    return out


def report(violations: list[str]) -> None:
    assert not violations, f"{len(violations)} violation(s):\n" + "\n".join(violations)


def test_the_graph_is_read():
    mods, imports = graph("rhodec_mav")
    assert "rhodec_mav.runtime.ground_station" in mods and "rhodec_mav.model" in mods
    gs = {m for m, _ in imports["rhodec_mav.runtime.ground_station"]}
    assert "rhodec_mav.runtime.settings" in gs and "rhodec_mav.runtime.messages" in gs
    # a function-level import is an edge too (the planner is imported inside solve_epoch)
    assert "rhodec_mav.planners" in {m for m, _ in imports["rhodec_mav.runtime.epoch_planning"]}
    assert all(layer(m) is not None for m in mods), [m for m in mods if layer(m) is None]


def test_cycle_finder_finds_a_cycle():
    assert find_cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert find_cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycle_in_rhodec_mav():
    mods, imports = graph("rhodec_mav")
    edges = {m: {i for i, _ in imps if i in mods and i != m} for m, imps in imports.items()}
    report([" → ".join(c) for c in find_cycles(edges)])


def test_rhodec_mav_never_imports_sitl_mock():
    mods, imports = graph("rhodec_mav")
    report([f"{where(mods, m, line)}: {m} imports {i}" for m, imps in imports.items()
            for i, line in imps if within(i, "sitl_mock")])


#: Entry points that are the CLI under another name (``python -m rhodec_mav`` is rhodec-gcs).
CLI_ENTRY_POINTS = ("rhodec_mav.__main__",)


def test_nothing_outside_cli_imports_cli():
    mods, imports = graph("rhodec_mav", "sitl_mock", "benchmarks")
    report([f"{where(mods, m, line)}: {m} imports {i}" for m, imps in imports.items()
            if not within(m, "rhodec_mav.cli") and m not in CLI_ENTRY_POINTS
            for i, line in imps if within(i, "rhodec_mav.cli")])


@pytest.mark.parametrize(("importer", "imported_pkg"), [
    ("rhodec_mav.runtime", "rhodec_mav.experiments"),
    ("rhodec_mav.experiments", "rhodec_mav.runtime"),
])
def test_runtime_and_experiments_do_not_import_each_other(importer, imported_pkg):
    mods, imports = graph("rhodec_mav")
    report([f"{where(mods, m, line)}: {m} imports {i}" for m, imps in imports.items()
            if within(m, importer) for i, line in imps if within(i, imported_pkg)])


def test_the_agent_does_not_import_the_ground_station():
    mods, imports = graph("rhodec_mav")
    start = "rhodec_mav.runtime.agent"
    seen, todo, via = {start}, [start], {start: ""}
    while todo:
        m = todo.pop()
        for i, _ in imports.get(m, ()):
            if i in mods and i not in seen:
                seen.add(i)
                via[i] = m
                todo.append(i)
    target = "rhodec_mav.runtime.ground_station"
    path = [target]
    while target in via and via[path[-1]]:
        path.append(via[path[-1]])
    report([] if target not in seen else [" ← ".join(path)])


def test_layer_order():
    mods, imports = graph("rhodec_mav")
    bad = []
    for m, imps in imports.items():
        lm = layer(m)
        for i, line in imps:
            li = layer(i)
            if lm is not None and li is not None and li > lm:
                bad.append(f"{where(mods, m, line)}: {m} ({LAYER_NAMES[lm]}) imports {i} "
                           f"({LAYER_NAMES[li]})")
    report(bad)
