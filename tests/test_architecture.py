"""The architecture as tests: one installed package, imports that follow the pipeline, a pinned API.

Every ``import`` of every module (also those inside functions, which hide a cycle from the
interpreter) is read from the source with :mod:`ast`. Layers, lowest first; a package may import
only packages of lower layers (and itself)::

    taqs (core/: the kernel: errors, progress, rotation)
    flightlog
    estimation, controller
    sysid, sim
    replay
    pipeline
    report
    fleet
    testing, taqs.cli (cli/: the command line, on top of everything)

``python tests/test_architecture.py`` prints the package import graph (the command that shows
there is no arrow against the pipeline and no cycle); ``python -m pytest
tests/test_architecture.py`` fails on the first one, naming the file and line.
"""

from __future__ import annotations

import ast
import importlib
import importlib.util
import os
import re
import subprocess
import sys
import zipfile
from collections import defaultdict
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

#: repository folder -> layer: a package may import itself and packages of lower layers only.
#: `core/` is the `taqs` package root (the kernel); `cli/` is the command line at the edge.
LAYER = {"core": 0, "flightlog": 1, "estimation": 2, "controller": 2, "sysid": 3, "sim": 3,
         "replay": 4, "pipeline": 5, "report": 6, "fleet": 7, "testing": 8, "cli": 8}
LAYERS = list(LAYER)
#: folders of the repository -> installed package
INSTALLED = {"core": "taqs", **{f: f"taqs.{f}" for f in LAYERS if f != "core"}}
#: entry points at the very top: `python -m taqs` runs the CLI
EXEMPT = {("core", "__main__.py")}
#: the kernel's public modules (core/), named in the docs as ``errors.X``, ``rotation.X``
CORE_MODULES = ["errors", "progress", "rotation", "userfiles"]


def _folders() -> list[str]:
    return [f for f in LAYERS if (ROOT / f / "__init__.py").exists()]


def _stage_of(module: str) -> str | None:
    """The repository folder a dotted import lands in (None: not ours)."""
    parts = module.split(".")
    if parts[0] != "taqs":
        return None
    if len(parts) > 1 and parts[1] in LAYERS and parts[1] != "core":
        return parts[1]
    return "core"


def import_graph() -> dict[tuple[str, str], list[str]]:
    """(importer folder, imported folder) -> the 'file:line' sites, for every taqs import."""
    edges: dict[tuple[str, str], list[str]] = defaultdict(list)
    for folder in _folders():
        for f in sorted((ROOT / folder).glob("*.py")):
            if (folder, f.name) in EXEMPT:
                continue
            tree = ast.parse(f.read_text(encoding="utf-8"))
            for node in ast.walk(tree):
                targets: list[str] = []
                if isinstance(node, ast.Import):
                    targets = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    if node.module == "taqs":   # from taqs import sysid, __version__
                        targets = [f"taqs.{a.name}" if a.name in LAYERS else "taqs"
                                   for a in node.names]
                    else:
                        targets = [node.module]
                for t in targets:
                    stage = _stage_of(t)
                    if stage is not None and stage != folder:
                        edges[(folder, stage)].append(f"{folder}/{f.name}:{node.lineno}")
    return edges


def test_no_import_against_the_pipeline() -> None:
    against = {f"{a} -> {b}": sites for (a, b), sites in import_graph().items()
               if LAYER[b] >= LAYER[a]}
    assert not against, f"imports against the pipeline's direction: {against}"


def test_no_package_cycle() -> None:
    graph: dict[str, set[str]] = defaultdict(set)
    for a, b in import_graph():
        graph[a].add(b)
    seen: dict[str, int] = {}

    def visit(n: str, path: list[str]) -> None:
        seen[n] = 1
        for m in sorted(graph[n]):
            if seen.get(m) == 1:
                raise AssertionError(f"package cycle: {' -> '.join(path + [n, m])}")
            if m not in seen:
                visit(m, path + [n])
        seen[n] = 2

    for n in sorted(graph):
        if n not in seen:
            visit(n, [])


