"""Every example in the README is run, and its shown output must be what the command prints.

An example is an indented block whose first line is ``$ execmodel ...``; the lines after it, up
to the next blank line, are the output: the report (stderr, as a pipe sees it) and then the
``--json`` summary (stdout). Each example runs in its own copy of a folder that holds
``sample_logs/`` and what the README's own set-up writes (``model.json``, ``diagnoses.parquet``,
``corrections.parquet``), less the example's own outputs.

    python tests/test_readme.py --update    # rewrite the README's outputs from real runs
"""

from __future__ import annotations

import re
import shlex
import shutil
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
from cli_runner import run  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
PROMPT = "    $ "


def examples(text: str) -> list[tuple[int, str, list[str]]]:
    """``(line index, command, shown output lines)`` of every example, in order."""
    lines = text.split("\n")
    found = []
    for i, line in enumerate(lines):
        if line.startswith(PROMPT + "execmodel "):
            shown = []
            k = i + 1
            while k < len(lines):
                after = lines[k]
                # A blank line belongs to the output when the output goes on after it.
                following = lines[k + 1] if k + 1 < len(lines) else ""
                if (
                    after == ""
                    and following.startswith("    ")
                    and not following.startswith(PROMPT)
                ):
                    shown.append("")
                elif not after.startswith("    ") or after.startswith(PROMPT):
                    break
                else:
                    shown.append(after[4:])
                k += 1
            found.append((i, line[len(PROMPT) :], shown))
    return found


def outputs_of(args: list[str]) -> list[str]:
    """The files an example writes (its -o and --plot targets)."""
    return [args[k + 1] for k, a in enumerate(args[:-1]) if a in ("-o", "--output", "--plot")]


@pytest.fixture(scope="module")
def workspace(tmp_path_factory) -> Path:
    return make_workspace(tmp_path_factory.mktemp("readme"))


def make_workspace(folder: Path) -> Path:
    """sample_logs/ and the outputs of the README's set-up command, made once."""
    shutil.copytree(ROOT / "sample_logs", folder / "sample_logs")
    setup = [
        "learn sample_logs/handle_grasps.parquet --preconditions "
        "sample_logs/paper_preconditions.toml -o model.json",
        "diagnose sample_logs/handle_grasps.parquet -m model.json -o diagnoses.parquet",
        "correct sample_logs/handle_grasps.parquet -m model.json --diagnoses diagnoses.parquet "
        "-o corrections.parquet",
    ]
    for command in setup:
        result = run(folder, *shlex.split(command))
        assert result.returncode == 0, result.stderr
    return folder


def printed(workspace: Path, tmp_path: Path, command: str) -> list[str]:
    args = shlex.split(command)[1:]
    folder = tmp_path / "example"
    shutil.copytree(workspace, folder)
    for target in outputs_of(args):
        path = folder / target
        if path.is_dir():
            shutil.rmtree(path)
        elif path.exists():
            path.unlink()
    result = run(folder, *args)
    assert result.returncode == 0, (command, result.stderr)
    text = result.stderr + result.stdout
    return [line.rstrip() for line in text.rstrip("\n").split("\n")]


EXAMPLES = examples(README.read_text())


@pytest.mark.parametrize(
    ("index", "command", "shown"), EXAMPLES, ids=[e[1][10:40] for e in EXAMPLES]
)
def test_readme_example_prints_what_it_shows(workspace, tmp_path, index, command, shown) -> None:
    assert printed(workspace, tmp_path, command) == shown, f"README line {index + 1}: {command}"


def test_the_readme_has_examples_of_every_command() -> None:
    commands = {re.match(r"execmodel (\w+)", c).group(1) for _, c, _ in EXAMPLES}
    assert {"extract", "learn", "diagnose", "correct", "retrain", "run", "info"} <= commands


def update() -> None:
    """Rewrite every example's output from a real run (a developer's tool)."""
    import tempfile

    text = README.read_text()
    lines = text.split("\n")
    with tempfile.TemporaryDirectory() as folder:
        base = Path(folder)
        (base / "workspace").mkdir()
        ws = make_workspace(base / "workspace")
        for index, command, shown in reversed(examples(text)):
            scratch = base / f"run{index}"
            scratch.mkdir()
            new = printed(ws, scratch, command)
            lines[index + 1 : index + 1 + len(shown)] = [
                "    " + line if line else "" for line in new
            ]
    README.write_text("\n".join(lines))
    print(f"Rewrote the outputs of {len(examples(text))} examples in {README}")


if __name__ == "__main__" and "--update" in sys.argv:
    update()
