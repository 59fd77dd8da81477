"""Topic profiles: which topics of a robot recording hold the grasp experiences, and how."""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from pathlib import Path

from .errors import InputError
from .files import read_toml


@dataclass(frozen=True)
class TopicProfile:
    """Topic names, the frame experiences are expressed in, and the outcome strings.

    The default is the ``hsr-handle-grasp`` profile. Goals and detections in another frame are
    transformed into ``frame`` through the transforms on ``tf_topics`` (topics whose name ends
    in ``tf_static`` hold static transforms); a stamp may lie up to ``tf_tolerance`` seconds
    outside a transform's samples.
    """

    name: str = "hsr-handle-grasp"
    detections_topic: str = "/handle_detector/detections"
    goal_topic: str = "/grasp_handle/goal_pose"
    outcome_topic: str = "/grasp_handle/outcome"
    annotation_topic: str = "/annotations/failure_relations"
    frame: str = "base_link"
    success_string: str = "success"
    failure_string: str = "failure"
    action: str = "grasp_handle"
    object_type: str = "DrawerHandle"
    tf_topics: tuple[str, ...] = ("/tf", "/tf_static")
    tf_tolerance: float = 0.1


HSR_HANDLE_GRASP = TopicProfile()


def read_profile(path: str | Path) -> TopicProfile:
    """A user profile from TOML: the default profile's fields, at top level or under [profile].

    The file must be a regular file of at most 64 MiB (``files.READ_WHOLE_LIMIT``).
    """
    path = Path(path)
    document = read_toml(path, "the profile")
    values = document.get("profile", document)
    if not isinstance(values, dict):
        raise InputError(path, "[profile] must be a table of keys")
    known = {f.name for f in fields(TopicProfile)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise InputError(path, f"unknown profile keys {unknown}; known: {sorted(known)}")
    checked = {"name": path.stem}
    for key, value in values.items():
        checked[key] = _checked(path, key, value)
    return replace(HSR_HANDLE_GRASP, **checked)


#: The longest tolerance that makes sense for a transform lookup, seconds.
MAX_TF_TOLERANCE = 3600.0


def _checked(path: Path, key: str, value: object) -> object:
    """A profile value of the right type, or InputError naming the key."""
    if key == "tf_topics":
        if not isinstance(value, list) or not all(isinstance(t, str) and t for t in value):
            raise InputError(path, "profile key 'tf_topics' must be a list of topic names")
        return tuple(value)
    if key == "tf_tolerance":
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise InputError(path, "profile key 'tf_tolerance' must be a number of seconds")
        if not 0 <= value <= MAX_TF_TOLERANCE:
            raise InputError(
                path, f"profile key 'tf_tolerance' must be between 0 and {MAX_TF_TOLERANCE:g} s"
            )
        return float(value)
    if not isinstance(value, str) or not value:
        raise InputError(path, f"profile key {key!r} must be a non-empty string")
    return value
