"""The modules of formats/ import one another without a cycle: the imports at module level, and
those inside functions (made there to start faster, never to break a cycle) counted too.

The graph is read from the source with ``ast``: every ``from .x import ...`` and ``from
execmodel.formats.x import ...``, wherever it stands (``if TYPE_CHECKING:`` included).
"""

from __future__ import annotations

import ast
from pathlib import Path

import execmodel.formats

FORMATS = Path(execmodel.formats.__file__).parent


def _imported(source: str) -> set[str]:
    """The formats modules a module's source imports, at any depth."""
    found = set()
    for node in ast.walk(ast.parse(source)):
        if not isinstance(node, ast.ImportFrom):
            continue
        if node.level == 1:
            names = [node.module] if node.module else [alias.name for alias in node.names]
        elif node.level == 0 and (node.module or "").startswith("execmodel.formats."):
            names = [node.module.removeprefix("execmodel.formats.")]
        elif node.level == 0 and node.module == "execmodel.formats":
            names = [alias.name for alias in node.names]
        else:
            continue
        found.update(name.split(".")[0] for name in names)
    return found


def import_graph(folder: Path = FORMATS) -> dict[str, set[str]]:
    """Module -> the modules of the same package it imports."""
    modules = {path.stem: path for path in folder.glob("*.py")}
    return {
        name: _imported(path.read_text(encoding="utf-8")) & modules.keys() - {name}
        for name, path in modules.items()
    }


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Each import cycle once, as the modules along it (the first repeated at the end)."""
    found, done = [], set()

    def walk(module: str, path: list[str]) -> None:
        if module in path:
            cycle = path[path.index(module) :]
            start = cycle.index(min(cycle))
            found.append([*cycle[start:], *cycle[:start], min(cycle)])
            return
        if module in done:
            return
        for imported in sorted(graph[module]):
            walk(imported, [*path, module])
        done.add(module)

    for module in sorted(graph):
        walk(module, [])
    return [list(c) for c in dict.fromkeys(tuple(c) for c in found)]


def test_formats_has_no_import_cycle() -> None:
    graph = import_graph()
    assert {"inputs", "files", "log_formats", "output_markers", "logs"} <= graph.keys()
    assert cycles(graph) == [], " ; ".join(" -> ".join(c) for c in cycles(graph))


def test_the_cycle_check_finds_a_cycle(tmp_path: Path) -> None:
    """The check itself: a cycle through an import inside a function is found."""
    (tmp_path / "a.py").write_text("from .b import x\n")
    (tmp_path / "b.py").write_text("def f():\n    from .c import y\n")
    (tmp_path / "c.py").write_text("from execmodel.formats.a import z\nfrom .errors import E\n")
    (tmp_path / "d.py").write_text("from . import a\n")
    graph = import_graph(tmp_path)
    assert graph == {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert cycles(graph) == [["a", "b", "c", "a"]]
