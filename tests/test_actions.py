"""The registry of relation libraries, and an action other than the handle grasp.

A toy two-parameter action ("poke": a fingertip along the box's x and z) is registered here
with its own relations, causes and words, and goes through core and formats alone: relations,
causes, evaluation, learning, diagnosis, explanations, the diagnoses table (its columns named
after its parameters) and the model file.
"""

from __future__ import annotations

import math
import pickle
from dataclasses import dataclass

import numpy as np
import pyarrow.parquet as pq
import pytest
from execmodel import core
from execmodel.core import actions
from execmodel.core.actions import (
    ACTIONS,
    DEFAULT_ACTION,
    UnknownAction,
    action_library,
    register,
    unregister,
)
from execmodel.core.batch import FailureBatch
from execmodel.core.diagnosis import SearchParams, diagnose_failures
from execmodel.core.evaluation import causes_of, evaluate_diagnoses
from execmodel.core.explain import amount_words, explain_correction
from execmodel.core.handle_grasp import (
    CAUSE_PHRASES,
    CAUSE_RELATIONS,
    HANDLE_GRASP,
    PAPER_PRECONDITIONS,
)
from execmodel.core.model import learn_model
from execmodel.core.preconditions import PreconditionSet
from execmodel.core.relations import (
    Bound,
    Cause,
    Parameter,
    Relation,
    RelationLibrary,
    half_sizes_of,
)
from execmodel.core.streams import FailureStreams

TOY = RelationLibrary(
    action="poke",
    parameters=(Parameter.position("x", 0), Parameter.position("z", 2)),
    relations=(
        Relation("short_x", 0, (Bound("<", "min"),), "short of the box"),
        Relation("past_x", 0, (Bound(">", "max"),), "past the box"),
        Relation(
            "low_z",
            1,
            (Bound("<", "min"),),
            "below the box",
            beyond="too low ({d} below the box)",
            close="too low ({d} above its bottom)",
        ),
        Relation(
            "high_z",
            1,
            (Bound(">", "max"),),
            "above the box",
            beyond="too high ({d} above the box)",
            close="too high ({d} below its top)",
        ),
        Relation(
            "level_z",
            1,
            (Bound(">", "centre", "tol", -1.0), Bound("<", "centre", "tol", +1.0)),
            "level with the box's middle",
        ),
    ),
    disjoint_groups=(("short_x", "past_x"), ("low_z", "high_z", "level_z")),
    default_thresholds={"tol": 0.01},
    causes=(
        Cause("overshot", ("past_x",), "pushed through the box"),
        Cause("too_low", ("low_z", "level_z"), "under the box"),
        Cause("too_high", ("high_z", "level_z"), "over the box"),
    ),
    paper_preconditions=(("past_x", False), ("level_z", True)),
)

# A box 4 cm deep, 6 cm wide and 4 cm high, centred at (0.5, 0.0, 0.3).
BOX = np.array([[0.48, -0.03, 0.28, 0.52, 0.03, 0.32]])


@pytest.fixture
def toy():
    register(TOY)
    yield TOY
    unregister(TOY.action)


def test_the_handle_grasp_is_registered_under_its_action() -> None:
    assert action_library("grasp_handle") is HANDLE_GRASP
    assert ACTIONS["grasp_handle"] is HANDLE_GRASP
    assert DEFAULT_ACTION == "grasp_handle"
    with pytest.raises(TypeError):
        ACTIONS["other"] = HANDLE_GRASP  # type: ignore[index]


def test_an_unknown_action_is_a_typed_error_naming_the_known_ones(toy) -> None:
    with pytest.raises(UnknownAction) as raised:
        action_library("open_door")
    error = raised.value
    assert isinstance(error, KeyError) and isinstance(error, ValueError)
    known = "grasp_fridge_handle, grasp_handle, grasp_object, poke, pull"
    assert str(error) == f"unknown action 'open_door' (known: {known})"
    assert error.args[0] == str(error) and error.action == "open_door"
    assert str(pickle.loads(pickle.dumps(error))) == str(error)
    with pytest.raises(UnknownAction):
        action_library(["not", "hashable"])  # type: ignore[arg-type]


