"""The package graph follows the pipeline: no cycle, no import against its direction.

Every ``import`` of every module (also those inside functions, which hide a cycle from the
interpreter) is read from the source with :mod:`ast`. Layers, lowest first; a package may
import only packages of lower layers (and itself)::

    taqs (kernel: errors, progress, rotation)
    flightlog
    estimation, controller
    sysid, sim
    replay
    pipeline
    report
    fleet
    taqs.cli (the command line, on top of everything)

Run: ``python -m pytest tests/test_architecture.py -q`` (prints the offending imports).
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

#: package -> layer (higher may import lower)
LAYERS = {"taqs": 0, "flightlog": 1, "estimation": 2, "controller": 2, "sysid": 3, "sim": 3,
          "replay": 4, "pipeline": 5, "report": 6, "fleet": 7, "taqs.cli": 8}


def _package(module: str) -> str | None:
    if module.startswith("taqs.cli") or module == "taqs.__main__":
        return "taqs.cli"
    top = module.split(".")[0]
    return top if top in LAYERS else None


def _imports() -> list[tuple[str, str, str, int]]:
    """(importing package, imported package, file, line) for every cross-package import."""
    out = []
    for pkg in LAYERS:
        folder = ROOT / pkg.replace(".", "/")
        for path in sorted(folder.rglob("*.py")):
            rel = path.relative_to(ROOT)
            mod = ".".join(rel.with_suffix("").parts)
            src = _package(mod)
            if src != pkg:
                continue  # taqs/cli files are listed under taqs.cli only
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                names: list[str] = []
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    names = [node.module]
                for name in names:
                    dst = _package(name)
                    if dst is not None and dst != src:
                        out.append((src, dst, str(rel), node.lineno))
    return out


def test_no_import_against_the_pipeline() -> None:
    bad = [f"{f}:{line}: {src} imports {dst}" for src, dst, f, line in _imports()
           if LAYERS[dst] >= LAYERS[src]]
    assert not bad, "imports against the layers:\n" + "\n".join(bad)


def test_no_package_cycle() -> None:
    graph: dict[str, set[str]] = {p: set() for p in LAYERS}
    for src, dst, _, _ in _imports():
        graph[src].add(dst)
    state: dict[str, int] = {}

    def visit(p: str, path: list[str]) -> list[str] | None:
        state[p] = 1
        for q in sorted(graph[p]):
            if state.get(q) == 1:
                return [*path, p, q]
            if q not in state and (cyc := visit(q, [*path, p])) is not None:
                return cyc
        state[p] = 2
        return None

    for p in LAYERS:
        if p not in state:
            cyc = visit(p, [])
            assert cyc is None, "package cycle: " + " -> ".join(cyc)
