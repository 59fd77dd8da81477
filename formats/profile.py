"""Topic profiles: which topics of a robot recording hold an action's experiences, and how.

One built-in profile per action (:data:`PROFILES`): ``hsr-handle-grasp`` (the default),
``hsr-object-grasp``, ``hsr-pull`` and ``hsr-fridge-handle-grasp``; a recording is read with
the one whose goal topic it holds (:func:`profile_for_topics`) unless a profile is given.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from pathlib import Path
from types import MappingProxyType

from .errors import InputError
from .files import read_toml


@dataclass(frozen=True)
class TopicProfile:
    """Topic names, the frame experiences are expressed in, and the outcome strings.

    The default is the ``hsr-handle-grasp`` profile. Goals and detections in another frame are
    transformed into ``frame`` through the transforms on ``tf_topics`` (topics whose name ends
    in ``tf_static`` hold static transforms); a stamp may lie up to ``tf_tolerance`` seconds
    outside a transform's samples.

    ``action`` names the relation library the attempts are for; its parameters say which raw
    columns an attempt carries beyond the gripper and the box
    (``formats.experiences.layout_of``): an angle's two come from the orientations of the goal
    pose (the gripper's) and of the chosen detected box (the object's), as rotations about the
    parameter's axis in ``frame``; a scalar's one from the ``std_msgs/Float64`` topic that
    ``quantity_topics`` names for its column (column -> topic).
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
    quantity_topics: tuple[tuple[str, str], ...] = ()

    @property
    def quantity_topic(self) -> dict[str, str]:
        """Raw column -> the topic its values are on (``quantity_topics`` as a dict)."""
        return dict(self.quantity_topics)


HSR_HANDLE_GRASP = TopicProfile()

#: An object grasp: boxes and their yaw from the object detector, the goal's yaw as the
#: gripper's.
HSR_OBJECT_GRASP = TopicProfile(
    name="hsr-object-grasp",
    detections_topic="/object_detector/detections",
    goal_topic="/grasp_object/goal_pose",
    outcome_topic="/grasp_object/outcome",
    action="grasp_object",
    object_type="Box",
)

#: A pull: the goal where the fingers close on the handle, the distance and the duration.
HSR_PULL = TopicProfile(
    name="hsr-pull",
    goal_topic="/pull/goal_pose",
    outcome_topic="/pull/outcome",
    action="pull",
    quantity_topics=(("distance", "/pull/distance"), ("duration", "/pull/duration")),
)

#: The handle grasp on a fridge door's handle.
HSR_FRIDGE_HANDLE_GRASP = TopicProfile(
    name="hsr-fridge-handle-grasp",
    goal_topic="/grasp_fridge_handle/goal_pose",
    outcome_topic="/grasp_fridge_handle/outcome",
    action="grasp_fridge_handle",
    object_type="FridgeHandle",
)

#: The built-in profiles by name.
PROFILES: Mapping[str, TopicProfile] = MappingProxyType(
    {p.name: p for p in (HSR_HANDLE_GRASP, HSR_OBJECT_GRASP, HSR_PULL, HSR_FRIDGE_HANDLE_GRASP)}
)


def profile_for_topics(topic_types: Mapping[str, str]) -> TopicProfile | None:
    """The built-in profile whose goal topic the recording holds (``topic_types``: topic ->
    message type, as ``Recording.topic_types()`` gives them), in the order of
    :data:`PROFILES`; None when it holds none of them."""
    for profile in PROFILES.values():
        if profile.goal_topic in topic_types:
            return profile
    return None


def profile_of_action(action: str) -> TopicProfile:
    """The built-in profile of ``action`` (the first one), or the default profile."""
    for profile in PROFILES.values():
        if profile.action == action:
            return profile
    return HSR_HANDLE_GRASP


def chosen_profile(path: Path | None, action: str | None = None) -> TopicProfile:
    """``--profile``: the user's TOML profile, or the built-in profile of ``action`` (None:
    hsr-handle-grasp)."""
    if path is not None:
        return read_profile(path)
    return HSR_HANDLE_GRASP if action is None else profile_of_action(action)


def recording_profile(path: Path | None, action: str | None) -> TopicProfile | None:
    """The profile recordings are read with: the user's, the built-in one of ``--action``, or
    None: each recording's own built-in profile, by the goal topic it holds."""
    return None if path is None and action is None else chosen_profile(path, action)


def read_profile(path: str | Path) -> TopicProfile:
    """A user profile from TOML: the profile's fields, at top level or under [profile].

    Keys left out are those of the built-in profile of the file's ``action``
    (:func:`profile_of_action`; the default profile's when it names none or another action).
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
    base = profile_of_action(checked["action"]) if "action" in checked else HSR_HANDLE_GRASP
    return replace(base, **checked)


#: The longest tolerance that makes sense for a transform lookup, seconds.
MAX_TF_TOLERANCE = 3600.0


def _checked(path: Path, key: str, value: object) -> object:
    """A profile value of the right type, or InputError naming the key."""
    if key == "tf_topics":
        if not isinstance(value, list) or not all(isinstance(t, str) and t for t in value):
            raise InputError(path, "profile key 'tf_topics' must be a list of topic names")
        return tuple(value)
    if key == "quantity_topics":
        if not isinstance(value, dict) or not all(
            isinstance(t, str) and t and c for c, t in value.items()
        ):
            raise InputError(
                path, "profile key 'quantity_topics' must be a table of column = topic name"
            )
        return tuple(value.items())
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