def test_register_refuses_a_second_library_under_a_name(toy) -> None:
    assert register(TOY) is TOY  # the same library again: nothing happens
    other = RelationLibrary("poke", TOY.parameters[:1], TOY.relations[:2], ())
    with pytest.raises(ValueError, match="already has a library"):
        register(other)
    assert action_library("poke") is TOY
    register(other, replace=True)
    assert action_library("poke") is other
    register(TOY, replace=True)
    with pytest.raises(TypeError):
        register("poke")  # type: ignore[arg-type]


def test_unregister_removes_the_library() -> None:
    register(TOY)
    assert unregister("poke") is TOY
    assert "poke" not in ACTIONS
    with pytest.raises(UnknownAction):
        unregister("poke")


def test_the_handle_grasp_carries_its_causes_phrases_and_preconditions() -> None:
    assert HANDLE_GRASP.parameter_names == ("x", "y", "z")
    assert [(p.kind, p.unit, p.axis) for p in HANDLE_GRASP.parameters] == [
        ("position", "m", 0),
        ("position", "m", 1),
        ("position", "m", 2),
    ]
    assert HANDLE_GRASP.cause_relations == CAUSE_RELATIONS
    assert HANDLE_GRASP.cause_phrases == CAUSE_PHRASES
    assert dict(HANDLE_GRASP.paper_preconditions) == PAPER_PRECONDITIONS
    assert HANDLE_GRASP.cause_names == (
        "too_far",
        "collision",
        "too_left",
        "too_right",
        "too_high",
        "too_low",
    )
    assert HANDLE_GRASP.causes_of(["below", "centered_along_z", "behind_y"]) == [
        "too_left",
        "too_low",
    ]
    assert HANDLE_GRASP.causes_of(["centered_along_z"]) == []  # a companion names no cause
    assert causes_of(["far_in_front_of_x"]) == ["too_far"]  # the default action's


def test_a_registered_toy_library_is_evaluated_and_names_its_causes(toy) -> None:
    library = action_library("poke")
    assert library.parameter_names == ("x", "z") and library.axes == (0, 2)
    points = np.array([[0.45, 0.0, 0.30], [0.55, 0.1, 0.35], [0.50, 0.0, 0.25]])
    params = library.box_relative(points, np.repeat(BOX, 3, axis=0))
    np.testing.assert_allclose(params, [[-0.05, 0.0], [0.05, 0.05], [0.0, -0.05]], atol=1e-12)
    half = library.box_half_sizes(BOX)
    np.testing.assert_allclose(half, [[0.02, 0.02]])
    values = library.evaluate(params, half, library.thresholds())
    true = [{library.names[j] for j in np.flatnonzero(row)} for row in values]
    assert true == [{"short_x", "level_z"}, {"past_x", "high_z"}, {"low_z"}]
    assert [library.causes_of(names) for names in true] == [
        [],
        ["overshot", "too_high"],
        ["too_low"],
    ]
    assert causes_of(["high_z", "level_z"], library) == ["too_high"]
    assert library.cause_phrases["too_high"] == "over the box"
    np.testing.assert_allclose(
        library.box_absolute(params, np.repeat(BOX, 3, axis=0)), points[:, [0, 2]]
    )


def test_evaluation_counts_by_the_toy_library_causes(toy) -> None:
    truth = {"a": ["low_z", "level_z"], "b": ["past_x"]}
    found = {"a": ["low_z"], "b": ["past_x", "short_x"]}
    result = evaluate_diagnoses(truth, found, toy)
    assert set(result.by_category) == {"overshot", "too_low", "too_high"}
    assert result.by_category["too_low"].ground_truth == 2
    assert result.by_category["too_low"].correct == 1
    assert result.by_category["overshot"].correct == 1
    assert (result.correct, result.false_positives, result.ground_truth) == (2, 1, 3)


@dataclass(frozen=True)
class _Failures:
    """What the diagnoses table reads of the failures (``Experiences``' fields)."""

    episode_id: np.ndarray
    stamp: np.ndarray
    gripper: np.ndarray
    boxes: np.ndarray

    def __len__(self) -> int:
        return len(self.episode_id)


def _toy_model(toy):
    rng = np.random.default_rng(3)
    n = 60
    params = np.column_stack([rng.uniform(-0.06, 0.04, n), rng.uniform(-0.03, 0.03, n)])
    half = np.tile(toy.box_half_sizes(BOX), (n, 1))
    success = (params[:, 0] < 0.02) & (np.abs(params[:, 1]) < 0.01)
    return learn_model(toy, params, half, success, [""] * n)


