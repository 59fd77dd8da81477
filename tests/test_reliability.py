"""Reliability: bad input exits 2 with one line and leaves nothing behind; writes are atomic.

1. **The corpus.** Bad inputs for every command (made here from a simulated session, see
   ``bad_inputs``), each run as a real process: exit 2, nothing on stdout, exactly one line on
   stderr, no traceback, nothing left in the case's output folder (no temporary file either),
   every input byte-identical afterwards. Cases that need changes outside ``formats/`` are marked
   ``xfail(strict=True)`` with what they need, so that they flip when it is done.
2. **Killed writes.** ``simulate`` killed with SIGKILL at several moments of a long write leaves
   the older output as it was; a later run removes the temporary file the killed one left, and
   a temporary file that a live writer holds is never removed.
3. **Atomic outputs, permissions, stale files, regular files, markers, salvage**, in-process.
4. **Fuzz** (hypothesis, bounded, derandomised): the Parquet, MCAP, profile-TOML and
   preconditions-TOML readers raise nothing but InputError.
"""

from __future__ import annotations

import hashlib
import json
import os
import signal
import stat
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import bad_inputs as B
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from cli_runner import CONTROLLED, SUBPROCESS, job, run_cli
from execmodel.core.handle_grasp import HANDLE_GRASP
from execmodel.formats import atomic
from execmodel.formats.atomic import (
    atomic_output,
    atomic_outputs,
    check_replaceable,
    remove_stale_temporaries,
    temporary_name_pattern,
)
from execmodel.formats.diagnoses import SCHEMA as DIAGNOSES_SCHEMA
from execmodel.formats.diagnoses import diagnoses_table, read_diagnoses
from execmodel.formats.errors import InputError
from execmodel.formats.experiences import (
    experiences_to_table,
    read_handle_table,
    read_parquet_experiences,
    synthetic_experiences,
    write_parquet,
)
from execmodel.formats.inputs import (
    READ_WHOLE_LIMIT,
    check_output,
    check_regular_file,
    open_regular,
    output_kind,
    read_regular_bytes,
)
from execmodel.formats.logs import read_logs
from execmodel.formats.mcap_results import (
    read_diagnoses_mcap,
    read_experiences_mcap,
    write_diagnoses_mcap,
    write_experiences_mcap,
)
from execmodel.formats.mcap_session import write_session_mcap
from execmodel.formats.preconditions_file import read_preconditions_toml
from execmodel.formats.profile import read_profile
from hypothesis import HealthCheck, given, reject, settings
from hypothesis import strategies as st
from mcap.writer import CompressionType

ROOT = os.geteuid() == 0
EPISODES = "30"
#: Every corpus process runs under this address-space limit, so that a reader that reads a
#: device until memory runs out fails instead of taking the machine's memory. A run needs about
#: 2 GiB of address space (thread stacks, allocator arenas); closer limits make threads fail.
MEMORY_LIMIT = 8 * 2**30
TIMEOUT = 60.0  # seconds, a normal case
HANG_TIMEOUT = 30.0  # seconds, a case that may block (pipes): they run beside the others
BOOT = (
    "import resource, runpy, sys; "
    f"resource.setrlimit(resource.RLIMIT_AS, ({MEMORY_LIMIT}, {MEMORY_LIMIT})); "
    "sys.argv = ['execmodel', *sys.argv[1:]]; "
    "runpy.run_module('execmodel.cli.app', run_name='__main__', alter_sys=True)"
)
TOO_LONG_FOR_TEMPORARY = "g" * 245 + ".parquet"  # a legal name; its temporary name is longer


# ---------------------------------------------------------------------------------------------
# The corpus
# ---------------------------------------------------------------------------------------------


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


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _state(folder: Path) -> dict[str, str]:
    """Every entry under ``folder`` (hidden ones too) -> its SHA-256 ("" for non-files)."""
    out = {}
    for path in sorted(folder.rglob("*")):
        regular = path.is_file() and not path.is_symlink()
        out[str(path.relative_to(folder))] = _digest(path) if regular else ""
    return out


def _env() -> dict[str, str]:
    return {k: v for k, v in os.environ.items() if k not in CONTROLLED}


