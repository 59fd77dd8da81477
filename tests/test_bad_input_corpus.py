"""The bad-input corpus: bad input exits 2 with one line and leaves nothing behind.

Bad inputs for every command (made here from a simulated session, see ``fixtures/bad_inputs.py``),
each run through ``cli_runner`` (in this process, or as a real process under a memory cap and a
timeout when it may block or read a device): exit 2, nothing on stdout, exactly one line on
stderr, no traceback, nothing left in the case's output folder (no temporary file either), every
input byte-identical afterwards. Cases that need changes outside ``formats/`` are marked
``xfail(strict=True)`` with what they need, so that they flip when it is done.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from cli_runner import SUBPROCESS, job, run_cli
from execmodel.formats.diagnoses import diagnoses_table
from execmodel.formats.experiences import (
    experiences_to_table,
    read_parquet_experiences,
    synthetic_experiences,
    write_parquet,
)
from execmodel.formats.files import READ_WHOLE_LIMIT
from execmodel.formats.mcap_results import write_diagnoses_mcap, write_experiences_mcap
from fixtures import bad_inputs as B
from fixtures.recording_copies import file_state
from forked_cli import run_forked
from mcap.writer import CompressionType
from reliability_helpers import diagnosis_columns, process_env

EPISODES = "30"
#: Every corpus process runs under this address-space limit, so that a reader that reads a
#: device until memory runs out fails instead of taking the machine's memory. A run needs about
#: 2 GiB of address space (thread stacks, allocator arenas); closer limits make threads fail.
MEMORY_LIMIT = 8 * 2**30
TIMEOUT = 60.0  # seconds, a normal case
HANG_TIMEOUT = 30.0  # seconds, a case that may block (pipes): they run beside the others


@dataclass(frozen=True)
class Case:
    """One bad input: the command line (``{out}``: the case's own output folder), words the
    error line must hold, and what is needed outside formats/ when it does not work yet."""

    name: str
    args: tuple[str, ...]
    says: tuple[str, ...] = ()
    needs: str | None = None  # an xfail reason
    hangs: bool = False  # may block: run with a short timeout, beside the others
    xfail_if: bool = True  # the xfail applies only where this holds

    def command(self) -> list[str]:
        return [a.replace("{out}", f"out/{self.name}") for a in self.args]


def _case(name: str, *args: str, says=(), needs=None, hangs=False, xfail_if=True) -> Case:
    return Case(name, tuple(args), tuple(says), needs, hangs, xfail_if)


M = ("-m", "in/m.json")
RUNS = ("--runs", "2")

CASES: list[Case] = [
    # --- learn: experience tables that are not right
    _case(
        "learn_stamp_out_of_range",
        "learn",
        "in/stamp_year_3000.parquet",
        "-o",
        "{out}/m.json",
        says=("stamp_year_3000.parquet", "'stamp'", "range"),
    ),
    _case(
        "learn_duplicate_column",
        "learn",
        "in/duplicate.parquet",
        "-o",
        "{out}/m.json",
        says=("duplicate.parquet", "'gripper_x' appears 2 times"),
    ),
    _case(
        "learn_truncated_parquet",
        "learn",
        "in/truncated.parquet",
        "-o",
        "{out}/m.json",
        says=("truncated.parquet",),
    ),
    _case(
        "learn_text_named_parquet",
        "learn",
        "in/results.parquet",
        "-o",
        "{out}/m.json",
        says=("results.parquet", "unknown leading bytes"),
    ),
    _case(
        "learn_empty_file",
        "learn",
        "in/empty.parquet",
        "-o",
        "{out}/m.json",
        says=("empty.parquet", "empty"),
    ),
    _case(
        "learn_pipe",
        "learn",
        "in/pipe.parquet",
        "-o",
        "{out}/m.json",
        says=("pipe.parquet", "not a regular file"),
        hangs=True,
    ),
    _case(
        "learn_device",
        "learn",
        "/dev/zero",
        "-o",
        "{out}/m.json",
        says=("/dev/zero", "not a regular file"),
    ),
    _case(
        "learn_folder_without_logs",
        "learn",
        "in/no_logs",
        "-o",
        "{out}/m.json",
        says=("no_logs", "no log"),
    ),
    _case(
        "learn_stamp_without_zone",
        "learn",
        "in/stamp_no_zone.parquet",
        "-o",
        "{out}/m.json",
        says=("stamp_no_zone.parquet", "time zone"),
    ),
    _case(
        "learn_null_relation_name",
        "learn",
        "in/null_relation.parquet",
        "-o",
        "{out}/m.json",
        says=("null_relation.parquet", "failure_relations"),
    ),
    _case(
        "learn_recording_goal_sec_string",
        "learn",
        "in/goal_sec_string.mcap",
        "-o",
        "{out}/m.json",
        says=("goal_sec_string.mcap", "/grasp_handle/goal_pose"),
    ),
    # --- learn --preconditions FILE.toml
    *[
        _case(
            f"learn_preconditions_{what}",
            "learn",
            "in/s.parquet",
            "--preconditions",
            f"in/pre_{what}.toml",
            "-o",
            "{out}/m.json",
            says=(f"pre_{what}.toml", *words),
            hangs=what == "pipe",
        )
        for what, words in (
            ("number", ("must be a table",)),
            ("list", ("must be a table",)),
            ("mixed", ("mode table beside relations",)),
            ("two", ("in_front_of_x must be 0 or 1",)),
            ("broken", ("cannot read preconditions",)),
            ("latin1", ("not UTF-8",)),
            ("pipe", ("not a regular file",)),
            ("huge", ("too large",)),
        )
    ],
    # --- extract: profiles
    *[
        _case(
            f"extract_profile_{what}",
            "extract",
            "in/s.mcap",
            "--profile",
            f"in/profile_{what}.toml",
            "-o",
            "{out}/e.parquet",
            says=(f"profile_{what}.toml", *words),
            hangs=what == "pipe",
        )
        for what, words in (
            ("number", ("[profile] must be a table",)),
            ("broken", ("cannot read the profile",)),
            ("pipe", ("not a regular file",)),
            ("huge", ("too large",)),
        )
    ],
    _case(
        "extract_profile_folder",
        "extract",
        "in/s.mcap",
        "--profile",
        "in/no_logs",
        "-o",
        "{out}/e.parquet",
        says=("no_logs", "folder"),
    ),
    # --- extract: tables and recordings
    _case(
        "extract_stamp_seconds_far",
        "extract",
        "in/stamp_seconds_far.parquet",
        "-o",
        "{out}/e.parquet",
        says=("stamp_seconds_far.parquet", "'stamp'", "range"),
    ),
    *[
        _case(
            f"extract_{name}",
            "extract",
            f"in/{name}.mcap",
            "-o",
            "{out}/e.parquet",
            says=(f"{name}.mcap", *words),
        )
        for name, words in (
            ("goal_sec_list", ("/grasp_handle/goal_pose", "not numeric")),
            ("goal_sec_huge", ("/grasp_handle/goal_pose", "out of range")),
            ("goal_sec_fraction", ("/grasp_handle/goal_pose", "fraction")),
            ("tf_sec_string", ("/tf ", "not numeric")),
            ("corrupt_zstd_chunk", ("corrupt", "--salvage")),
            ("truncated", ("truncated or corrupt",)),
            ("deeply_nested", ("nested too deeply",)),
            ("garbage", ()),
        )
    ],
    _case(
        "extract_pipe_recording",
        "extract",
        "in/pipe.mcap",
        "-o",
        "{out}/e.parquet",
        says=("pipe.mcap", "not a regular file"),
        hangs=True,
    ),
    _case(
        "extract_bag_garbage",
        "extract",
        "in/garbage.bag",
        "-o",
        "{out}/e.parquet",
        says=("garbage.bag",),
    ),
    _case(
        "extract_bag_old_version",
        "extract",
        "in/old.bag",
        "-o",
        "{out}/e.parquet",
        says=("old.bag", "v1.2"),
    ),
    _case(
        "extract_rosbag2_bad_metadata",
        "extract",
        "in/bad_rosbag2",
        "-o",
        "{out}/e.parquet",
        says=("bad_rosbag2", "cannot read the bag"),
    ),
    _case(
        "extract_output_is_a_pipe",
        "extract",
        "in/s.parquet",
        "-o",
        "{out}/e.parquet",
        says=("e.parquet", "not a regular file"),
        hangs=True,
    ),
    # --- diagnose
    _case(
        "diagnose_stamp_out_of_range",
        "diagnose",
        "in/stamp_year_3000.parquet",
        *M,
        "-o",
        "{out}/d.parquet",
        says=("stamp_year_3000.parquet", "range"),
    ),
    _case(
        "diagnose_gripper_strings",
        "diagnose",
        "in/gripper_strings.parquet",
        *M,
        "-o",
        "{out}/d.parquet",
        says=("gripper_strings.parquet", "gripper_x"),
    ),
    _case(
        "diagnose_before_1970_as_mcap",
        "diagnose",
        "in/before_1970.parquet",
        *M,
        *RUNS,
        "-o",
        "{out}/d.mcap",
        says=("d.mcap", "before 1970"),
    ),
    # --- correct --diagnoses
    *[
        _case(
            f"correct_diagnoses_{what}",
            "correct",
            "in/s.parquet",
            *M,
            "--diagnoses",
            f"in/{file}",
            "-o",
            "{out}/c.parquet",
            says=(file, *words),
            hangs=what == "pipe",
        )
        for what, file, words in (
            ("strings", "diagnoses_strings.parquet", ("falsifying_x", "expected double")),
            ("duplicate_column", "diagnoses_duplicate.parquet", ("appears 2 times",)),
            ("support_strings", "diagnoses_support_strings.parquet", ("support",)),
            ("mcap_x_f_string", "diagnoses_x_f_string.mcap", ("falsifying_x",)),
        )
    ],
    _case(
        "correct_before_1970_as_mcap",
        "correct",
        "in/before_1970.parquet",
        *M,
        "--diagnoses",
        "in/diagnoses.parquet",
        "-o",
        "{out}/c.mcap",
        says=("c.mcap", "before 1970"),
    ),
    _case(
        "correct_candidates_too_many",
        "correct",
        "in/s.parquet",
        *M,
        "--diagnoses",
        "in/diagnoses.parquet",
        "--method",
        "paper",
        "--candidates",
        "1000000000000",
        "-o",
        "{out}/c.parquet",
        says=("--candidates",),
    ),
    # --- evaluate
    *[
        _case(
            f"evaluate_diagnoses_{what}",
            "evaluate",
            f"{file}",
            "--truth",
            "in/s.parquet",
            says=(file.removeprefix("in/"), *words),
            hangs=what == "pipe",
        )
        for what, file, words in (
            ("strings", "in/diagnoses_strings.parquet", ("falsifying_x",)),
            ("episode_numbers", "in/diagnoses_episode_numbers.parquet", ("episode_id",)),
            ("missing_column", "in/diagnoses_missing_column.parquet", ("falsifying_z",)),
            ("pipe", "in/pipe.parquet", ("not a regular file",)),
        )
    ],
    _case(
        "evaluate_truth_pipe",
        "evaluate",
        "in/diagnoses.parquet",
        "--truth",
        "in/pipe.mcap",
        says=("pipe.mcap", "not a regular file"),
        hangs=True,
    ),
    # --- retrain on synthetic experiences written as MCAP
    *[
        _case(
            f"retrain_synthetic_{what}",
            "retrain",
            "in/s.parquet",
            f"in/synthetic_{what}.mcap",
            *M,
            "-o",
            "{out}/r.json",
            says=(f"synthetic_{what}.mcap", "'stamp'", *words),
        )
        for what, words in (
            ("sec_string", ("not numeric",)),
            ("sec_list", ("not numeric",)),
            ("sec_huge", ("out of range",)),
        )
    ],
    # --- simulate
    _case(
        "simulate_output_is_a_pipe",
        "simulate",
        "-o",
        "{out}/e.parquet",
        says=("e.parquet", "not a regular file"),
        hangs=True,
    ),
    # --- sample --handles
    *[
        _case(
            f"sample_handles_{what}",
            "sample",
            *M,
            "--handles",
            file,
            "-o",
            "{out}/p.parquet",
            says=(file.removeprefix("in/"), *words),
            hangs=what == "pipe",
        )
        for what, file, words in (
            ("pipe", "in/pipe.parquet", ("not a regular file",)),
            ("stamp_out_of_range", "in/stamp_year_3000.parquet", ("range",)),
        )
    ],
    # --- model files and options (checked by model_file.py and cli/)
    _case(
        "model_with_a_5000_digit_integer",
        "diagnose",
        "in/s.parquet",
        "-m",
        "in/model_digits.json",
        "-o",
        "{out}/d.parquet",
        says=("model_digits.json",),
    ),
    _case(
        "model_that_is_a_device",
        "diagnose",
        "in/s.parquet",
        "-m",
        "/dev/zero",
        "-o",
        "{out}/d.parquet",
        says=("/dev/zero",),
    ),
    _case(
        "model_that_is_a_pipe",
        "diagnose",
        "in/s.parquet",
        "-m",
        "in/pipe.json",
        "-o",
        "{out}/d.parquet",
        says=("pipe.json",),
        hangs=True,
    ),
    _case(
        "model_with_an_unknown_key",
        "diagnose",
        "in/s.parquet",
        "-m",
        "in/model_unknown_key.json",
        *RUNS,
        "-o",
        "{out}/d.parquet",
        says=("colour",),
    ),
    _case(
        "model_with_a_singular_kernel",
        "correct",
        "in/s.parquet",
        "-m",
        "in/model_singular.json",
        "--diagnoses",
        "in/diagnoses.parquet",
        "-o",
        "{out}/c.parquet",
        says=("model_singular.json",),
    ),
    _case(
        "retrain_with_a_singular_kernel",
        "retrain",
        "in/s.parquet",
        "in/synthetic.mcap",
        "-m",
        "in/model_singular.json",
        "-o",
        "{out}/r.json",
    ),
    _case(
        "seed_of_30_digits",
        "diagnose",
        "in/s.parquet",
        *M,
        *RUNS,
        "--seed",
        "123456789012345678901234567890",
        "-o",
        "{out}/d.parquet",
        says=("--seed",),
    ),
    _case(
        "episodes_1e12",
        "simulate",
        "--episodes",
        "1000000000000",
        "-o",
        "{out}/s.parquet",
        says=("--episodes",),
    ),
    _case(
        "runs_not_a_number",
        "diagnose",
        "in/s.parquet",
        *M,
        "--runs",
        "abc",
        "-o",
        "{out}/d.parquet",
        says=("--runs",),
    ),
    _case(
        "seed_negative",
        "diagnose",
        "in/s.parquet",
        *M,
        "--seed",
        "-1",
        "-o",
        "{out}/d.parquet",
        says=("--seed",),
    ),
    _case(
        "existing_output_without_force",
        "extract",
        "in/s.parquet",
        "-o",
        "{out}/results.parquet",
        says=("results.parquet", "--force"),
    ),
    _case(
        "diagnoses_of_another_model",
        "correct",
        "in/s.parquet",
        *M,
        "--diagnoses",
        "in/diagnoses_other_model.parquet",
        "-o",
        "{out}/c.parquet",
        says=("diagnoses_other_model.parquet", "--force"),
    ),
    # As root, /proc passes check_output and fails when written: the first output must not stay.
    _case(
        "one_of_two_outputs_unwritable", "simulate", "-o", "{out}/a.parquet", "-o", "/proc/b.mcap"
    ),
]


def _mark(case: Case):
    marks = []
    if case.needs is not None:
        marks.append(pytest.mark.xfail(case.xfail_if, reason=f"needs {case.needs}", strict=True))
    return pytest.param(case, id=case.name, marks=marks)


def _state(folder: Path, base: Path | None = None) -> dict[str, tuple[int, ...]]:
    """Every entry under ``folder`` (hidden ones too), named relative to ``base`` (default
    ``folder``) -> its ``file_state`` (() for what is not a regular file)."""
    out = {}
    for path in sorted(folder.rglob("*")):
        regular = path.is_file() and not path.is_symlink()
        out[str(path.relative_to(base or folder))] = file_state(path) if regular else ()
    return out


def run_limited(cwd: Path, args: list[str], timeout: float) -> subprocess.CompletedProcess[str]:
    """The CLI as a process of its own under the memory limit; a run that outlives
    ``timeout`` is killed and reported with returncode None."""
    return run_forked(cwd, args, process_env(), MEMORY_LIMIT, timeout)


def _cli(cwd: Path, *args: str) -> subprocess.CompletedProcess[str]:
    """A command that makes an input (not a case): through ``cli_runner``, in this process
    unless every command runs as a process."""
    result = run_cli(cwd, job(*args))
    assert result.returncode == 0, (args, result.stderr)
    return result


@dataclass
class Corpus:
    root: Path
    results: dict[str, subprocess.CompletedProcess[str]]
    inputs_before: dict[str, tuple[int, ...]]
    inputs_after: dict[str, tuple[int, ...]]
    outputs_before: dict[str, dict[str, tuple[int, ...]]]


def _make_inputs(root: Path) -> None:
    """Every input the cases name, under ``root/in``, from one simulated session."""
    inp = root / "in"
    inp.mkdir()
    _cli(
        root,
        "simulate",
        "-o",
        "in/s.parquet",
        "-o",
        "in/s.mcap",
        "--episodes",
        EPISODES,
        "--seed",
        "3",
    )
    learned = ThreadPoolExecutor(1).submit(_cli, root, "learn", "in/s.parquet", "-o", "in/m.json")
    session = pq.read_table(inp / "s.parquet")
    n = session.num_rows

    # Experience tables with one thing wrong.
    year_3000_ms = 32_503_680_000_000
    stamps = pa.array([year_3000_ms + i for i in range(n)], pa.timestamp("ms", tz="UTC"))
    B.write_table(B.replaced(session, "stamp", stamps), inp / "stamp_year_3000.parquet")
    far = pa.array([10**12 + i for i in range(n)], pa.timestamp("s", tz="UTC"))
    B.write_table(B.replaced(session, "stamp", far), inp / "stamp_seconds_far.parquet")
    naive = session.column("stamp").cast(pa.timestamp("ns"))
    B.write_table(B.replaced(session, "stamp", naive), inp / "stamp_no_zone.parquet")
    before = pa.array([-(10**17) + i * 10**9 for i in range(n)], pa.timestamp("ns", tz="UTC"))
    B.write_table(B.replaced(session, "stamp", before), inp / "before_1970.parquet")
    B.write_table(
        session.append_column("gripper_x", session.column("gripper_x")), inp / "duplicate.parquet"
    )
    data = (inp / "s.parquet").read_bytes()
    (inp / "truncated.parquet").write_bytes(data[: len(data) // 2])
    (inp / "results.parquet").write_text("episode_id,stamp,success\nrun-0,0,true\n")
    (inp / "empty.parquet").write_bytes(b"")
    relations = pa.array([["above", None]] + [None] * (n - 1), pa.list_(pa.string()))
    null_relation = B.replaced(session, "failure_relations", relations)
    B.write_table(null_relation, inp / "null_relation.parquet")
    B.write_table(
        B.replaced(session, "gripper_x", pa.array(["near"] * n)), inp / "gripper_strings.parquet"
    )
    (inp / "no_logs").mkdir()
    (inp / "no_logs" / "notes.txt").write_text("not a log\n")
    for name in ("pipe.parquet", "pipe.mcap", "pipe.json", "pre_pipe.toml", "profile_pipe.toml"):
        B.fifo(inp / name)

    # Preconditions and profiles.
    texts = {
        "pre_number.toml": "preconditions = 5\n",
        "pre_list.toml": "preconditions = [1, 2]\n",
        "pre_mixed.toml": "[preconditions]\nin_front_of_x = 1\n[preconditions.left]\nabove = 0\n",
        "pre_two.toml": "[preconditions]\nin_front_of_x = 2\n",
        "pre_broken.toml": "[preconditions\nin_front_of_x = = 1\n",
        "profile_number.toml": "profile = 5\n",
        "profile_broken.toml": 'goal_topic = "/g\n',
    }
    for name, text in texts.items():
        (inp / name).write_text(text)
    (inp / "pre_latin1.toml").write_bytes("[preconditions]\n# café\n".encode("latin-1"))
    for name in ("pre_huge.toml", "profile_huge.toml"):
        B.sparse_file(inp / name, READ_WHOLE_LIMIT + 1, b"# a comment, then nothing\n")

    # Recordings.
    B.write_session_mcap(inp / "goal_sec_string.mcap", 6, "odom", B.set_goal_stamp(2, "abc"))
    B.write_session_mcap(inp / "goal_sec_list.mcap", 6, "odom", B.set_goal_stamp(2, [1]))
    B.write_session_mcap(inp / "goal_sec_huge.mcap", 6, "odom", B.set_goal_stamp(2, 1e300))
    B.write_session_mcap(inp / "goal_sec_fraction.mcap", 6, "odom", B.set_goal_stamp(2, 1.5))
    B.write_session_mcap(inp / "tf_sec_string.mcap", 6, "odom", B.set_tf_stamp(3, "abc"))
    zstd = B.write_session_mcap(
        root / "zstd.mcap", 12, compression=CompressionType.ZSTD, chunk_size=600
    )
    B.corrupt_chunk(zstd, inp / "corrupt_zstd_chunk.mcap", 2)
    recording = (inp / "s.mcap").read_bytes()
    (inp / "truncated.mcap").write_bytes(recording[: len(recording) // 2])

    change, encoded = B.deeply_nested(30_000)
    B.write_session_mcap(inp / "deeply_nested.mcap", 3, change=change, encoded=encoded)
    (inp / "garbage.mcap").write_bytes(b"\x89MCAP0\r\n" + bytes(range(256)) * 4)
    (inp / "garbage.bag").write_bytes(b"#ROSBAG V2.0\n" + bytes(range(256)) * 4)
    (inp / "old.bag").write_bytes(b"#ROSBAG V1.2\n" + b"\x00" * 64)
    bag = inp / "bad_rosbag2"
    bag.mkdir()
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: [unclosed\n")
    (bag / "bad_rosbag2_0.db3").write_bytes(b"SQLite format 3\x00" + b"\x00" * 200)

    # Diagnoses, synthetic experiences, models: written by our own formats writers.
    learned.result()
    model_bytes = (inp / "m.json").read_bytes()
    model_id = hashlib.sha256(model_bytes).hexdigest()[:16]
    experiences = read_parquet_experiences(inp / "s.parquet")
    failures = experiences.take(experiences.failed)
    table = diagnoses_table(diagnosis_columns(failures, model_id))
    write_parquet(table, inp / "diagnoses.parquet")
    write_parquet(
        diagnoses_table(diagnosis_columns(failures, "0" * 16)),
        inp / "diagnoses_other_model.parquet",
    )
    f = len(failures)
    B.write_table(
        B.replaced(table, "falsifying_x", pa.array(["left"] * f)), inp / "diagnoses_strings.parquet"
    )
    B.write_table(
        table.append_column("support", table.column("support")), inp / "diagnoses_duplicate.parquet"
    )
    B.write_table(
        B.replaced(table, "support", pa.array([["high"]] * f, pa.list_(pa.string()))),
        inp / "diagnoses_support_strings.parquet",
    )
    B.write_table(
        B.replaced(table, "episode_id", pa.array(list(range(f)))),
        inp / "diagnoses_episode_numbers.parquet",
    )
    B.write_table(table.drop_columns(["falsifying_z"]), inp / "diagnoses_missing_column.parquet")
    write_diagnoses_mcap(inp / "diagnoses.mcap", table, [])
    B.rewrite_mcap(
        inp / "diagnoses.mcap",
        inp / "diagnoses_x_f_string.mcap",
        "/execmodel/diagnoses",
        lambda i, row: row.__setitem__("falsifying_x", "left"),
    )
    synthetic = synthetic_experiences(failures, failures.gripper, np.ones(f, dtype=bool))
    write_experiences_mcap(inp / "synthetic.mcap", experiences_to_table(synthetic), [])
    changes = {
        "sec_string": lambda row: row["stamp"].__setitem__("sec", "abc"),
        "sec_list": lambda row: row["stamp"].__setitem__("sec", [1]),
        "sec_huge": lambda row: row["stamp"].__setitem__("sec", 1e300),
    }
    for what, change in changes.items():
        B.rewrite_mcap(
            inp / "synthetic.mcap",
            inp / f"synthetic_{what}.mcap",
            "/execmodel/synthetic_experiences",
            lambda i, row, change=change: change(row) if i == 1 else None,
        )
    text = model_bytes.decode()
    version = f'"version": {json.loads(text)["version"]}'
    assert version in text
    digits = text.replace(version, version + "0" * 5000, 1)
    (inp / "model_digits.json").write_text(digits)
    document = json.loads(text)
    (inp / "model_unknown_key.json").write_text(json.dumps({**document, "colour": "red"}))
    # Hyperparameters that make the kernel matrix singular (the ARD kernel's noise variance is
    # its diagonal), refused as out of their range.
    document["success_model"].update(length_scale=[1e12, 1e12, 1e12], noise_variance=1e-300)
    (inp / "model_singular.json").write_text(json.dumps(document))


@pytest.fixture(scope="module")
def corpus(tmp_path_factory: pytest.TempPathFactory) -> Corpus:
    root = tmp_path_factory.mktemp("reliability")
    _make_inputs(root)
    for case in CASES:
        (root / "out" / case.name).mkdir(parents=True)
    for name in ("extract_output_is_a_pipe", "simulate_output_is_a_pipe"):
        B.fifo(root / "out" / name / "e.parquet")
    (root / "out" / "existing_output_without_force" / "results.parquet").write_text("not ours\n")
    inputs_before = _state(root / "in", root)  # named as the cases name them: in/...
    outputs_before = {case.name: _state(root / "out" / case.name) for case in CASES}
    workers = max(2, os.cpu_count() or 2)
    # Cases that may block or read a device run as processes under a memory cap and a timeout;
    # the others in this process (tests/cli_runner.py), one after the other, while they wait.
    apart = {c.name for c in CASES if c.hangs or any("/dev/" in a for a in c.args) or SUBPROCESS}
    with ThreadPoolExecutor(workers) as pool, ThreadPoolExecutor(8) as waiting:
        futures = {
            case.name: (waiting if case.hangs else pool).submit(
                run_limited, root, case.command(), HANG_TIMEOUT if case.hangs else TIMEOUT
            )
            for case in sorted(CASES, key=lambda c: not c.hangs)
            if case.name in apart
        }
        results = {
            case.name: run_cli(root, job(*case.command()))
            for case in CASES
            if case.name not in apart
        }
        results |= {name: future.result() for name, future in futures.items()}
    return Corpus(root, results, inputs_before, _state(root / "in", root), outputs_before)


def test_the_inputs_the_cases_name_are_checked(corpus: Corpus) -> None:
    """Most cases read a file of the corpus's inputs; each is checked unchanged after them."""
    named = [c for c in CASES if any(a in corpus.inputs_before for a in c.args)]
    assert len(named) >= 30, len(named)


def test_the_corpus_is_large_enough() -> None:
    working = [c for c in CASES if c.needs is None]
    assert len(working) >= 40, len(working)
    commands = {c.args[0] for c in CASES}
    for command in (
        "learn",
        "diagnose",
        "correct",
        "retrain",
        "extract",
        "evaluate",
        "simulate",
        "sample",
    ):
        assert command in commands, command
    assert len({c.name for c in CASES}) == len(CASES)


@pytest.mark.parametrize("case", [_mark(c) for c in CASES])
def test_bad_input_exits_2_with_one_line_and_leaves_nothing(corpus: Corpus, case: Case) -> None:
    result = corpus.results[case.name]
    assert result.returncode == 2, (result.returncode, result.stderr[-2000:])
    assert result.stdout == "", result.stdout
    assert "Traceback" not in result.stderr
    lines = result.stderr.splitlines()
    assert len(lines) == 1, result.stderr
    line = lines[0]
    assert line.startswith("execmodel: error: "), line
    assert "internal error" not in line
    assert len(line) < 400, line
    for word in case.says:
        assert word in line, (word, line)
    assert _state(corpus.root / "out" / case.name) == corpus.outputs_before[case.name]
    for arg in case.args:
        if arg.startswith("in/") and arg in corpus.inputs_before:
            assert corpus.inputs_after.get(arg) == corpus.inputs_before[arg], arg


def test_no_input_is_written_by_any_case(corpus: Corpus) -> None:
    """Not rewritten either, even with the same bytes: its inode and ctime are the same."""
    assert corpus.inputs_after == corpus.inputs_before
