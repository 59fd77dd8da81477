"""Fleet scale: the same bytes with --jobs N and on a Dask cluster, and a failure's rows do not
depend on the other failures of the run."""

from __future__ import annotations

import shutil
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from execmodel.formats.errors import InputError

sys.path.insert(0, str(Path(__file__).parent))
from cli_runner import bad_input, job, run, run_process  # noqa: E402
from fixtures.recording_copies import mcap_start, shifted_mcap, start_stamp  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "sample_logs"


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    """The sample logs, a model learned from them, and the Parquet log cut in two files."""
    folder = tmp_path_factory.mktemp("scale")
    for name in ("handle_grasps.parquet", "handle_grasps.mcap", "paper_preconditions.toml"):
        shutil.copy(SAMPLE / name, folder / name)
    result = run(
        folder,
        "learn",
        "handle_grasps.parquet",
        "--preconditions",
        "paper_preconditions.toml",
        "-o",
        "model.json",
    )
    assert result.returncode == 0, result.stderr
    table = pq.read_table(folder / "handle_grasps.parquet")
    half = table.num_rows // 2
    pq.write_table(table.slice(0, half), folder / "monday.parquet")
    pq.write_table(table.slice(half), folder / "tuesday.parquet")
    for day in (1, 2, 3):  # robot recordings, as the robot writes them
        recording = f"robot-{day}.mcap"
        result = run(folder, "simulate", "--episodes", "30", "--seed", str(day), "-o", recording)
        assert result.returncode == 0, result.stderr
    return folder


def _bytes_of(work: Path, *args: str) -> bytes:
    output = Path(args[args.index("-o") + 1])
    result = run(work, *args, "--force")
    assert result.returncode == 0, result.stderr
    return (work / output).read_bytes()


COMMANDS = {
    "diagnose": ("diagnose", "monday.parquet", "tuesday.parquet", "-m", "model.json"),
    "correct": (
        "correct",
        "monday.parquet",
        "tuesday.parquet",
        "-m",
        "model.json",
        "--method",
        "paper",
    ),
    "predict": ("predict", "monday.parquet", "tuesday.parquet", "-m", "model.json"),
    "extract": ("extract", "robot-1.mcap", "robot-2.mcap", "robot-3.mcap", "monday.parquet"),
}


@pytest.mark.parametrize("command", list(COMMANDS))
def test_jobs_2_writes_the_bytes_of_jobs_1(work: Path, command: str) -> None:
    args = COMMANDS[command]
    one = _bytes_of(work, *args, "-o", f"{command}-1.parquet", "--jobs", "1")
    two = _bytes_of(work, *args, "-o", f"{command}-2.parquet", "--jobs", "2")
    assert one == two
    assert len(pq.read_table(work / f"{command}-1.parquet")) > 40


def test_the_nightly_job_with_jobs_2_writes_the_bytes_of_one_process(work: Path) -> None:
    outputs = {}
    for jobs in ("1", "2"):
        args = ("run", "monday.parquet", "tuesday.parquet", "-m", "model.json")
        result = run(work, *args, "-o", f"night-{jobs}", "--jobs", jobs, "--force")
        assert result.returncode == 0, result.stderr
        outputs[jobs] = {p.name: p.read_bytes() for p in sorted((work / f"night-{jobs}").iterdir())}
    assert outputs["1"] == outputs["2"] and len(outputs["1"]) == 5  # with report.html


def test_a_days_failures_get_the_same_rows_alone_as_with_the_week(work: Path) -> None:
    both = ("diagnose", "tuesday.parquet", "monday.parquet", "-m", "model.json")
    _bytes_of(work, *both, "-o", "week.parquet", "--seed", "3")
    _bytes_of(
        work, "diagnose", "monday.parquet", "-m", "model.json", "-o", "day.parquet", "--seed", "3"
    )
    week = pq.read_table(work / "week.parquet").to_pylist()
    day = pq.read_table(work / "day.parquet").to_pylist()
    by_id = {row["episode_id"]: row for row in week}
    assert len(day) > 20 and len(week) > len(day)
    assert [by_id[row["episode_id"]] for row in day] == day


def test_same_named_recordings_of_two_days_keep_their_rows(work: Path) -> None:
    """day1/grasps.mcap read alone, or with day2/grasps.mcap (the same name, recorded a day
    later): the same diagnoses for day 1's failures, episode ids included."""
    for day in ("day1", "day2"):
        (work / day).mkdir(exist_ok=True)
    shutil.copy(work / "robot-1.mcap", work / "day1" / "grasps.mcap")
    shifted_mcap(work / "robot-2.mcap", work / "day2" / "grasps.mcap", 86_400 * 10**9)
    model = ("-m", "model.json", "--seed", "2")
    _bytes_of(work, "diagnose", "day1/grasps.mcap", *model, "-o", "day1.parquet")
    both = ("day2/grasps.mcap", "day1/grasps.mcap")
    _bytes_of(work, "diagnose", *both, *model, "-o", "days.parquet")
    alone = pq.read_table(work / "day1.parquet").to_pylist()
    together = pq.read_table(work / "days.parquet").to_pylist()
    start = start_stamp(mcap_start(work / "day1" / "grasps.mcap"))
    assert alone and all(r["episode_id"].startswith(f"grasps-{start}-") for r in alone)
    assert len(together) > len(alone)
    of_day1 = {r["episode_id"]: r for r in together}
    assert [of_day1.get(r["episode_id"]) for r in alone] == alone