def test_a_toy_model_is_diagnosed_and_its_table_is_named_after_its_parameters(
    toy, tmp_path
) -> None:
    from execmodel.formats.diagnoses import (
        DiagnosisRows,
        diagnoses_table,
        diagnosis_rows,
        read_diagnoses,
    )
    from execmodel.formats.model_file import ModelFile, read_model, write_model

    model = _toy_model(toy)
    assert model.action == "poke" and model.library is toy
    sha = write_model(tmp_path / "poke.json", model, {"command": "test"})
    model_file = read_model(tmp_path / "poke.json")
    assert model_file.sha256 == sha and model_file.model.library is toy
    assert model_file == ModelFile(model_file.model, model_file.provenance, sha)

    # Two failures: 3 cm past the box's far face, and 1.5 cm over its middle (inside it).
    boxes = np.repeat(BOX, 2, axis=0)
    gripper = np.array([[0.55, 0.0, 0.30], [0.50, 0.01, 0.315]])
    failures = _Failures(
        np.array(["poke-0", "poke-1"], dtype=object),
        np.array(["2026-01-01T00:00:00", "2026-01-01T00:00:01"], dtype="datetime64[ns]"),
        gripper,
        boxes,
    )
    required, expected = model.precondition_masks(["", ""])
    params = toy.box_relative(gripper, boxes)
    batch = FailureBatch(
        toy, params, toy.box_half_sizes(boxes), model.thresholds, required, expected
    )
    search = SearchParams(sigma=model.sigma_anchor, runs=20)
    diagnoses = diagnose_failures(batch, search, FailureStreams.numbered(0, 2))
    rows = diagnosis_rows(failures, diagnoses, expected, model_file, search, seed=0)
    assert isinstance(rows, DiagnosisRows) and len(rows) == 2
    assert "past_x" in rows.relations[0]
    assert rows.falsifying.shape == (2, 2)
    assert rows.sigma == tuple(model.sigma_anchor)
    assert rows.explanation[0].startswith("The gripper was past the box")

    table = rows.table()
    assert [n for n in table.column_names if n.startswith(("falsifying_", "sigma_"))] == [
        "falsifying_x",
        "falsifying_z",
        "sigma_x",
        "sigma_z",
    ]
    assert table.column("sigma_z").to_pylist() == [model.sigma_anchor[1]] * 2
    # The old dict form: the same columns by name, and the same table.
    assert rows["falsifying_z"] == rows.falsifying[:, 1].tolist()
    assert list(rows.columns()) == table.column_names
    assert diagnoses_table(rows).equals(table)
    assert diagnoses_table(rows.columns(), toy).equals(table)
    with pytest.raises(KeyError):
        rows["falsifying_y"]

    pq.write_table(table, tmp_path / "poke.parquet")
    back = read_diagnoses(tmp_path / "poke.parquet", toy)
    np.testing.assert_array_equal(back.falsifying, rows.falsifying)
    assert back.relations == rows.relations


def test_a_model_file_of_an_unregistered_action_is_refused(tmp_path) -> None:
    import json

    from execmodel.formats.errors import InputError
    from execmodel.formats.model_file import read_model, write_model

    register(TOY)
    try:
        write_model(tmp_path / "poke.json", _toy_model(TOY), {})
    finally:
        unregister("poke")
    # A model of a library that is not built in carries it; without it, the action is unknown.
    document = json.loads((tmp_path / "poke.json").read_text())
    assert "library" in document
    del document["library"]
    (tmp_path / "bare.json").write_text(json.dumps(document))
    with pytest.raises(InputError, match="unknown action 'poke'"):
        read_model(tmp_path / "bare.json")


def test_the_handle_grasp_diagnoses_schema_is_unchanged() -> None:
    from execmodel.formats.diagnoses import FALSIFYING_COLUMNS, SCHEMA, diagnoses_schema

    assert FALSIFYING_COLUMNS == ("falsifying_x", "falsifying_y", "falsifying_z")
    assert SCHEMA.equals(diagnoses_schema(HANDLE_GRASP.parameter_names), check_metadata=True)
    assert SCHEMA.names == [
        "episode_id",
        "stamp",
        "relations",
        "support",
        "falsifying_x",
        "falsifying_y",
        "falsifying_z",
        "expansions",
        "exhausted_runs",
        "already_violated",
        "explanation",
        "model_id",
        "runs",
        "alpha",
        "samples",
        "sigma_x",
        "sigma_y",
        "sigma_z",
        "expansion",
        "max_expansions",
        "seed",
    ]


