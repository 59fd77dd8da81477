"""Topic profiles: which topics of a robot recording hold the grasp experiences, and how."""

from __future__ import annotations

from dataclasses import dataclass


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
