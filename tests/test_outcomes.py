"""Outcomes of every type a robot records them in, skips that are never silent, and stamps that
keep their nanoseconds in every output.

The recordings are written by rosbags (ROS 1 ``.bag``; rosbag2 with sqlite3 and MCAP storage),
the detections and goals built by ``mcap_fixtures``; only the outcome topic's type changes from
one recording to the next: ``std_msgs/String``, ``std_msgs/Bool``, ROS 2
``action_msgs/GoalStatusArray`` and a ``…/action/…_GetResult_Response``, ROS 1
``actionlib_msgs/GoalStatusArray`` and an ``…ActionResult``. The status arrays repeat finished
goals and announce goals that are still running, as action servers publish them.
"""

from __future__ import annotations

import datetime as dt
import functools
import json
import shutil
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pyarrow.csv as pacsv
import pyarrow.parquet as pq
import pytest
from cli_runner import CLI, bad_input, only_json_line, run
from fixtures import mcap_fixtures as F
from mcap.reader import make_reader
from rosbags.rosbag1 import Writer as Bag1Writer
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Bag2Writer
from rosbags.typesys import Stores

ROOT = Path(__file__).resolve().parents[1]
ATTEMPTS = F.ROS2_ATTEMPTS  # ten attempts: one without an outcome, one with a second outcome
#: The outcomes the recordings must give, in order (the first outcome after each goal counts).
EXPECTED = [a.outcome for a in ATTEMPTS if a.outcome is not None]
#: Every log time is moved by this much: no stamp is a whole microsecond.
NS_OFFSET = 123_456_789

#: Outcome types by ROS version: (type name, builder of the message for one outcome event).
ROS2_RESULT = "grasp_msgs/action/GraspHandle_GetResult_Response"
ROS2_RESULT_MSG = "int8 status\nbool grasped\n"


@functools.cache
def _typestore(version: int):
    """Made once per version: a store generates each type's serializer at its first use, most
    of the time of writing a short recording."""
    if version == 1:
        return F.ros1_typestore()
    # A store of its own: the shared one (F.ros2_typestore) is not to hold this test's type.
    return F.typestore_of(
        Stores.ROS2_HUMBLE, {**F.VISION_MSGS_HUMBLE, ROS2_RESULT: ROS2_RESULT_MSG}
    )


def _uuid(i: int):
    import numpy as np

    return np.array([i + 1] * 16, dtype=np.uint8)


class OutcomeMessages:
    """The outcome topic's messages of one kind, for the timeline's outcome events."""

    def __init__(self, store, version: int, kind: str) -> None:
        self.T, self.version, self.kind = store.types, version, kind
        self.finished: list[tuple[int, bool]] = []  # (attempt, success) of goals already done

    def typename(self) -> str:
        return {
            "string": "std_msgs/msg/String",
            "bool": "std_msgs/msg/Bool",
            "status": "action_msgs/msg/GoalStatusArray"
            if self.version == 2
            else "actionlib_msgs/msg/GoalStatusArray",
            "result": ROS2_RESULT if self.version == 2 else "actionlib/msg/TestActionResult",
            "int": "std_msgs/msg/Int32",
        }[self.kind]

    def _time(self, ns: int):
        return self.T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)

    def _status(self, attempt: int, code: int, ns: int):
        if self.version == 2:
            info = self.T["action_msgs/msg/GoalInfo"](
                goal_id=self.T["unique_identifier_msgs/msg/UUID"](uuid=_uuid(attempt)),
                stamp=self._time(ns),
            )
            return self.T["action_msgs/msg/GoalStatus"](goal_info=info, status=code)
        goal = self.T["actionlib_msgs/msg/GoalID"](stamp=self._time(ns), id=f"/grasp-{attempt}")
        return self.T["actionlib_msgs/msg/GoalStatus"](goal_id=goal, status=code, text="")

    def _code(self, success: bool) -> int:
        if self.version == 2:
            return 4 if success else 6  # SUCCEEDED, ABORTED
        return 3 if success else 4

    def array(self, statuses: list, ns: int):
        if self.version == 2:
            return self.T[self.typename()](status_list=statuses)
        header = self.T["std_msgs/msg/Header"](seq=0, stamp=self._time(ns), frame_id="")
        return self.T[self.typename()](header=header, status_list=statuses)

    def running(self, attempt: int, ns: int):
        """A status array announcing the goal as executing, and the finished ones again."""
        executing = 2 if self.version == 2 else 1  # EXECUTING, ACTIVE
        statuses = [self._status(a, self._code(s), ns) for a, s in self.finished]
        statuses.append(self._status(attempt, executing, ns))
        return self.array(statuses, ns)

    def outcome(self, event: F.Event, ns: int):
        success = event.text == "success"
        T = self.T
        if self.kind == "string":
            return T["std_msgs/msg/String"](data=event.text)
        if self.kind == "bool":
            return T["std_msgs/msg/Bool"](data=success)
        if self.kind == "int":
            return T["std_msgs/msg/Int32"](data=int(success))
        if self.kind == "status":
            self.finished.append((event.attempt, success))
            statuses = [self._status(a, self._code(s), ns) for a, s in self.finished]
            return self.array(statuses, ns)
        if self.version == 2:
            return T[ROS2_RESULT](status=self._code(success), grasped=success)
        header = T["std_msgs/msg/Header"](seq=event.attempt, stamp=self._time(ns), frame_id="")
        return T["actionlib/msg/TestActionResult"](
            header=header,
            status=self._status(event.attempt, self._code(success), ns),
            result=T["actionlib/msg/TestResult"](result=int(success)),
        )