def private_imports() -> list[str]:
    """'file:line: module' of every import of another package's private module (``_name``).

    A package may use its own private modules; another package -- and the CLI -- only the
    public names of its ``__init__.__all__`` (``from taqs.sim import VehicleParams``). Read
    with :mod:`ast`, imports inside functions included; ``from taqs.x import _y`` counts too.
    Tests and benchmarks are not checked: they test and time internals and may import any
    private module (new tests should use the public names where there are some).
    """
    out = []
    for folder in _folders():
        own = INSTALLED[folder]
        for f in sorted((ROOT / folder).glob("*.py")):
            tree = ast.parse(f.read_text(encoding="utf-8"))
            for node in ast.walk(tree):
                if isinstance(node, ast.Import):
                    mods = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    mods = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
                else:
                    continue
                for m in mods:
                    parts = m.split(".")
                    if parts[0] != "taqs":
                        continue
                    n = 2 if len(parts) > 1 and parts[1] in INSTALLED and parts[1] != "core" else 1
                    package, rest = ".".join(parts[:n]), parts[n:]
                    if package != own and any(p.startswith("_") and not p.startswith("__")
                                              for p in rest):
                        out.append(f"{folder}/{f.name}:{node.lineno}: {m}")
    return out


def test_no_import_of_another_packages_private_module() -> None:
    bad = private_imports()
    assert not bad, ("imports of another package's private module (use its public names, "
                     "export them from its __init__.__all__): " + "; ".join(bad))


#: the most lines of logic (non-blank, non-comment, non-docstring; a nested function's lines
#: count in its parent) a function of the installed package may have
MAX_LOGIC_LINES = 80
#: Compiled kernels (decorated with numba's ``njit``) are exempt up to this many: they are
#: written as straight-line scalar code on purpose (one loop body numba compiles without
#: calls, allocations or tuple returns in the hot path; the readable twins live beside them,
#: see docs/architecture.md), and splitting them would cost speed and risk their results.
MAX_KERNEL_LOGIC_LINES = 160
#: (file, function) allowed over MAX_LOGIC_LINES for now: empty (every function of the
#: pipeline path was split in issue 11). Kept for a split in progress: an entry that is no
#: longer long fails the test too, so the list cannot go stale.
KNOWN_LONG: set[tuple[str, str]] = set()


def logic_lines(node: ast.FunctionDef | ast.AsyncFunctionDef, lines: list[str]) -> int:
    """Lines of ``node`` that are not blank, not a comment and not its docstring."""
    doc: set[int] = set()
    first = node.body[0] if node.body else None
    if (isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant)
            and isinstance(first.value.value, str)):
        doc = set(range(first.lineno, (first.end_lineno or first.lineno) + 1))
    return sum(1 for i in range(node.lineno, (node.end_lineno or node.lineno) + 1)
               if i not in doc and lines[i - 1].strip()
               and not lines[i - 1].strip().startswith("#"))


def _is_kernel(node: ast.FunctionDef | ast.AsyncFunctionDef) -> bool:
    """Decorated with ``njit`` / ``numba.njit`` (called with options or not)."""
    for d in node.decorator_list:
        target = d.func if isinstance(d, ast.Call) else d
        name = target.attr if isinstance(target, ast.Attribute) else getattr(target, "id", "")
        if name == "njit":
            return True
    return False


def long_functions() -> dict[tuple[str, str], int]:
    """(file, function) -> lines of logic, for every function over its limit."""
    out = {}
    for folder in _folders():
        for f in sorted((ROOT / folder).glob("*.py")):
            text = f.read_text(encoding="utf-8")
            lines = text.splitlines()
            for node in ast.walk(ast.parse(text)):
                if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                    n = logic_lines(node, lines)
                    limit = MAX_KERNEL_LOGIC_LINES if _is_kernel(node) else MAX_LOGIC_LINES
                    if n > limit:
                        out[(f"{folder}/{f.name}", node.name)] = n
    return out