def test_two_recordings_of_one_name_and_start_are_refused_naming_both(work: Path) -> None:
    """Other bytes, the same name and the same start second: the same attempts with other
    values, bad input naming both files."""
    for day, recording in (("same1", "robot-1.mcap"), ("same2", "robot-2.mcap")):
        (work / day).mkdir(exist_ok=True)
        shutil.copy(work / recording, work / day / "grasps.mcap")
    assert (
        mcap_start(work / "same1/grasps.mcap") // 10**9
        == mcap_start(work / "same2/grasps.mcap") // 10**9
    )
    result = run(work, "extract", "same1", "same2/grasps.mcap", "-o", "same.parquet")
    line = bad_input(result)
    assert "with other values" in line, line
    assert "same1/grasps.mcap" in line and "same2/grasps.mcap" in line, line
    assert not (work / "same.parquet").exists()


def test_corrections_of_a_subset_are_the_same_alone(work: Path) -> None:
    common = ("-m", "model.json", "--method", "paper", "--seed", "5")
    _bytes_of(work, "correct", "monday.parquet", "tuesday.parquet", *common, "-o", "all.parquet")
    _bytes_of(work, "correct", "monday.parquet", *common, "-o", "mon.parquet")
    everything = {r["episode_id"]: r for r in pq.read_table(work / "all.parquet").to_pylist()}
    alone = pq.read_table(work / "mon.parquet").to_pylist()
    assert len(alone) > 20
    assert [everything[row["episode_id"]] for row in alone] == alone


def test_jobs_out_of_range_is_a_usage_error(work: Path) -> None:
    result = run(work, *COMMANDS["diagnose"], "-o", "x.parquet", "--jobs", "-1")
    assert result.returncode == 2
    assert "--jobs" in result.stderr and "Traceback" not in result.stderr


@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=False,
        protocol="tcp",
        host="127.0.0.1",
        dashboard_address=None,
    ) as local:
        yield local.scheduler_address


@pytest.mark.parametrize("command", ["diagnose", "correct", "extract"])
def test_a_dask_cluster_writes_the_bytes_of_one_process(work: Path, cluster, command) -> None:
    args = COMMANDS[command]
    here = _bytes_of(work, *args, "-o", f"{command}-here.parquet")
    there = _bytes_of(work, *args, "-o", f"{command}-dask.parquet", "--scheduler", cluster)
    assert here == there


def test_a_client_in_another_folder_than_the_workers_names_its_logs_absolutely(
    work: Path, cluster
) -> None:
    """A real process in the logs' folder; the workers run in this one, elsewhere."""
    args = (*COMMANDS["extract"], "-o", "far.parquet", "--scheduler", cluster, "--force")
    result = run_process(work, job(*args))
    assert result.returncode == 0, result.stderr
    here = _bytes_of(work, *COMMANDS["extract"], "-o", "near.parquet")
    assert (work / "far.parquet").read_bytes() == here


def test_an_unreachable_scheduler_is_bad_input(work: Path) -> None:
    args = ("-o", "x.parquet", "--scheduler", "tcp://127.0.0.1:9")
    result = run(work, *COMMANDS["diagnose"], *args, EXECMODEL_CONNECT_TIMEOUT="0.2")
    assert "--scheduler tcp://127.0.0.1:9: cannot connect" in bad_input(result)
    assert not (work / "x.parquet").exists()


@pytest.mark.parametrize("address", ["nonsense", "tcp://[::1", "tcp://host"])
def test_a_malformed_scheduler_address_is_bad_input_at_once(work: Path, address: str) -> None:
    result = run(work, *COMMANDS["diagnose"], "-o", "x.parquet", "--scheduler", address)
    assert f"--scheduler {address}: not an address" in bad_input(result)


def _fail_slowly_first(item: int) -> int:
    """Chunk 0 fails after a while, chunk 1 at once, the others succeed."""
    if item == 0:
        time.sleep(0.25)  # long after chunk 1 has failed in the other process
        raise InputError(f"chunk-{item}", "slow failure")
    if item == 1:
        raise InputError(f"chunk-{item}", "fast failure")
    return item


def test_with_jobs_the_error_is_that_of_the_first_failing_chunk() -> None:
    """The chunk that fails first in time is not the first in order: one process's error."""
    from execmodel.core.execution import Workers

    for workers in (Workers(jobs=1), Workers(jobs=2)):
        with pytest.raises(InputError, match="chunk-0: slow failure"):
            workers.map(_fail_slowly_first, [0, 1, 2, 3])
    assert Workers(jobs=2).map(_fail_slowly_first, [2, 3, 4]) == [2, 3, 4]
