"""The files the commands read, in-process: only regular files are opened, within size limits,
and an error line stays one line; the markers that tell our own outputs apart
(``output_kind``); salvage of an MCAP recording with a corrupt zstd chunk.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from execmodel.formats.diagnoses import SCHEMA as DIAGNOSES_SCHEMA
from execmodel.formats.diagnoses import diagnoses_table, read_diagnoses
from execmodel.formats.errors import InputError
from execmodel.formats.experiences import (
    experiences_to_table,
    read_parquet_experiences,
    synthetic_experiences,
    write_parquet,
)
from execmodel.formats.files import (
    READ_WHOLE_LIMIT,
    check_regular_file,
    open_regular,
    read_regular_bytes,
)
from execmodel.formats.logs import read_logs
from execmodel.formats.mcap_results import (
    read_diagnoses_mcap,
    read_experiences_mcap,
    write_diagnoses_mcap,
    write_experiences_mcap,
)
from execmodel.formats.output_markers import output_kind
from fixtures import bad_inputs as B
from mcap.writer import CompressionType
from reliability_helpers import diagnosis_columns, small_experiences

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


def test_our_outputs_say_what_they_are(tmp_path: Path) -> None:
    experiences = small_experiences()
    failures = experiences.take(experiences.failed)
    table = experiences_to_table(experiences)
    write_parquet(table, tmp_path / "plain.parquet")
    write_parquet(table, tmp_path / "simulated.parquet", kind="simulated")
    write_parquet(experiences_to_table(experiences, kind="experiences"), tmp_path / "e.parquet")
    synthetic = synthetic_experiences(failures, failures.gripper, np.ones(2, dtype=bool))
    write_parquet(experiences_to_table(synthetic), tmp_path / "syn.parquet", kind="synthetic")
    diagnoses = diagnoses_table(diagnosis_columns(failures, "0" * 16))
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