def test_cause_colours_follow_the_library_order() -> None:
    from execmodel.formats.plots import cause_colours

    assert cause_colours(HANDLE_GRASP.cause_names) == {
        "too_far": "tab:blue",
        "collision": "tab:red",
        "too_left": "tab:orange",
        "too_right": "tab:purple",
        "too_high": "tab:green",
        "too_low": "tab:brown",
        "": "tab:gray",
    }
    many = [f"c{k}" for k in range(12)]
    assert cause_colours(many)["c11"] == "black"


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: Parameter("yaw", "angle", "rad", 2), "positive period"),
        (lambda: Parameter("yaw", "angle", "m", 2, math.pi), "a angle is in 'rad'"),
        (lambda: Parameter("t", "scalar", "s", 0), "a scalar has no axis"),
        (lambda: Parameter("x", "position", "m", 3), "needs an axis"),
        (lambda: Parameter("x", "position", "m", 0, 1.0), "only an angle has a period"),
        (lambda: Parameter("x", "weight", "kg", 0), "unknown kind"),  # type: ignore[arg-type]
    ],
)
def test_parameters_state_a_kind_and_its_unit(make, message) -> None:
    with pytest.raises(ValueError, match=message):
        make()


def test_angles_and_scalars_can_be_declared() -> None:
    yaw, duration = Parameter.angle("yaw"), Parameter.scalar("duration")
    assert (yaw.kind, yaw.unit, yaw.axis, yaw.period) == ("angle", "rad", 2, 2 * math.pi)
    assert (duration.kind, duration.unit, duration.axis) == ("scalar", "s", None)
    declared = RelationLibrary("pull", (Parameter.position("x", 0), duration), (), ())
    assert declared.parameter_names == ("x", "duration")


@pytest.mark.parametrize(
    "bad",
    [
        {"causes": (Cause("c", ("nope",), "words"),)},
        {"causes": (Cause("c", (), "words"),)},
        {"causes": (Cause("c", ("past_x",), "a"), Cause("c", ("short_x",), "b"))},
        {"paper_preconditions": (("nope", True),)},
        {"parameters": (Parameter.position("x", 0), Parameter.position("x", 2))},
    ],
)
def test_a_library_checks_its_causes_preconditions_and_parameters(bad) -> None:
    from dataclasses import replace

    with pytest.raises(ValueError):
        replace(TOY, **bad)


def test_explanations_give_amounts_in_the_parameter_unit() -> None:
    assert amount_words(-0.012, "m") == "12 mm"
    assert amount_words(math.radians(3.5), "rad") == "3.5°"
    assert amount_words(math.radians(30), "rad") == "30°"
    assert amount_words(0.25, "s") == "0.25 s" and amount_words(1.5, "s") == "1.5 s"
    with pytest.raises(ValueError):
        amount_words(1.0, "kg")
    assert explain_correction(np.array([0.01, -0.006]), 0.5, TOY) == (
        "moved 10 mm forward and 6.0 mm down; predicted success 0.50"
    )


def test_every_public_name_of_core_resolves() -> None:
    for name in core.__all__:
        assert getattr(core, name) is not None, name
    assert core.action_library is actions.action_library
    assert len(set(core.__all__)) == len(core.__all__)


def test_half_sizes_of_a_library_are_the_box_half_sizes_on_its_axes() -> None:
    boxes = np.array([[0.0, 0.0, 0.0, 0.2, 0.4, 0.6]])
    np.testing.assert_array_equal(HANDLE_GRASP.box_half_sizes(boxes), half_sizes_of(boxes))
    np.testing.assert_array_equal(TOY.box_half_sizes(boxes), [[0.1, 0.3]])
    required, expected = PreconditionSet(dict(TOY.paper_preconditions)).masks(TOY)
    assert required.tolist() == [False, True, False, False, True]
    assert expected.tolist() == [False, False, False, False, True]
