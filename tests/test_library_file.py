"""Relation libraries as TOML files and inside model files (``formats.library_file``): every
built-in library round trips, a team's own library is read, registered and carried by its
model, and bad files are one-line errors naming the file and the key."""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib

import numpy as np
import pytest
from execmodel.core.actions import ACTIONS, register, unregister
from execmodel.core.relations import Bound, ModeRule, Parameter, Relation, RelationLibrary
from execmodel.formats.errors import InputError
from execmodel.formats.library_file import (
    is_built_in,
    library_to_document,
    read_library_toml,
    write_library_toml,
)

#: A team's own action, written by hand: pressing a button on a panel.
PRESS_BUTTON = """\
action = "press_button"
disjoint_groups = [["short_of_x", "pressed_x"], ["left_of_y", "right_of_y", "on_y"]]

[default_thresholds]
depth = 0.01

[paper_preconditions]
pressed_x = true
on_y = true

[[parameters]]
name = "x"
kind = "position"
unit = "m"
axis = 0

[[parameters]]
name = "y"
axis = 1

[[parameters]]
name = "z"
axis = 2

[[relations]]
name = "short_of_x"
parameter = "x"
bounds = [{ op = "<", anchor = "min" }]
phrase = "short of the button"

[[relations]]
name = "pressed_x"
parameter = "x"
bounds = [
    { op = ">=", anchor = "min" },
    { op = "<", anchor = "min", threshold = "depth" },
]
phrase = "pressing the button"

[[relations]]
name = "left_of_y"
parameter = "y"
bounds = [{ op = ">", anchor = "max" }]
phrase = "left of the button"
beyond = "left of the button ({d} past its edge)"

[[relations]]
name = "right_of_y"
parameter = "y"
bounds = [{ op = "<", anchor = "min" }]
phrase = "right of the button"

[[relations]]
name = "on_y"
parameter = "y"
bounds = [{ op = ">=", anchor = "min" }, { op = "<=", anchor = "max" }]
phrase = "on the button along y"

[[relations]]
name = "high_z"
parameter = "z"
bounds = [{ op = ">", anchor = "max" }]
phrase = "above the button"

[[causes]]
name = "missed_left"
relations = ["left_of_y"]
phrase = "left of the button"

[[causes]]
name = "not_pressed"
relations = ["short_of_x"]
phrase = "short of the button"
"""


@pytest.mark.parametrize("action", sorted(ACTIONS))
def test_every_built_in_library_round_trips_through_toml(action, tmp_path) -> None:
    library = ACTIONS[action]
    text = write_library_toml(library)
    tomllib.loads(text)  # valid TOML
    path = tmp_path / f"{action}.toml"
    path.write_text(text, encoding="utf-8")
    back = read_library_toml(path)
    assert back == library
    assert write_library_toml(back) == text
    assert is_built_in(library) and is_built_in(back)


def test_the_walk_carries_every_field_of_the_dataclasses() -> None:
    """A field set to something other than its default appears in the document by its name
    (so a field the core adds is carried); relations name their parameter."""
    library = RelationLibrary(
        action="everything",
        parameters=(
            Parameter.position("x", 0),
            Parameter.angle("yaw", 2, math.pi, ("tool_yaw", "part_yaw"), 0.05),
            Parameter.scalar("hold", "s", "hold_time", 0.2),
        ),
        relations=(
            Relation("past_x", 0, (Bound(">", "max", "gap", -1.0),), "past", "beyond {d}", "near"),
            Relation("square", 1, (Bound("<", "zero", "tol"),), "square"),
            Relation("brief", 2, (Bound("<=", "zero", "long"),), "brief"),
        ),
        disjoint_groups=(("past_x",),),
        default_thresholds={"gap": 0.01, "tol": 0.2, "long": 1.0},
        causes=(),
        paper_preconditions=(("square", True),),
        mode_rule=ModeRule("hold", 0.5, "quick", "slow"),
    )
    document = library_to_document(library)
    for cls, value in (
        (RelationLibrary, document),
        (Parameter, document["parameters"][1]),
        (Relation, document["relations"][0]),
        (Bound, document["relations"][0]["bounds"][0]),
        (ModeRule, document["mode_rule"]),
    ):
        assert set(value) == {f.name for f in dataclasses.fields(cls)} - {"causes"}
    assert document["relations"][2]["parameter"] == "hold"
    assert document["parameters"][1]["source"] == ["tool_yaw", "part_yaw"]
    text = write_library_toml(library)
    back = tomllib.loads(text)
    assert back == json.loads(json.dumps(document))
    from execmodel.formats.library_file import library_from_document

    assert library_from_document(back) == library
    assert not is_built_in(library)