def _messages(version: int, kind: str, attempts=ATTEMPTS, topics=F.DEFAULT_TOPICS):
    """``(topic, typename, log time, message)`` of the whole recording, in log-time order."""
    store = _typestore(version)
    build = F.RosMessages(store, version)
    outcomes = OutcomeMessages(store, version, kind)
    out = []
    finished: set[int] = set()
    for event in F.timeline(attempts, topics):
        event = replace(event, log_time=event.log_time + NS_OFFSET)
        if event.kind == "goal" and kind == "status":
            # The server accepts the goal: an array with it executing and the finished ones.
            start = event.log_time + 1_000_000
            message = outcomes.running(event.attempt, start)
            out.append((topics.outcome, outcomes.typename(), start, message))
        if event.kind == "outcome":
            if kind in ("status", "result") and event.attempt in finished:
                continue  # a goal finishes once: an action has no second outcome
            finished.add(event.attempt)
            message = outcomes.outcome(event, event.log_time)
            out.append((topics.outcome, outcomes.typename(), event.log_time, message))
            continue
        typename, message = build.build(event)
        out.append((event.topic, typename, event.log_time, message))
    out.sort(key=lambda m: m[2])
    return store, out


def write_recording(path: Path, container: str, kind: str, **options) -> Path:
    """A recording whose outcome topic carries ``kind`` messages: ``bag`` (ROS 1), ``db3`` or
    ``mcap`` (rosbag2 folders); ``options`` go to :func:`_messages` (attempts, topics)."""
    version = 1 if container == "bag" else 2
    store, messages = _messages(version, kind, **options)
    if container == "bag":
        with Bag1Writer(path) as writer:
            connections = {}
            for topic, typename, time, message in messages:
                if topic not in connections:
                    text, md5 = store.generate_msgdef(typename, ros_version=1)
                    connections[topic] = writer.add_connection(
                        topic, typename, msgdef=text, md5sum=md5
                    )
                writer.write(connections[topic], time, store.serialize_ros1(message, typename))
        return path
    storage = StoragePlugin.SQLITE3 if container == "db3" else StoragePlugin.MCAP
    with Bag2Writer(path, version=9, storage_plugin=storage) as writer:
        connections = {}
        for topic, typename, time, message in messages:
            if topic not in connections:
                text, _ = store.generate_msgdef(typename, ros_version=2)
                connections[topic] = writer.add_connection(
                    topic, typename, msgdef=text, rihs01=store.hash_rihs01(typename)
                )
            writer.write(connections[topic], time, store.serialize_cdr(message, typename))
    return path


CASES = [
    ("bag", "string"),
    ("bag", "bool"),
    ("bag", "status"),
    ("bag", "result"),
    ("db3", "bool"),
    ("db3", "status"),
    ("db3", "result"),
    ("mcap", "string"),
    ("mcap", "bool"),
    ("mcap", "status"),
    # Not ("mcap", "result"): the mcap library's ROS 2 decoder refuses message names with an
    # underscore (``GraspHandle_GetResult_Response``), so it cannot read that type from MCAP.
]


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("outcomes")
    for container, kind in CASES:
        write_recording(
            root / f"{kind}_{container}{'.bag' if container == 'bag' else ''}", container, kind
        )
    return root


def _name(container: str, kind: str) -> str:
    return f"{kind}_{container}{'.bag' if container == 'bag' else ''}"


@pytest.mark.parametrize(("container", "kind"), CASES)
def test_every_outcome_type_gives_the_recorded_outcomes(folder: Path, tmp_path, container, kind):
    out = tmp_path / "x.parquet"
    summary = only_json_line(
        run(tmp_path, "extract", folder / _name(container, kind), "-o", out, "--json")
    )
    table = pq.read_table(out)
    assert table.column("success").to_pylist() == EXPECTED
    assert summary["experiences"] == len(EXPECTED)
    assert summary["skipped"] == {
        "without_outcome": 1,
        "without_detection": 0,
        "unknown_outcome": 0,
        "damaged": 0,
        "untransformable": 0,
    }


