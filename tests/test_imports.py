"""The package's import graph has no cycles, counting every import (in functions, under
``TYPE_CHECKING``) and the package ``__init__`` each import runs."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import sonarcal

PACKAGE = Path(sonarcal.__file__).parent


def _modules() -> dict[str, Path]:
    """Every module of the package by dotted name (a package by its ``__init__``)."""
    found = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = ["sonarcal", *path.relative_to(PACKAGE).with_suffix("").parts]
        if parts[-1] == "__init__":
            parts.pop()
        found[".".join(parts)] = path
    return found


def _resolve(node: ast.ImportFrom, module: str, is_package: bool) -> str:
    if node.level == 0:
        return node.module or ""
    base = module.split(".") if is_package else module.split(".")[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join([*base, *([node.module] if node.module else [])])


def _ancestors(name: str) -> list[str]:
    parts = name.split(".")
    return [".".join(parts[:i]) for i in range(1, len(parts))]


def import_graph() -> dict[str, set[str]]:
    """Module → the package modules importing it runs (the target and its packages' ``__init__``,
    except packages the importer is itself inside)."""
    modules = _modules()
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        is_package = path.name == "__init__.py"
        targets: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                targets.update(alias.name for alias in node.names)
            elif isinstance(node, ast.ImportFrom):
                base = _resolve(node, name, is_package)
                for alias in node.names:
                    sub = f"{base}.{alias.name}"
                    targets.add(sub if sub in modules else base)
        own = {*_ancestors(name), name}
        edges: set[str] = set()
        for target in targets:
            for hit in [*_ancestors(target), target]:
                if hit in modules and hit not in own:
                    edges.add(hit)
        graph[name] = edges
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of the graph as a path that returns to its start, or None."""
    state: dict[str, int] = {}  # 1 on the stack, 2 done
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                return [*stack[stack.index(nxt) :], nxt]
            if nxt not in state and (cycle := visit(nxt)):
                return cycle
        stack.pop()
        state[node] = 2
        return None

    for start in sorted(graph):
        if start not in state and (cycle := visit(start)):
            return cycle
    return None


def test_the_graph_sees_imports_inside_functions_and_packages() -> None:
    graph = import_graph()
    assert "sonarcal.maps.convert" in graph["sonarcal.cli.convert"]
    assert "sonarcal.maps" in graph["sonarcal.cli.convert"]  # its __init__ runs too
    assert "sonarcal.report.figures" in graph["sonarcal.report.drawing"]  # inside a function


def test_no_import_cycles() -> None:
    cycle = find_cycle(import_graph())
    assert cycle is None, " → ".join(cycle or [])


# Each stage imports only the stages before it (docs/architecture.md); ``cli`` and ``demo`` use all.
STAGES = ["core", "sim", "logs", "labels", "models", "maps", "report"]
ALLOWED = {
    "core": set(),
    "sim": set(),
    "logs": {"core", "sim"},
    "labels": {"core", "logs"},
    "models": {"core"},
    "maps": {"core", "logs", "models"},
    "report": {"core", "logs", "models"},
}


def _stage(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def test_each_stage_imports_only_the_stages_before_it() -> None:
    wrong = []
    for module, targets in import_graph().items():
        stage = _stage(module)
        if stage not in ALLOWED:
            continue
        for target in targets:
            other = _stage(target)
            if other in STAGES and other != stage and other not in ALLOWED[stage]:
                wrong.append(f"{module} → {target}")
    assert not wrong, wrong


def test_every_topic_name_frame_name_and_message_type_has_one_home() -> None:
    from sonarcal.logs import topics

    words = (topics.GRIDS_PREFIX, topics.MAP_FRAME)  # a prefix; "map" also names a plot kind
    facts = {
        value
        for name, value in vars(topics).items()
        if name.isupper() and isinstance(value, str) and value not in words
    }
    found = []
    for name, path in _modules().items():
        if name == topics.__name__:
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Constant) and node.value in facts:
                found.append(f"{name}:{node.lineno} {node.value!r}")
    assert not found, found


def _run_python(code: str, **env: str) -> str:
    blas = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
    clean = {k: v for k, v in os.environ.items() if k not in blas}
    done = subprocess.run(
        [sys.executable, "-c", code],
        env={**clean, **env},
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    return done.stdout.strip()


def test_importing_the_package_loads_no_numpy_until_an_export_is_used() -> None:
    code = (
        "import sys, sonarcal; before = 'numpy' in sys.modules; sonarcal.Grid; "
        "print(before, 'numpy' in sys.modules)"
    )
    assert _run_python(code) == "False True"


def test_the_command_line_takes_one_blas_thread_unless_told_otherwise() -> None:
    code = (
        "import os, sonarcal.cli; "
        "print(os.environ['OPENBLAS_NUM_THREADS'], os.environ['OMP_NUM_THREADS'])"
    )
    assert _run_python(code) == "1 1"
    code = "import os, sonarcal.cli; print(os.environ.get('OPENBLAS_NUM_THREADS'))"
    assert _run_python(code, OMP_NUM_THREADS="4") == "None"  # the user's choice is left to rule
    assert _run_python(code, OPENBLAS_NUM_THREADS="3") == "3"


def test_the_command_lines_blas_thread_is_set_before_numpy_loads() -> None:
    """OpenBLAS reads the variable once, when numpy loads: set later, it would change nothing."""
    code = (
        "import os, sys\n"
        "class Spy:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name == 'numpy':\n"
        "            print(os.environ.get('OPENBLAS_NUM_THREADS'))\n"
        "        return None\n"
        "sys.meta_path.insert(0, Spy())\n"
        "import sonarcal.cli\n"
    )
    assert _run_python(code) == "1"
