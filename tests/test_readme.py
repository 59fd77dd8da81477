"""The README walk: its set-up command, then every example in the order written, in one
folder, as a newcomer types them; each must exit 0 and print what the README shows.

An example is an indented block whose first line is ``$ execmodel ...``; the lines after it, up
to the next blank line, are the output: the report (stderr, as a pipe sees it) and then the
``--json`` summary (stdout). The set-up is the README's own set-up line (its ``execmodel``
commands), so an example that needs a file nothing before it wrote fails here as it would for
a user.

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


def setup_commands(text: str) -> list[str]:
    """The ``execmodel`` commands of the README's set-up line (``pip install . && ...``)."""
    line = next(line for line in text.split("\n") if line.startswith("    pip install . && "))
    return [part.strip() for part in line.split("&&") if part.strip().startswith("execmodel ")]


def walk(folder: Path, text: str) -> dict[int, list[str]]:
    """Copy sample_logs/ into ``folder``, run the set-up, then every example in order there:
    what each printed, by the example's line index."""
    shutil.copytree(ROOT / "sample_logs", folder / "sample_logs")
    for command in setup_commands(text):
        result = run(folder, *shlex.split(command)[1:])
        assert result.returncode == 0, (command, result.stderr)
    printed = {}
    for index, command, _ in examples(text):
        result = run(folder, *shlex.split(command)[1:])
        assert result.returncode == 0, (f"README line {index + 1}", command, result.stderr)
        text_out = result.stderr + result.stdout
        printed[index] = [line.rstrip() for line in text_out.rstrip("\n").split("\n")]
    return printed


EXAMPLES = examples(README.read_text())


@pytest.fixture(scope="module")
def walked(tmp_path_factory) -> dict[int, list[str]]:
    return walk(tmp_path_factory.mktemp("readme"), README.read_text())


@pytest.mark.parametrize(
    ("index", "command", "shown"), EXAMPLES, ids=[e[1][10:40] for e in EXAMPLES]
)
def test_readme_example_prints_what_it_shows(walked, index, command, shown) -> None:
    assert walked[index] == shown, f"README line {index + 1}: {command}"


def test_the_readme_has_examples_of_every_command() -> None:
    commands = {re.match(r"execmodel (\w+)", c).group(1) for _, c, _ in EXAMPLES}
    assert {"extract", "learn", "diagnose", "correct", "retrain", "run", "info"} <= commands


def update() -> None:
    """Rewrite every example's output from a real walk (a developer's tool)."""
    import tempfile

    text = README.read_text()
    lines = text.split("\n")
    with tempfile.TemporaryDirectory() as folder:
        printed = walk(Path(folder), text)
    for index, _, shown in reversed(examples(text)):
        lines[index + 1 : index + 1 + len(shown)] = [
            "    " + line if line else "" for line in printed[index]
        ]
    README.write_text("\n".join(lines))
    print(f"Rewrote the outputs of {len(examples(text))} examples in {README}")


if __name__ == "__main__" and "--update" in sys.argv:
    update()
