"""Topic profiles: which topics of a robot recording hold the grasp experiences, and how."""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, fields, replace
from pathlib import Path

from .errors import InputError


@dataclass(frozen=True)
class TopicProfile:
    """Topic names, the frame boxes and poses must be in, and the outcome strings.

    The default is the ``hsr-handle-grasp`` profile of the SPEC.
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


HSR_HANDLE_GRASP = TopicProfile()


def read_profile(path: str | Path) -> TopicProfile:
    """A user profile from TOML: the default profile's fields, at top level or under [profile]."""
    path = Path(path)
    try:
        document = tomllib.loads(path.read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as error:
        raise InputError(path, f"cannot read the profile: {error}") from None
    values = document.get("profile", document)
    known = {f.name for f in fields(TopicProfile)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise InputError(path, f"unknown profile keys {unknown}; known: {sorted(known)}")
    for key, value in values.items():
        if not isinstance(value, str) or not value:
            raise InputError(path, f"profile key {key!r} must be a non-empty string")
    return replace(HSR_HANDLE_GRASP, **{"name": path.stem, **values})