def run_limited(cwd: Path, args: list[str], timeout: float) -> subprocess.CompletedProcess[str]:
    """The CLI under the memory limit; a run that outlives ``timeout`` is killed and reported
    with returncode None."""
    try:
        return subprocess.run(
            [sys.executable, "-c", BOOT, *args],
            cwd=cwd,
            env=_env(),
            capture_output=True,
            text=True,
            timeout=timeout,
        )
    except subprocess.TimeoutExpired:
        return subprocess.CompletedProcess(args, None, "", f"(timed out after {timeout} s)")  # type: ignore[arg-type]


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
    inputs_before: dict[str, str]
    inputs_after: dict[str, str]
    outputs_before: dict[str, dict[str, str]]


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
    table = diagnoses_table(_diagnosis_columns(failures, model_id))
    write_parquet(table, inp / "diagnoses.parquet")
    write_parquet(
        diagnoses_table(_diagnosis_columns(failures, "0" * 16)),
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
    digits = text.replace('"version": 1', '"version": 1' + "0" * 5000, 1)
    (inp / "model_digits.json").write_text(digits)
    document = json.loads(text)
    (inp / "model_unknown_key.json").write_text(json.dumps({**document, "colour": "red"}))
    document["success_model"].update(length_scale=1e12, jitter=1e-300)
    (inp / "model_singular.json").write_text(json.dumps(document))


def _diagnosis_columns(failures, model_id: str) -> dict[str, list]:
    f = len(failures)
    columns = {
        "episode_id": failures.episode_id.tolist(),
        "stamp": failures.stamp,
        "relations": [["above"]] * f,
        "support": [[1.0]] * f,
        "falsifying_x": failures.gripper[:, 0].tolist(),
        "falsifying_y": failures.gripper[:, 1].tolist(),
        "falsifying_z": (failures.gripper[:, 2] - 0.01).tolist(),
        "expansions": [1] * f,
        "exhausted_runs": [0] * f,
        "already_violated": [[]] * f,
        "explanation": ["The gripper was above the handle."] * f,
        "model_id": [model_id] * f,
    }
    constants = {
        "runs": 2,
        "alpha": 0.8,
        "samples": 200,
        "sigma_x": 0.003,
        "sigma_y": 0.013,
        "sigma_z": 0.002,
        "expansion": 0.05,
        "max_expansions": 200,
        "seed": 0,
    }
    columns.update({name: [value] * f for name, value in constants.items()})
    return columns


@pytest.fixture(scope="module")
def corpus(tmp_path_factory: pytest.TempPathFactory) -> Corpus:
    root = tmp_path_factory.mktemp("reliability")
    _make_inputs(root)
    for case in CASES:
        (root / "out" / case.name).mkdir(parents=True)
    for name in ("extract_output_is_a_pipe", "simulate_output_is_a_pipe"):
        B.fifo(root / "out" / name / "e.parquet")
    (root / "out" / "existing_output_without_force" / "results.parquet").write_text("not ours\n")
    inputs_before = _state(root / "in")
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
    return Corpus(root, results, inputs_before, _state(root / "in"), outputs_before)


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


def test_inputs_are_byte_identical_after_every_case(corpus: Corpus) -> None:
    assert corpus.inputs_after == corpus.inputs_before


# ---------------------------------------------------------------------------------------------
# Killed writes
# ---------------------------------------------------------------------------------------------


def _force(command: str) -> list[str]:
    """``--force`` where the command has it (an existing output is refused without it)."""
    import typer.main
    from execmodel.cli.app import app

    params = typer.main.get_command(app).commands[command].params  # type: ignore[attr-defined]
    return ["--force"] if any("--force" in p.opts for p in params) else []


def _start(cwd: Path, *args: str) -> subprocess.Popen[bytes]:
    return subprocess.Popen(
        [sys.executable, "-m", "execmodel.cli.app", *args],
        cwd=cwd,
        env=_env(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )


def _temporaries(target: Path) -> list[Path]:
    pattern = temporary_name_pattern(target)
    return sorted(p for p in target.parent.iterdir() if pattern.match(p.name))


def _wait_for_new_temporary(target: Path, known: list[Path], process) -> Path:
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        new = [p for p in _temporaries(target) if p not in known]
        if new:
            return new[0]
        assert process.poll() is None, "the write ended before its temporary file was seen"
        time.sleep(0.005)
    raise AssertionError("no temporary file appeared")


def _kill(process: subprocess.Popen[bytes]) -> None:
    process.send_signal(signal.SIGKILL)
    assert process.wait(timeout=30) == -signal.SIGKILL, "the write ended before it was killed"


LONG_WRITE = ("simulate", "--episodes", "50000", "--seed", "5")  # writes for seconds


@pytest.mark.slow
def test_a_killed_write_keeps_the_old_output_and_a_later_run_cleans_up(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    target = tmp_path / "big.mcap"
    old = b"an older output that must survive\n"
    target.write_bytes(old)
    target.chmod(0o640)
    command = [*LONG_WRITE, "-o", target.name, *_force("simulate")]

    def unharmed() -> None:
        assert target.read_bytes() == old
        assert stat.S_IMODE(target.stat().st_mode) == 0o640

    # Killed while it starts, before it writes anything.
    early = _start(tmp_path, *command)
    time.sleep(0.2)
    _kill(early)
    unharmed()
    assert _temporaries(target) == []

    # Killed as its temporary file appears, then in the middle of writing it. Each run may
    # remove what the run before it left (once that is older than STALE_AFTER_SECONDS).
    seen: list[Path] = []
    for delay in (0.0, 0.5):
        process = _start(tmp_path, *command)
        own = _wait_for_new_temporary(target, seen, process)
        time.sleep(delay)
        _kill(process)
        unharmed()
        assert own in _temporaries(target)
        seen.append(own)
        assert set(_temporaries(target)) <= set(seen)

    # A temporary file that a live writer holds is never removed, however old it looks; the
    # dead runs' files are.
    monkeypatch.setattr(atomic, "STALE_AFTER_SECONDS", -1.0)
    live = _start(tmp_path, *command)
    held = _wait_for_new_temporary(target, seen, live)
    removed = remove_stale_temporaries(target)
    assert held not in removed and held.exists()
    assert set(removed) <= set(seen)
    assert _temporaries(target) == [held]
    _kill(live)
    monkeypatch.undo()
    unharmed()

    # A later run removes what the killed one left, writes its output, keeps the permissions.
    time.sleep(max(0.0, atomic.STALE_AFTER_SECONDS + 0.2 - (time.time() - held.stat().st_mtime)))
    finished = subprocess.run(
        [
            sys.executable,
            "-m",
            "execmodel.cli.app",
            "simulate",
            "--episodes",
            "3",
            "-o",
            target.name,
            *_force("simulate"),
        ],
        cwd=tmp_path,
        env=_env(),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert finished.returncode == 0, finished.stderr
    assert _temporaries(target) == []
    assert target.read_bytes().startswith(b"\x89MCAP0\r\n")
    assert stat.S_IMODE(target.stat().st_mode) == 0o640
    assert sorted(p.name for p in tmp_path.iterdir()) == ["big.mcap"]


# ---------------------------------------------------------------------------------------------
# Atomic outputs, in-process
# ---------------------------------------------------------------------------------------------


class _Boom(Exception):
    pass


def test_several_outputs_land_together(tmp_path: Path) -> None:
    a, b = tmp_path / "a.parquet", tmp_path / "b.mcap"
    a.write_bytes(b"old a")
    with atomic_outputs([a, b]) as (ta, tb):
        ta.write_bytes(b"new a")
        tb.write_bytes(b"new b")
        assert a.read_bytes() == b"old a" and not b.exists()
    assert (a.read_bytes(), b.read_bytes()) == (b"new a", b"new b")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.parquet", "b.mcap"]


@pytest.mark.parametrize("error", [_Boom, KeyboardInterrupt])
def test_a_failure_before_the_renames_writes_none_of_the_outputs(
    tmp_path: Path, error: type
) -> None:
    a, b = tmp_path / "a.parquet", tmp_path / "b.mcap"
    a.write_bytes(b"old a")
    with pytest.raises(error):
        with atomic_outputs([a, b]) as (ta, tb):
            ta.write_bytes(b"new a")
            tb.write_bytes(b"half of b")
            raise error()
    assert a.read_bytes() == b"old a" and not b.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.parquet"]


def test_an_output_that_cannot_be_created_writes_none(tmp_path: Path) -> None:
    a = tmp_path / "a.parquet"
    a.write_bytes(b"old a")
    long_name = tmp_path / ("x" * 256)
    with pytest.raises(OSError):
        with atomic_outputs([a, long_name]) as _:
            raise AssertionError("the body must not run")
    assert a.read_bytes() == b"old a"
    assert [p.name for p in tmp_path.iterdir()] == ["a.parquet"]


def test_a_failure_while_flushing_writes_none(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    a, b = tmp_path / "a.parquet", tmp_path / "b.mcap"
    calls = []

    def fsync(fd: int) -> None:
        calls.append(fd)
        if len(calls) == 2:
            raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "fsync", fsync)
    with pytest.raises(OSError):
        with atomic_outputs([a, b]) as (ta, tb):
            ta.write_bytes(b"a")
            tb.write_bytes(b"b")
    assert list(tmp_path.iterdir()) == []


def test_a_failing_rename_is_best_effort_and_leaves_no_temporary(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Documented: a rename that fails leaves the earlier targets replaced, the later ones as
    they were, and no temporary file."""
    a, b = tmp_path / "a.parquet", tmp_path / "b.mcap"
    b.write_bytes(b"old b")
    real = os.replace

    def replace(source, target) -> None:
        if Path(target) == b:
            raise OSError(30, "Read-only file system")
        real(source, target)

    monkeypatch.setattr(os, "replace", replace)
    with pytest.raises(OSError):
        with atomic_outputs([a, b]) as (ta, tb):
            ta.write_bytes(b"new a")
            tb.write_bytes(b"new b")
    assert (a.read_bytes(), b.read_bytes()) == (b"new a", b"old b")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.parquet", "b.mcap"]


def test_a_writer_handed_a_temporary_path_writes_it_in_place(tmp_path: Path) -> None:
    """Writers that are atomic themselves (write_parquet, write_model) called on the temporary
    paths of an enclosing atomic_outputs: no temporary of a temporary, the lock is kept, and
    the enclosing call decides."""
    a, b = tmp_path / "a.parquet", tmp_path / "b.bin"
    table = experiences_to_table(_small_experiences())
    with pytest.raises(_Boom):
        with atomic_outputs([a, b]) as (ta, tb):
            write_parquet(table, ta)
            inode = ta.stat().st_ino
            with atomic_output(tb) as inner:
                assert inner == tb
                inner.write_bytes(b"b")
            assert ta.stat().st_ino == inode  # still the locked file
            assert sorted(p.name for p in tmp_path.iterdir()) == sorted([ta.name, tb.name])
            raise _Boom()
    assert list(tmp_path.iterdir()) == []
    with atomic_outputs([a, b]) as (ta, tb):
        write_parquet(table, ta, kind="experiences")
        atomic.write_bytes_atomically(tb, b"b")
    assert output_kind(a) == "experiences" and b.read_bytes() == b"b"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.parquet", "b.bin"]


def test_an_output_named_twice_is_an_input_error(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="named twice"):
        with atomic_outputs([tmp_path / "a.parquet", tmp_path / "." / "a.parquet"]):
            pass
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("mode", [0o600, 0o640, 0o664, 0o444])
def test_a_replaced_output_keeps_its_permission_bits(tmp_path: Path, mode: int) -> None:
    target = tmp_path / "out.parquet"
    target.write_bytes(b"old")
    target.chmod(mode)
    previous = os.umask(0o022)
    try:
        with atomic_output(target) as temporary:
            temporary.write_bytes(b"new")
    finally:
        os.umask(previous)
    assert target.read_bytes() == b"new"
    assert stat.S_IMODE(target.stat().st_mode) == mode


@pytest.mark.parametrize("umask, mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_a_new_output_follows_the_umask(tmp_path: Path, umask: int, mode: int) -> None:
    target = tmp_path / "new.parquet"
    previous = os.umask(umask)
    try:
        with atomic_output(target) as temporary:
            temporary.write_bytes(b"new")
    finally:
        os.umask(previous)
    assert stat.S_IMODE(target.stat().st_mode) == mode


def _aged(path: Path, seconds: float = 60.0) -> Path:
    when = time.time() - seconds
    os.utime(path, (when, when), follow_symlinks=False)
    return path


def test_stale_temporaries_of_the_target_and_only_those_are_removed(tmp_path: Path) -> None:
    target = tmp_path / "out.parquet"
    stale = tmp_path / ".out.parquet.ab_c1234.tmp"
    stale.write_bytes(b"left by a killed run")
    _aged(stale)
    young = tmp_path / ".out.parquet.zzzzzzzz.tmp"
    young.write_bytes(b"just made: perhaps not locked yet")
    kept = {
        ".out.parquet.abc.tmp": b"not our pattern (3 characters)",
        ".out.parquet.ABCDEFGH.tmp": b"not our pattern (capitals)",
        ".other.parquet.abcdefgh.tmp": b"another target's",
        "out.parquet.abcdefgh.tmp": b"not hidden",
        ".out.parquet.abcdefgh.tmp.bak": b"something else",
        "notes.txt": b"the user's",
    }
    for name, data in kept.items():
        (tmp_path / name).write_bytes(data)
        _aged(tmp_path / name)
    folder = tmp_path / ".out.parquet.folder00.tmp"
    folder.mkdir()
    _aged(folder)
    link = tmp_path / ".out.parquet.link0000.tmp"
    link.symlink_to(tmp_path / "notes.txt")
    _aged(link)
    locked = tmp_path / ".out.parquet.locked00.tmp"
    locked.write_bytes(b"a live writer's")
    _aged(locked)
    import fcntl

    with open(locked, "rb") as holder:
        fcntl.flock(holder.fileno(), fcntl.LOCK_EX)
        with atomic_output(target) as temporary:
            temporary.write_bytes(b"result")
    assert not stale.exists()
    assert young.exists() and locked.exists() and folder.is_dir() and link.is_symlink()
    for name, data in kept.items():
        assert (tmp_path / name).read_bytes() == data
    assert target.read_bytes() == b"result"
    young.unlink()
    assert remove_stale_temporaries(target) == [locked]  # its writer is gone now


def test_a_long_target_name_gets_a_temporary_name_that_fits(tmp_path: Path) -> None:
    target = tmp_path / TOO_LONG_FOR_TEMPORARY
    with atomic_output(target) as temporary:
        assert len(temporary.name) <= 255
        assert temporary_name_pattern(target).match(temporary.name)
        temporary.write_bytes(b"x")
    assert target.read_bytes() == b"x"


def test_check_replaceable(tmp_path: Path) -> None:
    target = tmp_path / "results.parquet"
    assert check_replaceable(target, force=False) == target
    target.write_text("not ours")
    with pytest.raises(InputError, match=r"results.parquet: exists; --force replaces it"):
        check_replaceable(target, force=False)
    assert check_replaceable(target, force=True) == target
    with pytest.raises(InputError, match="folder"):
        check_replaceable(tmp_path, force=True)
    pipe = B.fifo(tmp_path / "pipe.parquet")
    with pytest.raises(InputError, match="not a regular file"):
        check_replaceable(pipe, force=True)
    dangling = tmp_path / "dangling.parquet"
    dangling.symlink_to(tmp_path / "nowhere")
    with pytest.raises(InputError, match="--force"):
        check_replaceable(dangling, force=False)
    assert check_replaceable(dangling, force=True) == dangling
    with pytest.raises(InputError, match="--force"):
        check_output(target, [], (".parquet",), force=False)
    assert check_output(target, [], (".parquet",)) == target  # the default keeps replacing
    assert target.read_text() == "not ours"


# ---------------------------------------------------------------------------------------------
# Regular files and sizes
# ---------------------------------------------------------------------------------------------


def test_only_regular_files_are_opened(tmp_path: Path) -> None:
    pipe = B.fifo(tmp_path / "pipe")
    for path, words in (
        (pipe, "not a regular file"),
        (Path("/dev/zero"), "not a regular file"),
        (tmp_path, "folder"),
        (tmp_path / "missing", "cannot read"),
    ):
        with pytest.raises(InputError, match=words) as caught:
            with open_regular(path):
                pass
        assert caught.value.path == str(path)
        with pytest.raises(InputError, match=words):
            check_regular_file(path)
    good = tmp_path / "good.toml"
    good.write_bytes(b"a = 1\n")
    with open_regular(good, limit=6) as stream:
        assert stream.read() == b"a = 1\n"
    assert check_regular_file(good).st_size == 6
    with pytest.raises(InputError, match="too large"):
        open_regular(good, limit=5)
    huge = B.sparse_file(tmp_path / "huge.toml", READ_WHOLE_LIMIT + 1)
    with pytest.raises(InputError, match="too large"):
        read_regular_bytes(huge)


def test_an_error_line_stays_one_line_whatever_the_file_is_called(tmp_path: Path) -> None:
    path = tmp_path / "two\nlines.parquet"
    path.write_bytes(b"")
    with pytest.raises(InputError) as caught:
        read_parquet_experiences(path)
    assert "\n" not in str(caught.value)
    assert "two\\nlines.parquet" in str(caught.value)
    assert "\n" not in str(InputError(None, "a\nmulti-line\n  problem"))


# ---------------------------------------------------------------------------------------------
# Markers of our own outputs
# ---------------------------------------------------------------------------------------------


def _small_experiences():
    from execmodel.formats.experiences import simulated_experiences

    boxes = np.array([[0.70, -0.06, 0.53, 0.72, 0.07, 0.56]] * 3)
    gripper = boxes[:, :3] + 0.01
    return simulated_experiences(
        boxes,
        gripper,
        np.array([True, False, False]),
        [(), ("above",), ("below",)],
        1_767_700_000 * 10**9,
        10**9,
    )


def test_our_outputs_say_what_they_are(tmp_path: Path) -> None:
    experiences = _small_experiences()
    failures = experiences.take(experiences.failed)
    table = experiences_to_table(experiences)
    write_parquet(table, tmp_path / "plain.parquet")
    write_parquet(table, tmp_path / "simulated.parquet", kind="simulated")
    write_parquet(experiences_to_table(experiences, kind="experiences"), tmp_path / "e.parquet")
    synthetic = synthetic_experiences(failures, failures.gripper, np.ones(2, dtype=bool))
    write_parquet(experiences_to_table(synthetic), tmp_path / "syn.parquet", kind="synthetic")
    diagnoses = diagnoses_table(_diagnosis_columns(failures, "0" * 16))
    write_parquet(diagnoses, tmp_path / "d.parquet")
    write_diagnoses_mcap(tmp_path / "d.mcap", diagnoses, [])
    write_experiences_mcap(tmp_path / "syn.mcap", experiences_to_table(synthetic), [])
    recording = B.write_session_mcap(tmp_path / "robot.mcap", 3)
    (tmp_path / "text.parquet").write_text("text")
    B.fifo(tmp_path / "pipe.parquet")
    cut = (tmp_path / "d.mcap").read_bytes()
    (tmp_path / "cut.mcap").write_bytes(cut[: len(cut) // 2])
    expected = {
        "plain.parquet": None,
        "simulated.parquet": "simulated",
        "e.parquet": "experiences",
        "syn.parquet": "synthetic",
        "d.parquet": "diagnoses",
        "d.mcap": "diagnoses",
        "syn.mcap": "synthetic",
        recording.name: None,
        "text.parquet": None,
        "pipe.parquet": None,
        "cut.mcap": None,
        "missing.parquet": None,
    }
    assert {name: output_kind(tmp_path / name) for name in expected} == expected
    assert DIAGNOSES_SCHEMA.metadata == {b"execmodel.kind": b"diagnoses"}
    # The readers do not mind the marker.
    assert read_parquet_experiences(tmp_path / "syn.parquet").synthetic.all()
    assert len(read_diagnoses(tmp_path / "d.parquet").episode_id) == 2
    assert len(read_diagnoses_mcap(tmp_path / "d.mcap").episode_id) == 2
    assert len(read_experiences_mcap(tmp_path / "syn.mcap")) == 2


# ---------------------------------------------------------------------------------------------
# Salvage of a corrupt zstd chunk
# ---------------------------------------------------------------------------------------------


def test_salvage_skips_a_corrupt_zstd_chunk_and_keeps_the_chunks_around_it(tmp_path: Path) -> None:
    intact = B.write_session_mcap(
        tmp_path / "session.mcap", 12, compression=CompressionType.ZSTD, chunk_size=600
    )
    chunks = B.chunk_offsets(intact)
    assert len(chunks) >= 5 and all(size < length for _, length, size in chunks)
    damaged = tmp_path / "damaged" / "session.mcap"
    damaged.parent.mkdir()
    B.corrupt_chunk(intact, damaged, 2)
    with pytest.raises(InputError, match="--salvage"):
        read_logs([damaged])
    whole, _, _ = read_logs([intact])
    got, _, reports = read_logs([damaged], salvage=True)
    assert "skipped 1 damaged chunk" in reports[0].salvage and "ZstdError" in reports[0].salvage
    assert 0 < reports[0].skipped_damaged <= 3
    ids = got.episode_id.tolist()
    assert len(ids) == len(whole) - reports[0].skipped_damaged
    everything = whole.episode_id.tolist()
    lost = [i for i in everything if i not in ids]
    first, last = everything.index(lost[0]), everything.index(lost[-1])
    assert 0 < first and last < len(everything) - 1, "nothing kept on one side of the chunk"
    assert lost == everything[first : last + 1]
    keep = np.isin(whole.episode_id, ids)
    np.testing.assert_array_equal(got.gripper, whole.gripper[keep])
    np.testing.assert_array_equal(got.boxes, whole.boxes[keep])
    np.testing.assert_array_equal(got.success, whole.success[keep])


# ---------------------------------------------------------------------------------------------
# Fuzz: the readers raise nothing but InputError
# ---------------------------------------------------------------------------------------------

FUZZ = settings(
    max_examples=100,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


@pytest.fixture(scope="module")
def seeds(tmp_path_factory: pytest.TempPathFactory) -> dict[str, bytes]:
    """Small valid files the fuzzers start from."""
    folder = tmp_path_factory.mktemp("seeds")
    experiences = _small_experiences()
    failures = experiences.take(experiences.failed)
    write_parquet(experiences_to_table(experiences), folder / "e.parquet")
    diagnoses = diagnoses_table(_diagnosis_columns(failures, "0" * 16))
    write_parquet(diagnoses, folder / "d.parquet")
    write_diagnoses_mcap(folder / "d.mcap", diagnoses, [])
    synthetic = synthetic_experiences(failures, failures.gripper, np.ones(2, dtype=bool))
    write_experiences_mcap(folder / "syn.mcap", experiences_to_table(synthetic), [])
    B.write_session_mcap(folder / "robot.mcap", 3, "odom")
    write_session_mcap(folder / "ros2.mcap", experiences)  # CDR messages, ros2msg schemas
    B.write_session_mcap(
        folder / "robot_zstd.mcap", 3, compression=CompressionType.ZSTD, chunk_size=300
    )
    return {p.name: p.read_bytes() for p in folder.iterdir()}


@st.composite
def mutated(draw, data: bytes) -> bytes:
    """``data`` with a few bytes changed, a piece cut out or repeated, or cut short."""
    out = bytearray(data)
    for _ in range(draw(st.integers(0, 6))):
        at = draw(st.integers(0, len(out) - 1))
        out[at] = draw(st.integers(0, 255))
    how = draw(st.sampled_from(["keep", "truncate", "splice"]))
    if how == "truncate":
        out = out[: draw(st.integers(0, len(out)))]
    elif how == "splice" and len(out) > 2:
        start = draw(st.integers(0, len(out) - 1))
        end = draw(st.integers(start, min(len(out), start + 64)))
        out[start:end] = draw(st.sampled_from([b"", bytes(out[start:end]) * 2, b"\xff" * 8]))
    return bytes(out)


def _only_input_errors(call) -> None:
    try:
        call()
    except InputError as error:
        assert "\n" not in str(error)


@pytest.fixture(scope="module")
def scratch(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


@pytest.mark.parametrize("seed", ["e.parquet", "d.parquet"])
def test_fuzz_parquet_bytes(seeds: dict[str, bytes], scratch: Path, seed: str) -> None:
    path = scratch / f"bytes-{seed}"

    @FUZZ
    @given(mutated(seeds[seed]))
    def check(data: bytes) -> None:
        path.write_bytes(data)
        _only_input_errors(lambda: read_parquet_experiences(path))
        _only_input_errors(lambda: read_diagnoses(path))
        _only_input_errors(lambda: read_handle_table(path))

    check()


_NAMES = [
    "episode_id",
    "stamp",
    "action",
    "object_type",
    "gripper_x",
    "gripper_y",
    "gripper_z",
    "handle_min_x",
    "handle_min_y",
    "handle_min_z",
    "handle_max_x",
    "handle_max_y",
    "handle_max_z",
    "success",
    "mode",
    "failure_relations",
    "synthetic",
    "source_episode_id",
    "relations",
    "support",
    "falsifying_x",
    "falsifying_y",
    "falsifying_z",
    "other",
]
_INT64 = st.integers(-(2**63), 2**63 - 1)
_TYPES = {
    "string": (pa.string(), st.text(max_size=4)),
    "large_string": (pa.large_string(), st.text(max_size=4)),
    "double": (pa.float64(), st.floats()),
    "float": (pa.float32(), st.floats(width=32)),
    "int64": (pa.int64(), _INT64),
    "bool": (pa.bool_(), st.booleans()),
    "ts_s_utc": (pa.timestamp("s", tz="UTC"), _INT64),
    "ts_ms_utc": (pa.timestamp("ms", tz="UTC"), _INT64),
    "ts_ns_utc": (pa.timestamp("ns", tz="UTC"), _INT64),
    "ts_us": (pa.timestamp("us"), _INT64),
    "list_string": (pa.list_(pa.string()), st.lists(st.none() | st.text(max_size=3), max_size=3)),
    "list_double": (pa.list_(pa.float64()), st.lists(st.none() | st.floats(), max_size=3)),
    "list_int": (pa.list_(pa.int64()), st.lists(_INT64, max_size=3)),
    "null": (pa.null(), st.none()),
    "dictionary": (pa.dictionary(pa.int32(), pa.string()), st.text(max_size=3)),
}


@st.composite
def tables(draw) -> pa.Table:
    """Tables with columns of the experience and diagnoses names (some twice), of any type."""
    rows = draw(st.integers(0, 4))
    names = draw(st.lists(st.sampled_from(_NAMES), min_size=1, max_size=len(_NAMES)))
    arrays = []
    for _ in names:
        kind, values = _TYPES[draw(st.sampled_from(sorted(_TYPES)))]
        column = draw(st.lists(st.none() | values, min_size=rows, max_size=rows))
        if pa.types.is_dictionary(kind):
            arrays.append(pa.array(column, pa.string()).dictionary_encode())
        else:
            arrays.append(pa.array(column, kind))
    return pa.Table.from_arrays(arrays, names=names)


def test_fuzz_parquet_tables(scratch: Path) -> None:
    path = scratch / "table.parquet"

    @FUZZ
    @given(tables())
    def check(table: pa.Table) -> None:
        try:
            pq.write_table(table, path)
        except pa.ArrowException:  # a table Parquet cannot hold (seconds beyond milliseconds')
            reject()
        _only_input_errors(lambda: read_parquet_experiences(path))
        _only_input_errors(lambda: read_diagnoses(path))
        _only_input_errors(lambda: read_handle_table(path))

    check()


@pytest.mark.parametrize(
    "seed", ["robot.mcap", "robot_zstd.mcap", "ros2.mcap", "syn.mcap", "d.mcap"]
)
def test_fuzz_mcap_bytes(seeds: dict[str, bytes], scratch: Path, seed: str) -> None:
    path = scratch / f"bytes-{seed}"

    @FUZZ
    @given(mutated(seeds[seed]), st.booleans())
    def check(data: bytes, salvage: bool) -> None:
        path.write_bytes(data)
        _only_input_errors(lambda: read_logs([path], salvage=salvage))
        if seed == "d.mcap":
            _only_input_errors(lambda: read_diagnoses_mcap(path))
        if seed == "syn.mcap":
            _only_input_errors(lambda: read_experiences_mcap(path))
        _only_input_errors(lambda: output_kind(path))

    check()


_KEYS = [
    "profile",
    "preconditions",
    "goal_topic",
    "frame",
    "tf_topics",
    "tf_tolerance",
    "success_string",
    "name",
    "in_front_of_x",
    "above",
    "mode_a",
    "x",
]


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)  # nan, inf and -inf are TOML too
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return "{" + ", ".join(f"{json.dumps(k)} = {_toml_value(v)}" for k, v in value.items()) + "}"


_SCALARS = st.booleans() | st.integers(-(2**70), 2**70) | st.floats() | st.text(max_size=6)
_VALUES = st.recursive(
    _SCALARS,
    lambda inner: (
        st.lists(inner, max_size=3)
        | st.dictionaries(st.sampled_from(_KEYS) | st.text(max_size=3), inner, max_size=3)
    ),
    max_leaves=8,
)
_DOCUMENTS = st.dictionaries(st.sampled_from(_KEYS) | st.text(max_size=4), _VALUES, max_size=5)


@st.composite
def toml_files(draw) -> bytes:
    """TOML documents of the keys the readers know (values of any type), or any bytes."""
    if draw(st.integers(0, 4)) == 0:
        return draw(st.binary(max_size=40) | st.text(max_size=40).map(str.encode))
    document = draw(_DOCUMENTS)
    lines = [f"{json.dumps(k)} = {_toml_value(v)}" for k, v in document.items()]
    return ("\n".join(lines) + "\n").encode("utf-8", "surrogatepass")


def test_fuzz_profile_toml(scratch: Path) -> None:
    path = scratch / "profile.toml"

    @FUZZ
    @given(toml_files())
    def check(data: bytes) -> None:
        path.write_bytes(data)
        _only_input_errors(lambda: read_profile(path))

    check()


def test_fuzz_preconditions_toml(scratch: Path) -> None:
    path = scratch / "preconditions.toml"

    @FUZZ
    @given(toml_files())
    def check(data: bytes) -> None:
        path.write_bytes(data)
        _only_input_errors(lambda: read_preconditions_toml(path, HANDLE_GRASP))

    check()