def test_a_teams_own_library_is_read_registered_and_learned(tmp_path) -> None:
    from execmodel.core.model import learn_model

    path = tmp_path / "press_button.toml"
    path.write_text(PRESS_BUTTON)
    library = read_library_toml(path)
    assert library.action == "press_button" and library.parameter_names == ("x", "y", "z")
    assert library.relations[1].bounds[1] == Bound("<", "min", "depth")
    assert dict(library.paper_preconditions) == {"pressed_x": True, "on_y": True}
    assert library.cause_names == ("missed_left", "not_pressed")
    register(library)
    try:
        assert ACTIONS["press_button"] is library
        rng = np.random.default_rng(0)
        params = rng.uniform(-0.03, 0.03, size=(40, 3))
        half = np.full((40, 3), 0.01)
        success = (params[:, 0] >= -0.01) & (np.abs(params[:, 1]) <= 0.01)
        model = learn_model(library, params, half, success, [""] * 40)
        assert model.action == "press_button" and model.library is library
    finally:
        unregister("press_button")


def _model_of(library):
    from execmodel.core.model import learn_model

    rng = np.random.default_rng(1)
    params = rng.uniform(-0.03, 0.03, size=(30, library.n_parameters))
    success = params[:, 0] > -0.01
    return learn_model(library, params, np.full(params.shape, 0.01), success, [""] * 30)


def test_a_model_file_carries_a_teams_library_and_reads_back_without_it(tmp_path) -> None:
    from execmodel.formats.model_file import read_model, write_model

    path = tmp_path / "press_button.toml"
    path.write_text(PRESS_BUTTON)
    library = register(read_library_toml(path))
    try:
        model = _model_of(library)
        write_model(tmp_path / "m.json", model, {"command": "test"})
    finally:
        unregister("press_button")
    document = json.loads((tmp_path / "m.json").read_text())
    assert document["library"] == library_to_document(library)
    assert list(document)[:5] == ["format", "version", "action", "parameter_names", "library"]
    try:
        read = read_model(tmp_path / "m.json")  # not registered: rebuilt from the file
        assert read.model.library == library and ACTIONS["press_button"] == library
        np.testing.assert_array_equal(
            read.model.success_model.predict(np.zeros((2, 3))),
            model.success_model.predict(np.zeros((2, 3))),
        )
        again = read_model(tmp_path / "m.json")  # registered: the same library
        assert again.model.library is ACTIONS["press_button"]
    finally:
        unregister("press_button")
    # Another library under that name is refused.
    other = dataclasses.replace(library, default_thresholds={"depth": 0.02})
    register(other)
    try:
        with pytest.raises(InputError, match="model key 'library': differs from the library"):
            read_model(tmp_path / "m.json")
    finally:
        unregister("press_button")
    # Without the library, an unknown action is the error it always was.
    del document["library"]
    (tmp_path / "bare.json").write_text(json.dumps(document))
    with pytest.raises(InputError, match="model key 'action': unknown action 'press_button'"):
        read_model(tmp_path / "bare.json")
    # A bad embedded library names the model key.
    document["library"] = {**library_to_document(library), "colour": "red"}
    (tmp_path / "bad.json").write_text(json.dumps(document))
    with pytest.raises(InputError, match=r"model key 'library\.colour': unknown key"):
        read_model(tmp_path / "bad.json")
    assert "press_button" not in ACTIONS


