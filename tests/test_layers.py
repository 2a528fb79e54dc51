"""The package's import structure: lower layers never import higher ones, and no two modules import each other.

Read from the source with ``ast`` (nothing is imported), so every import counts: top-level, inside a
function, and under ``if TYPE_CHECKING:``.
"""

from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"

# Lowest first. A module may import its own layer or a lower one. The key is a module or package prefix;
# the longest matching prefix decides a module's layer.
LAYERS: dict[str, int] = {
    "dfnet": 0,  # the package itself and the base modules: atomic, checkpoint, errors, device, config, schedules
    "dfnet.geometry": 1,
    "dfnet.data": 2,
    "dfnet.rendering": 3,
    "dfnet.models": 4,
    "dfnet.runs": 5,
    "dfnet.localization": 6,
    "dfnet.training": 7,
    "dfnet.evaluation": 8,
    "dfnet.pipeline": 9,
    "dfnet.cli": 10,
    "dfnet.__main__": 10,
}
BASE_MODULES = {
    "dfnet",
    "dfnet.atomic",
    "dfnet.checkpoint",
    "dfnet.errors",
    "dfnet.device",
    "dfnet.config",
    "dfnet.schedules",
}


def find_modules(src: Path, package: str) -> dict[str, Path]:
    """Every module of ``package`` under ``src``, by dotted name (a package is named by its ``__init__``)."""
    modules = {}
    for path in sorted((src / package).rglob("*.py")):
        parts = list(path.relative_to(src).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        modules[".".join(parts)] = path
    return modules


def _resolve_relative(module: str, is_package: bool, level: int, name: str | None) -> str:
    base = module.split(".")
    base = base if is_package else base[:-1]
    base = base[: len(base) - (level - 1)] if level > 1 else base
    return ".".join(base + ([name] if name else []))


def imports_of(module: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """The modules in ``modules`` that ``module`` imports, anywhere in its file.

    ``from a.b import c`` counts as importing ``a.b.c`` when that is a module, else ``a.b``.
    """
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                target = _resolve_relative(module, path.name == "__init__.py", node.level, node.module)
            else:
                target = node.module or ""
            for alias in node.names:
                sub = f"{target}.{alias.name}"
                found.add(sub if sub in modules else target)
    return {name for name in found if name in modules and name != module}


def import_graph(src: Path, package: str) -> dict[str, set[str]]:
    modules = find_modules(src, package)
    return {name: imports_of(name, path, modules) for name, path in modules.items()}


def layer_of(module: str, layers: dict[str, int]) -> int | None:
    prefixes = [p for p in layers if module == p or module.startswith(p + ".")]
    return layers[max(prefixes, key=len)] if prefixes else None


def layer_problems(graph: dict[str, set[str]], layers: dict[str, int]) -> list[str]:
    """One line per module without a layer and per import of a higher layer."""
    problems = [f"{m}: no layer; add it to LAYERS" for m in sorted(graph) if layer_of(m, layers) is None]
    for module in sorted(graph):
        own = layer_of(module, layers)
        for target in sorted(graph[module]):
            theirs = layer_of(target, layers)
            if own is not None and theirs is not None and theirs > own:
                problems.append(f"{module} (layer {own}) imports higher layer {target} (layer {theirs})")
    return problems


def _cycle_path(graph: dict[str, set[str]], members: set[str]) -> list[str]:
    """A shortest cycle through the first of ``members``, as a closed path (first == last)."""
    start = min(members)
    parents = {start: start}
    frontier = [start]
    while frontier:
        nxt = []
        for node in frontier:
            for target in sorted(graph[node] & members):
                if target == start:
                    path = [node]
                    while path[-1] != start:
                        path.append(parents[path[-1]])
                    return [*reversed(path), start]
                if target not in parents:
                    parents[target] = node
                    nxt.append(target)
        frontier = nxt
    raise AssertionError(f"no cycle through {start}")


def import_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """One closed import path for every group of modules that import each other (Tarjan's SCCs)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    groups: list[set[str]] = []

    def visit(node: str) -> None:  # recursion depth is bounded by the number of modules
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for target in sorted(graph[node]):
            if target not in index:
                visit(target)
                low[node] = min(low[node], low[target])
            elif target in on_stack:
                low[node] = min(low[node], index[target])
        if low[node] == index[node]:
            group = set()
            while True:
                member = stack.pop()
                on_stack.discard(member)
                group.add(member)
                if member == node:
                    break
            if len(group) > 1:
                groups.append(group)

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return sorted(_cycle_path(graph, group) for group in groups)


def structure_problems(src: Path, package: str, layers: dict[str, int]) -> list[str]:
    graph = import_graph(src, package)
    cycles = [f"import cycle: {' -> '.join(path)}" for path in import_cycles(graph)]
    return layer_problems(graph, layers) + cycles


def test_no_upward_imports_and_no_cycles():
    problems = structure_problems(SRC, "dfnet", LAYERS)
    assert not problems, "import structure:\n  " + "\n  ".join(problems)


def test_base_modules_import_only_base_modules():
    graph = import_graph(SRC, "dfnet")
    base = {m for m in graph if layer_of(m, LAYERS) == 0}
    assert base <= BASE_MODULES, f"modules in the base layer that are not base modules: {sorted(base - BASE_MODULES)}"


def _write(root: Path, files: dict[str, str]) -> None:
    for rel, text in files.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)


FAKE_LAYERS = {"pkg": 0, "pkg.low": 1, "pkg.high": 2}


def test_checker_reports_an_upward_import_and_a_two_cycle(tmp_path):
    _write(
        tmp_path,
        {
            "pkg/__init__.py": "",
            "pkg/base.py": "",
            "pkg/low/__init__.py": "",
            "pkg/low/a.py": "from pkg.low import b\n",
            "pkg/low/b.py": "def f():\n    from . import a\n    from pkg.high.c import g\n",  # function-level
            "pkg/high/__init__.py": "",
            "pkg/high/c.py": "import pkg.low\nfrom pkg import base\n\ndef g():\n    pass\n",
        },
    )
    problems = structure_problems(tmp_path, "pkg", FAKE_LAYERS)
    assert problems == [
        "pkg.low.b (layer 1) imports higher layer pkg.high.c (layer 2)",
        "import cycle: pkg.low.a -> pkg.low.b -> pkg.low.a",
    ]


def test_checker_reports_longer_cycles_relative_imports_and_unplaced_modules(tmp_path):
    _write(
        tmp_path,
        {
            "pkg/__init__.py": "",
            "pkg/extra.py": "",
            "pkg/low/__init__.py": "from .x import X\n",
            "pkg/low/x.py": "from ..low.y import Y\nX = 1\n",
            "pkg/low/y.py": "from pkg.low.z import Z\nY = 1\n",
            "pkg/low/z.py": "import pkg.low.x\nZ = 1\n",
            "pkg/high/__init__.py": "from pkg.low import X\n",  # downward: fine
        },
    )
    layers = {"pkg.low": 1, "pkg.high": 2}
    problems = structure_problems(tmp_path, "pkg", layers)
    assert problems == [
        "pkg: no layer; add it to LAYERS",
        "pkg.extra: no layer; add it to LAYERS",
        "import cycle: pkg.low.x -> pkg.low.y -> pkg.low.z -> pkg.low.x",
    ]


def test_checker_passes_a_clean_package(tmp_path):
    _write(
        tmp_path,
        {
            "pkg/__init__.py": "",
            "pkg/low/__init__.py": "",
            "pkg/low/a.py": "import os\nfrom pkg.low import b\n",
            "pkg/low/b.py": "import pkg\n",
            "pkg/high/__init__.py": "",
            "pkg/high/c.py": "from pkg.low.a import thing\n",
        },
    )
    assert structure_problems(tmp_path, "pkg", FAKE_LAYERS) == []


MAX_FUNCTION_LINES = 80


def long_functions(src: Path, package: str, limit: int = MAX_FUNCTION_LINES) -> list[str]:
    """``path:line name (n lines)`` for every function or method in ``package`` longer than ``limit`` lines."""
    found = []
    for path in find_modules(src, package).values():
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                n = node.end_lineno - node.lineno + 1
                if n > limit:
                    found.append(f"{path.relative_to(src)}:{node.lineno} {node.name} ({n} lines)")
    return sorted(found)


def test_no_function_over_80_lines():
    found = long_functions(SRC, "dfnet")
    assert not found, f"functions over {MAX_FUNCTION_LINES} lines (split them):\n  " + "\n  ".join(found)


def test_long_function_check_counts_from_def_to_last_line_nested_functions_too(tmp_path):
    body = "".join(f"    x{i} = {i}\n" for i in range(79))  # with its def line, 80 lines: allowed
    nested = body.replace("    ", "            ")
    _write(
        tmp_path,
        {
            "pkg/__init__.py": "",
            "pkg/m.py": (
                f"@staticmethod\ndef ok():\n{body}\n\ndef too_long():\n{body}    y = 1\n\n\n"
                f"class C:\n    async def method(self):\n        def inner():\n{nested}            z = 2\n"
                "        return inner\n"
            ),
        },
    )
    assert long_functions(tmp_path, "pkg") == [
        "pkg/m.py:168 method (83 lines)",
        "pkg/m.py:169 inner (81 lines)",
        "pkg/m.py:84 too_long (81 lines)",
    ]