def test_a_status_array_that_repeats_finished_goals_is_not_read_as_their_outcome(tmp_path):
    """Attempt 3 has no outcome; the array after it still lists attempt 2 as aborted: using it
    would give attempt 3 an outcome it never had."""
    store, messages = _messages(2, "status")
    arrays = [m for _, typename, _, m in messages if typename.endswith("GoalStatusArray")]
    assert any(len(a.status_list) > 1 for a in arrays)  # the fixture does repeat them
    path = write_recording(tmp_path / "rec", "mcap", "status")
    out = tmp_path / "x.jsonl"
    only_json_line(run(tmp_path, "extract", path, "-o", out, "--json"))
    rows = [json.loads(line) for line in out.read_text().splitlines()]
    assert len(rows) == len(EXPECTED)


def test_an_outcome_topic_of_another_type_names_the_topic_its_type_and_the_key(tmp_path):
    path = write_recording(tmp_path / "int_topic", "mcap", "int")
    line = bad_input(run(tmp_path, "extract", path, "-o", tmp_path / "x.parquet"))
    assert "/grasp_handle/outcome" in line and "std_msgs/msg/Int32" in line, line
    assert "outcome_topic" in line, line
    assert not (tmp_path / "x.parquet").exists()


@pytest.mark.parametrize("container", ["bag", "db3", "mcap"])
def test_outcome_strings_the_profile_does_not_know_are_exit_2_listing_them(tmp_path, container):
    topics = replace(F.DEFAULT_TOPICS, success="SUCCEEDED", failure="ABORTED")
    path = write_recording(
        tmp_path / f"rec{'.bag' if container == 'bag' else ''}", container, "string", topics=topics
    )
    line = bad_input(run(tmp_path, "extract", path, "-o", tmp_path / "x.parquet"))
    assert "'SUCCEEDED'" in line and "'ABORTED'" in line, line
    assert "success_string" in line and "failure_string" in line, line
    # The profile that names them reads every attempt.
    profile = tmp_path / "profile.toml"
    profile.write_text('success_string = "SUCCEEDED"\nfailure_string = "ABORTED"\n')
    out = tmp_path / "x.parquet"
    run_ok = run(tmp_path, "extract", path, "-o", out, "--profile", profile, "--json")
    assert only_json_line(run_ok)["experiences"] == len(EXPECTED)


def test_a_profile_topic_missing_from_the_recording_names_it_and_its_key(tmp_path):
    topics = replace(F.DEFAULT_TOPICS, detections="/other/detections")
    path = write_recording(tmp_path / "rec.bag", "bag", "bool", topics=topics)
    line = bad_input(run(tmp_path, "extract", path, "-o", tmp_path / "x.parquet"))
    assert "/handle_detector/detections" in line and "detections_topic" in line, line
    assert "/other/detections" in line, line  # what the recording has


def test_run_on_unknown_outcomes_does_not_report_a_perfect_night(tmp_path):
    topics = replace(F.DEFAULT_TOPICS, success="SUCCEEDED", failure="ABORTED")
    logs = tmp_path / "logs"
    logs.mkdir()
    write_recording(logs / "night", "mcap", "string", topics=topics)
    result = run(tmp_path, "run", logs, "-o", tmp_path / "nightly", "--json")
    line = bad_input(result)
    assert "success_string" in line
    assert not (tmp_path / "nightly" / "report.md").exists()


def test_skips_are_in_every_summary_and_in_the_nightly_report(folder, tmp_path):
    recording = folder / _name("bag", "bool")
    model = tmp_path / "model.json"
    learned = only_json_line(
        run(tmp_path, "learn", ROOT / "sample_logs/handle_grasps.parquet", "-o", model, "--json")
    )
    assert learned["skipped"]["without_outcome"] == 0
    for command in (
        ["diagnose", recording, "-m", model, "-o", tmp_path / "d.parquet"],
        ["correct", recording, "-m", model, "-o", tmp_path / "c.parquet"],
        ["predict", recording, "-m", model, "-o", tmp_path / "p.parquet"],
        ["learn", recording, "-o", tmp_path / "m2.json"],
    ):
        summary = only_json_line(run(tmp_path, *command, "--json"))
        assert summary["skipped"]["without_outcome"] == 1, (command, summary)
    nightly = only_json_line(
        run(tmp_path, "run", recording, "-m", model, "-o", tmp_path / "night", "--json")
    )
    assert nightly["skipped"]["without_outcome"] == 1
    assert nightly["failures"] == EXPECTED.count(False)
    report = (tmp_path / "night" / "report.md").read_text()
    assert "skipped: 1 attempt (1 without an outcome)" in report, report