def test_a_built_in_model_file_holds_no_library(tmp_path) -> None:
    """The handle grasp's model files keep their bytes: no ``library`` key."""
    from execmodel.formats.model_file import model_to_document

    for action in ("grasp_handle", "grasp_object", "pull", "grasp_fridge_handle"):
        model = _model_of(ACTIONS[action])
        assert "library" not in model_to_document(model, {})


def test_a_model_of_angles_reads_back_with_the_scales_of_its_f(tmp_path) -> None:
    from execmodel.formats.model_file import read_model, write_model

    library = ACTIONS["grasp_object"]
    rng = np.random.default_rng(2)
    params = np.column_stack([rng.uniform(-0.05, 0.05, (40, 3)), rng.uniform(-1.5, 1.5, 40)])
    half = np.column_stack([np.full((40, 3), 0.02), np.zeros(40)])
    from execmodel.core.model import learn_model

    model = learn_model(library, params, half, np.abs(params[:, 3]) < 0.4, [""] * 40)
    assert model.success_model.scales is not None
    write_model(tmp_path / "o.json", model, {})
    read = read_model(tmp_path / "o.json").model
    assert read.success_model.scales == model.success_model.scales
    query = params[:5]
    np.testing.assert_array_equal(
        read.success_model.predict(query), model.success_model.predict(query)
    )


def _edited(text: str, old: str, new: str) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


