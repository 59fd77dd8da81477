"""The command line stays thin: measured from its source with ``ast``, so that it cannot grow back
silently.

- ``cli/`` is under :data:`MAX_CLI_LINES` lines in all (every line of every module counts);
- no function in ``cli/`` has a body over :data:`MAX_BODY_LINES` lines (from its first statement,
  the docstring included, to its last line; the signature, whose options typer reads, is not
  the body);
- ``cli/`` imports none of the heavy libraries the formats and the science use: a command
  reaches them through ``formats`` and ``core`` alone.
"""

from __future__ import annotations

import ast
from pathlib import Path

import execmodel.cli

CLI = Path(execmodel.cli.__file__).parent
MAX_CLI_LINES = 1300
MAX_BODY_LINES = 40
#: Top-level packages that cli/ must not import itself (scikit-learn's is ``sklearn``).
FORBIDDEN = {"pyarrow", "mcap", "mcap_ros2", "rosbags", "scipy", "sklearn"}


def _modules(folder: Path = CLI) -> dict[str, str]:
    """File name -> source, for every module of the folder."""
    return {path.name: path.read_text(encoding="utf-8") for path in sorted(folder.glob("*.py"))}


def body_lengths(source: str) -> dict[str, int]:
    """Each function's (and method's, and nested function's) body length in lines, by its
    qualified name: from the first line of its first statement to the last line of its last."""
    lengths = {}

    def visit(node: ast.AST, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            name = prefix
            if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
                name = f"{prefix}{child.name}"
                if not isinstance(child, ast.ClassDef):
                    first, last = child.body[0], child.body[-1]
                    lengths[name] = last.end_lineno - first.lineno + 1
                name += "."
            visit(child, name)

    visit(ast.parse(source), "")
    return lengths


def imported_packages(source: str) -> set[str]:
    """The top-level packages a module imports, at any depth (inside functions and
    ``if TYPE_CHECKING:`` too), and those named to ``importlib.import_module``/``__import__``."""
    found = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.add(node.module.split(".")[0])
        elif isinstance(node, ast.Call) and node.args:
            function = node.func
            called = getattr(function, "attr", getattr(function, "id", ""))
            argument = node.args[0]
            if called in ("import_module", "__import__") and isinstance(argument, ast.Constant):
                found.add(str(argument.value).split(".")[0])
    return found


def test_cli_is_under_its_line_budget() -> None:
    lines = {name: len(source.splitlines()) for name, source in _modules().items()}
    assert {"app.py", "options.py", "report.py", "wiring.py"} <= lines.keys()
    assert sum(lines.values()) < MAX_CLI_LINES, lines


def test_no_function_body_in_cli_is_over_40_lines() -> None:
    too_long = {
        f"{module}:{name}": length
        for module, source in _modules().items()
        for name, length in body_lengths(source).items()
        if length > MAX_BODY_LINES
    }
    assert too_long == {}, "move the work to core or formats: " + repr(too_long)


def test_cli_imports_no_heavy_library_itself() -> None:
    found = {module: imported_packages(source) & FORBIDDEN for module, source in _modules().items()}
    assert {module: names for module, names in found.items() if names} == {}


def test_the_measures_find_what_they_look_for(tmp_path: Path) -> None:
    """The checks themselves, on a module written to break each: a long body (counted from its
    docstring, nested functions too), and heavy imports in every spelling."""
    statements = "\n".join(f"    x{i} = {i}" for i in range(MAX_BODY_LINES))
    source = (
        "import numpy, scipy.stats\n"
        "from pyarrow import parquet\n"
        "def short():\n"
        "    return 1\n"
        f'def long():\n    """Doc."""\n{statements}\n'
        "class Thing:\n"
        "    def method(self):\n"
        "        import sklearn.linear_model\n"
        "        from mcap.reader import make_reader\n"
        "        def inner():\n"
        "            return importlib.import_module('rosbags.highlevel')\n"
        "        return inner\n"
    )
    (tmp_path / "example.py").write_text(source)
    lengths = body_lengths(_modules(tmp_path)["example.py"])
    assert lengths == {
        "short": 1,
        "long": MAX_BODY_LINES + 1,
        "Thing.method": 5,
        "Thing.method.inner": 1,
    }
    assert imported_packages(source) & FORBIDDEN == {
        "scipy",
        "pyarrow",
        "sklearn",
        "mcap",
        "rosbags",
    }
    assert "numpy" in imported_packages(source)