# ----------------------------------------------------------------------------------------------
# Stamps to the nanosecond
# ----------------------------------------------------------------------------------------------


def _rfc3339(ns: int) -> str:
    """Written out here: seconds by datetime, the nine digits by integer arithmetic."""
    seconds = dt.datetime.fromtimestamp(ns // 10**9, dt.UTC).strftime("%Y-%m-%dT%H:%M:%S")
    return f"{seconds}.{ns % 10**9:09d}Z"


def _goal_log_times() -> list[int]:
    return [F.goal_time(i) + NS_OFFSET for i, a in enumerate(ATTEMPTS) if a.outcome is not None]


def test_the_fixture_stamps_are_not_whole_microseconds() -> None:
    assert all(ns % 1000 for ns in _goal_log_times())


@pytest.mark.parametrize("ending", [".parquet", ".jsonl", ".csv", "-"])
def test_extract_keeps_nanoseconds_in_every_output(folder, tmp_path, ending) -> None:
    target = "-" if ending == "-" else str(tmp_path / f"x{ending}")
    result = run(tmp_path, "extract", folder / _name("mcap", "bool"), "-o", target)
    assert result.returncode == 0, result.stderr
    expected = _goal_log_times()
    if ending == ".parquet":
        stamps = pq.read_table(target).column("stamp").cast("int64").to_pylist()
        assert stamps == expected
        return
    if ending == ".csv":
        table = pacsv.read_csv(
            target, convert_options=pacsv.ConvertOptions(column_types={"stamp": "string"})
        )
        texts = table.column("stamp").to_pylist()
    else:
        text = result.stdout if ending == "-" else Path(target).read_text()
        texts = [json.loads(line)["stamp"] for line in text.splitlines()]
    assert texts == [_rfc3339(ns) for ns in expected]


@pytest.fixture(scope="module")
def model(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("model")
    path = folder / "model.json"
    result = run(folder, "learn", ROOT / "sample_logs/handle_grasps.parquet", "-o", path)
    assert result.returncode == 0, result.stderr
    return path


@pytest.mark.parametrize("ending", [".parquet", ".jsonl", ".csv", ".mcap", "-"])
def test_diagnose_keeps_nanoseconds_in_every_output(folder, model, tmp_path, ending) -> None:
    target = "-" if ending == "-" else str(tmp_path / f"d{ending}")
    result = run(tmp_path, "diagnose", folder / _name("db3", "status"), "-m", model, "-o", target)
    assert result.returncode == 0, result.stderr
    failed = [F.goal_time(i) + NS_OFFSET for i, a in enumerate(ATTEMPTS) if a.outcome is False]
    if ending == ".parquet":
        assert pq.read_table(target).column("stamp").cast("int64").to_pylist() == failed
    elif ending == ".mcap":
        with open(target, "rb") as stream:
            rows = [
                json.loads(message.data)
                for _, channel, message in make_reader(stream).iter_messages()
                if channel.topic == "/execmodel/diagnoses"
            ]
        stamps = [row["stamp"]["sec"] * 10**9 + row["stamp"]["nsec"] for row in rows]
        assert stamps == failed
    elif ending == ".csv":
        table = pacsv.read_csv(
            target, convert_options=pacsv.ConvertOptions(column_types={"stamp": "string"})
        )
        assert table.column("stamp").to_pylist() == [_rfc3339(ns) for ns in failed]
    else:
        text = result.stdout if ending == "-" else Path(target).read_text()
        assert [json.loads(line)["stamp"] for line in text.splitlines()] == [
            _rfc3339(ns) for ns in failed
        ]


@pytest.mark.slow
def test_the_readme_pipeline_on_a_recording_with_nanosecond_stamps(folder, model, tmp_path):
    """``execmodel diagnose … -o - | jq .explanation``, in a real shell pipeline."""
    recording = folder / _name("bag", "status")
    command = [*CLI, "diagnose", str(recording), "-m", str(model), "-o", "-"]
    jq = shutil.which("jq")
    reader = (
        [jq, "-r", ".explanation"]
        if jq
        else [
            sys.executable,
            "-c",
            "import json, sys\nfor line in sys.stdin: print(json.loads(line)['explanation'])",
        ]
    )
    producer = subprocess.Popen(
        command, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    consumer = subprocess.run(
        reader, stdin=producer.stdout, capture_output=True, text=True, timeout=120
    )
    producer.stdout.close()
    assert producer.wait(timeout=120) == 0, producer.stderr.read().decode()
    assert consumer.returncode == 0, consumer.stderr
    explanations = consumer.stdout.splitlines()
    assert len(explanations) == EXPECTED.count(False)
    assert all(explanations), explanations