BAD = {
    "unknown top-level key": (
        lambda t: "colour = 1\n" + t,
        r"colour: unknown key \(known: action, parameters",
    ),
    "unknown key in a relation": (
        lambda t: _edited(t, 'phrase = "short of the button"', 'phrase = "s"\ncolor = "red"'),
        r"relations\[0\]\.color: unknown key",
    ),
    "unknown kind": (
        lambda t: _edited(t, 'kind = "position"', 'kind = "distance"'),
        r"parameters\[0\]\.kind: unknown kind 'distance'",
    ),
    "unknown anchor": (
        lambda t: _edited(t, '{ op = "<", anchor = "min" }]', '{ op = "<", anchor = "bottom" }]'),
        r"relations\[0\]\.bounds\[0\]\.anchor: unknown anchor 'bottom'",
    ),
    "unknown op": (
        lambda t: _edited(t, '{ op = "<", anchor = "min" }]', '{ op = "==", anchor = "min" }]'),
        r"relations\[0\]\.bounds\[0\]\.op: unknown op '=='",
    ),
    "an anchor of another kind": (
        lambda t: _edited(t, '{ op = "<", anchor = "min" }]', '{ op = "<", anchor = "right" }]'),
        r"relations\[0\]\.bounds\[0\]\.anchor: anchor 'right' does not fit the position 'x'",
    ),
    "a relation on an undeclared parameter": (
        lambda t: _edited(t, 'parameter = "z"', 'parameter = "w"'),
        r"relations\[5\]\.parameter: 'w' is not a parameter the library declares "
        r"\(declared: x, y, z\)",
    ),
    "a parameter by index": (
        lambda t: _edited(t, 'parameter = "z"', "parameter = 2"),
        r"relations\[5\]\.parameter: expected a parameter's name",
    ),
    "duplicate parameters": (
        lambda t: _edited(t, 'name = "z"', 'name = "y"'),
        r"parameters\[2\]\.name: duplicate name 'y'",
    ),
    "duplicate relations": (
        lambda t: _edited(t, 'name = "high_z"', 'name = "on_y"'),
        r"relations\[5\]\.name: duplicate name 'on_y'",
    ),
    "duplicate causes": (
        lambda t: _edited(t, 'name = "not_pressed"', 'name = "missed_left"'),
        r"causes\[1\]\.name: duplicate name 'missed_left'",
    ),
    "a group of an unknown relation": (
        lambda t: _edited(t, '["short_of_x", "pressed_x"]', '["short_of_x", "pressed"]'),
        r"disjoint_groups\[0\]: unknown relation 'pressed'",
    ),
    "a negative threshold": (
        lambda t: _edited(t, "depth = 0.01", "depth = -0.01"),
        r"default_thresholds\.depth: expected a positive finite number",
    ),
    "an infinite threshold": (
        lambda t: _edited(t, "depth = 0.01", "depth = inf"),
        r"default_thresholds\.depth: expected a positive finite number",
    ),
    "a threshold as an expression": (
        lambda t: _edited(t, "depth = 0.01", 'depth = "0.005 * 2"'),
        r"default_thresholds\.depth: expected a number, found '0.005 \* 2'",
    ),
    "a zero period": (
        lambda t: _edited(
            t,
            'name = "z"\naxis = 2',
            'name = "z"\nkind = "angle"\nunit = "rad"\naxis = 2\nperiod = 0.0',
        ),
        r"parameters\[2\]\.period: expected a positive finite number",
    ),
    "a bound on an unknown threshold": (
        lambda t: _edited(t, 'threshold = "depth"', 'threshold = "width"'),
        r"relations\[1\]\.bounds\[1\]\.threshold: unknown threshold 'width' \(declared: depth\)",
    ),
    "a cause naming no relation": (
        lambda t: _edited(t, 'relations = ["left_of_y"]', "relations = []"),
        r"causes\[0\]\.relations: names no relation",
    ),
    "a cause naming an unknown relation": (
        lambda t: _edited(t, 'relations = ["left_of_y"]', 'relations = ["left_y"]'),
        r"causes\[0\]\.relations: unknown relation 'left_y'",
    ),
    "a precondition of an unknown relation": (
        lambda t: _edited(t, "pressed_x = true", "pressed = true"),
        r"paper_preconditions\.pressed: unknown relation",
    ),
    "a missing phrase": (
        lambda t: _edited(t, 'phrase = "above the button"\n', ""),
        r"relations\[5\]\.phrase: missing",
    ),
    "an axis as a float": (
        lambda t: _edited(t, "axis = 0", "axis = 0.0"),
        r"parameters\[0\]\.axis: expected an integer",
    ),
    "an empty action": (
        lambda t: _edited(t, 'action = "press_button"', 'action = ""'),
        r"action: expected a name",
    ),
    "what the core refuses (a group across parameters)": (
        lambda t: _edited(t, '["short_of_x", "pressed_x"]', '["short_of_x", "on_y"]'),
        r"disjoint group \('short_of_x', 'on_y'\) spans several parameters",
    ),
    "what the core refuses (a position with a source)": (
        lambda t: _edited(t, "axis = 0", 'axis = 0\nsource = ["a"]'),
        r"parameters\[0\]: parameter 'x': a position comes from the box",
    ),
    "not TOML": (lambda t: t + "\n[[[", r"cannot read the relation library"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_a_bad_library_is_an_error_naming_the_file_and_the_key(case, tmp_path) -> None:
    edit, message = BAD[case]
    path = tmp_path / "press_button.toml"
    path.write_text(edit(PRESS_BUTTON))
    with pytest.raises(InputError, match=message) as caught:
        read_library_toml(path)
    assert str(caught.value).startswith(f"{path}: ") and "\n" not in str(caught.value)
    assert "press_button" not in ACTIONS


def test_a_library_whose_relations_contradict_their_declared_parameter_names_the_file(
    tmp_path,
) -> None:
    """The relation -> parameter map is checked on reading (``check_parameter_map``)."""
    text = PRESS_BUTTON + (
        '\n[[relations]]\nname = "never"\nparameter = "z"\n'
        'bounds = [{ op = "<", anchor = "min" }, { op = ">", anchor = "max" }]\n'
        'phrase = "nowhere"\n'
    )
    path = tmp_path / "press_button.toml"
    path.write_text(text)
    with pytest.raises(InputError, match="never: declared on 'z' but changes with no parameter"):
        read_library_toml(path)


def test_the_cli_exits_2_on_a_bad_library(tmp_path) -> None:
    """InputError is what main() turns into exit 2 with one line; the CLI option that reads a
    library is the lead's: here the error type and its line."""
    path = tmp_path / "lib.toml"
    path.write_text('action = "x"\nparameters = 3\nrelations = []\ndisjoint_groups = []\n')
    with pytest.raises(InputError, match=r"parameters: expected an array") as caught:
        read_library_toml(path)
    assert caught.value.path == str(path)