def test_no_function_over_80_lines_of_logic() -> None:
    long = long_functions()
    new = {f"{f}::{fn}": n for (f, fn), n in long.items() if (f, fn) not in KNOWN_LONG}
    assert not new, f"functions over {MAX_LOGIC_LINES} lines of logic (split them): {new}"
    stale = sorted(f"{f}::{fn}" for f, fn in KNOWN_LONG if (f, fn) not in long)
    assert not stale, f"no longer long, delete from KNOWN_LONG: {stale}"


def test_logic_lines_counts_what_it_says() -> None:
    src = 'def f(x):\n    """Doc\n    string."""\n    # a comment\n\n    y = x\n    return y\n'
    node = ast.parse(src).body[0]
    assert isinstance(node, ast.FunctionDef) and logic_lines(node, src.splitlines()) == 3


def test_modules_are_private_behind_the_package() -> None:
    """Every module of a stage is `_name.py`, except runnable scripts (`python -m taqs.sim.x`)."""
    public = []
    for folder in _folders():
        if folder == "core":
            continue
        for f in (ROOT / folder).glob("*.py"):
            if f.name.startswith("_"):
                continue
            if 'if __name__ == "__main__":' not in f.read_text(encoding="utf-8"):
                public.append(f"{folder}/{f.name}")
    assert not public, f"public modules (rename to _name.py, export from __init__): {public}"


@pytest.mark.parametrize("folder", [f for f in _folders() if f != "core"])
def test_every_public_name_exists(folder: str) -> None:
    mod = importlib.import_module(INSTALLED[folder])
    missing = [n for n in getattr(mod, "__all__", []) if not hasattr(mod, n)]
    assert not missing, f"{INSTALLED[folder]}.__all__ names what it does not define: {missing}"


def test_public_api_is_pinned() -> None:
    """The curated public API. A change here is an API change: update the list on purpose."""
    pinned = (ROOT / "tests" / "public_api.txt").read_text(encoding="utf-8").split()
    now = _current_api()
    added, removed = sorted(set(now) - set(pinned)), sorted(set(pinned) - set(now))
    assert not added and not removed, (
        f"public API changed: added {added}, removed {removed} "
        "(regenerate with `python tests/test_architecture.py --update` if it is meant)")


def test_one_top_level_package_in_the_wheel(tmp_path: Path) -> None:
    """`pip install .` puts one package, `taqs`, into site-packages (plus its dist-info)."""
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet", "-w",
                        str(tmp_path), str(ROOT)], capture_output=True, text=True, check=False,
                       cwd=tmp_path, timeout=600)
    assert r.returncode == 0, r.stderr
    (wheel,) = tmp_path.glob("*.whl")
    tops = {n.split("/")[0] for n in zipfile.ZipFile(wheel).namelist()}
    assert {t for t in tops if not t.endswith(".dist-info")} == {"taqs"}, tops
    names = zipfile.ZipFile(wheel).namelist()
    assert "taqs/sysid/__init__.py" in names and "taqs/cli/main.py" in names
    # package data, declared as the data-only package `taqs.estimation.data` (no setuptools
    # "importable package absent from packages" warning)
    assert "taqs/estimation/data/foxglove_layout.json" in names


