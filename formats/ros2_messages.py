"""ROS 2 message definitions (``ros2msg`` text) of the topics of the HSR profiles.

These are the definitions of ROS 2 Humble's ``geometry_msgs``, ``std_msgs`` and ``vision_msgs``
(fields only; the upstream comments are left out), concatenated with their dependencies the way
``ros2 bag record`` embeds them in an MCAP schema record.
"""

from __future__ import annotations

_SEPARATOR = "=" * 80

_DEFINITIONS = {
    "builtin_interfaces/Time": "int32 sec\nuint32 nanosec\n",
    "std_msgs/Header": "builtin_interfaces/Time stamp\nstring frame_id\n",
    "std_msgs/String": "string data\n",
    "std_msgs/Float64": "float64 data\n",
    "geometry_msgs/Point": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/Vector3": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/Quaternion": "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
    "geometry_msgs/Pose": "Point position\nQuaternion orientation\n",
    "geometry_msgs/PoseStamped": "std_msgs/Header header\nPose pose\n",
    "geometry_msgs/PoseWithCovariance": "Pose pose\nfloat64[36] covariance\n",
    "vision_msgs/ObjectHypothesis": "string class_id\nfloat64 score\n",
    "vision_msgs/ObjectHypothesisWithPose": (
        "ObjectHypothesis hypothesis\ngeometry_msgs/PoseWithCovariance pose\n"
    ),
    "vision_msgs/BoundingBox3D": "geometry_msgs/Pose center\ngeometry_msgs/Vector3 size\n",
    "vision_msgs/Detection3D": (
        "std_msgs/Header header\nObjectHypothesisWithPose[] results\nBoundingBox3D bbox\n"
        "string id\n"
    ),
    "vision_msgs/Detection3DArray": "std_msgs/Header header\nDetection3D[] detections\n",
}

_DEPENDENCIES = {
    "std_msgs/Header": ["builtin_interfaces/Time"],
    "geometry_msgs/Pose": ["geometry_msgs/Point", "geometry_msgs/Quaternion"],
    "geometry_msgs/PoseStamped": ["std_msgs/Header", "geometry_msgs/Pose"],
    "geometry_msgs/PoseWithCovariance": ["geometry_msgs/Pose"],
    "vision_msgs/ObjectHypothesisWithPose": [
        "vision_msgs/ObjectHypothesis",
        "geometry_msgs/PoseWithCovariance",
    ],
    "vision_msgs/BoundingBox3D": ["geometry_msgs/Pose", "geometry_msgs/Vector3"],
    "vision_msgs/Detection3D": [
        "std_msgs/Header",
        "vision_msgs/ObjectHypothesisWithPose",
        "vision_msgs/BoundingBox3D",
    ],
    "vision_msgs/Detection3DArray": ["std_msgs/Header", "vision_msgs/Detection3D"],
}


def _closure(name: str) -> list[str]:
    """``name``'s dependencies, depth first, each once."""
    seen: list[str] = []

    def visit(current: str) -> None:
        for dependency in _DEPENDENCIES.get(current, []):
            if dependency not in seen:
                seen.append(dependency)
                visit(dependency)

    visit(name)
    return seen


def ros2msg_schema(datatype: str) -> str:
    """The schema text for ``pkg/msg/Type`` with all its dependencies, as rosbag2 writes it."""
    package, _, type_name = datatype.split("/")
    short = f"{package}/{type_name}"
    parts = [_DEFINITIONS[short]]
    for dependency in _closure(short):
        parts.append(f"{_SEPARATOR}\nMSG: {dependency}\n{_DEFINITIONS[dependency]}")
    return "".join(parts)


DETECTIONS_TYPE = "vision_msgs/msg/Detection3DArray"
POSE_TYPE = "geometry_msgs/msg/PoseStamped"
STRING_TYPE = "std_msgs/msg/String"
FLOAT64_TYPE = "std_msgs/msg/Float64"