def test_files_named_like_our_stages_in_the_working_folder_break_nothing(tmp_path: Path) -> None:
    """A user's own controller.py / report.py / sysid.py beside their logs is not our package."""
    for name in ("controller", "report", "sysid", "replay", "sim", "fleet", "flightlog",
                 "estimation", "errors", "cli", "core"):
        (tmp_path / f"{name}.py").write_text(f"raise ImportError('the user\\'s own {name}.py')\n")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    code = ("import taqs.report, taqs.controller, taqs.sysid, taqs.replay, taqs.fleet, "
            "taqs.flightlog, taqs.estimation, taqs.sim, taqs.cli.main; print('ok')")
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                       text=True, env=env, check=False, timeout=300)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr
    taqs_exe = Path(sys.executable).parent / "taqs"
    r = subprocess.run([str(taqs_exe), "--help"], cwd=tmp_path, capture_output=True, text=True,
                       env=env, check=False, timeout=300)
    assert r.returncode == 0 and "usage" in r.stdout.lower(), r.stderr


#: a dotted name in a code span of the docs: ``pipeline.run_flight``, ``taqs.flightlog.records``
_DOC_NAME = re.compile(r"\b(?:taqs\.)?((?:%s)(?:\.[A-Za-z_][A-Za-z0-9_]*)+)"
                       % "|".join([f for f in LAYERS if f != "core"] + CORE_MODULES))
_FILE_ENDING = re.compile(r"\.(py|md|json|toml|mcap|csv|html|txt|ulg|parquet|svg|png)$")


def _doc_name_exists(dotted: str) -> bool:
    """``pkg.name[.attr...]`` names a public name of ``taqs.pkg``, or a module of it (the docs
    call private ``pkg/_records.py`` ``pkg.records``, scripts ``pkg.reproduce``) and then an
    attribute of that module; ``errors.X`` etc. name the kernel's modules."""
    parts = dotted.split(".")
    if parts[0] in CORE_MODULES:
        obj: object = importlib.import_module(f"taqs.{parts[0]}")
        rest = parts[1:]
    else:
        pkg = importlib.import_module(INSTALLED[parts[0]])
        if hasattr(pkg, parts[1]):
            obj, rest = getattr(pkg, parts[1]), parts[2:]
        else:
            for candidate in (f"{pkg.__name__}._{parts[1]}", f"{pkg.__name__}.{parts[1]}"):
                if importlib.util.find_spec(candidate) is not None:
                    obj, rest = importlib.import_module(candidate), parts[2:]
                    break
            else:
                return False
    for r in rest:
        fields = getattr(obj, "__dataclass_fields__", {})
        if r in fields:
            return True
        if not hasattr(obj, r):
            return False
        obj = getattr(obj, r)
    return True


def test_docs_name_only_what_exists() -> None:
    """Every ``package.name`` the docs and README put in code spans exists in the code."""
    missing = []
    for f in sorted((ROOT / "docs").glob("*.md")) + [ROOT / "README.md"]:
        for i, line in enumerate(f.read_text(encoding="utf-8").splitlines(), 1):
            for code in re.findall(r"`([^`\n]+)`", line):
                for m in _DOC_NAME.finditer(code):
                    before = code[m.start() - 1] if m.start() else ""
                    after = code[m.end()] if m.end() < len(code) else ""
                    if before in "/-_." or after == "/" or _FILE_ENDING.search(m.group(1)):
                        continue  # a path, a schema name (taqs.fleet.result/1), a file
                    if not _doc_name_exists(m.group(1)):
                        missing.append(f"{f.relative_to(ROOT)}:{i}: {m.group(1)}")
    assert not missing, f"the docs name what the code does not have: {missing}"


def _current_api() -> list[str]:
    return sorted(f"{INSTALLED[f]}.{n}" for f in _folders()
                  for n in getattr(importlib.import_module(INSTALLED[f]), "__all__", []))


if __name__ == "__main__":
    if "--update" in sys.argv:
        (ROOT / "tests" / "public_api.txt").write_text("\n".join(_current_api()) + "\n",
                                                       encoding="utf-8")
        print("tests/public_api.txt updated")
    else:
        for (a, b), sites in sorted(import_graph().items()):
            print(f"{a:>10} -> {b:<10} {len(sites):3d}  e.g. {sites[0]}")
