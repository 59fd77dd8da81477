"""Foxglove layouts written beside our MCAP files, so that opening one in Foxglove shows the
failure at once: ``NAME.layout.json`` beside ``NAME.mcap``, imported with Layouts → Import
from file.

A layout is the JSON the app exports: ``configById`` (each panel's settings under its id,
``<panel type>!<name>``), ``layout`` (the tree of splits that places the panels),
``globalVariables``, ``userNodes``, ``linkedGlobalVariables`` and ``playbackConfig``. Ours has
two panels: a 3D panel (``3D!scene``) that shows the file's scene topic and follows the frame
the scenes are in, above a Raw Messages panel (``RawMessages!explanation``) that shows the
diagnosis text of the attempt at the playback time. The panel ids are fixed, so the same file
gives the same layout bytes.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

#: What follows ``NAME`` in the layout of ``NAME.mcap``.
LAYOUT_ENDING = ".layout.json"

#: The panels' ids: the panel type before ``!``, a name of ours after it.
SCENE_PANEL = "3D!scene"
TEXT_PANEL = "RawMessages!explanation"

#: The share of the window's height the 3D panel takes, percent; the text panel has the rest.
SCENE_SHARE = 72

#: How far the camera starts from what it looks at, metres (a drawer handle fills the view).
CAMERA_DISTANCE_M = 1.2


def layout_path(target: str | Path) -> Path:
    """``NAME.layout.json`` beside ``NAME.mcap`` (the ending replaced, whatever its case)."""
    target = Path(target)
    return target.with_name(target.stem + LAYOUT_ENDING)


def scene_layout(
    scene_topics: Sequence[str],
    frame: str,
    text_path: str,
    look_at: Sequence[float] | None = None,
) -> dict:
    """A layout with a 3D panel showing ``scene_topics`` in ``frame`` (the display frame it
    follows), the camera aimed at ``look_at`` (metres in ``frame``; None: the frame's origin),
    and a Raw Messages panel on ``text_path`` (a message path: ``/topic.field``)."""
    target = [0.0, 0.0, 0.0] if look_at is None else [round(float(v), 4) for v in look_at]
    scene = {
        "cameraState": {
            "perspective": True,
            "distance": CAMERA_DISTANCE_M,
            "phi": 60,
            "thetaOffset": 45,
            "target": [0, 0, 0],
            "targetOffset": target,
            "targetOrientation": [0, 0, 0, 1],
            "fovy": 45,
            "near": 0.01,
            "far": 100,
        },
        "followMode": "follow-pose",
        "followTf": frame,
        "scene": {},
        "transforms": {},
        "topics": {topic: {"visible": True} for topic in scene_topics},
        "layers": {
            "grid": {
                "layerId": "foxglove.Grid",
                "instanceId": "grid",
                "label": "Grid",
                "visible": True,
                "frameId": frame,
                "size": 2,
                "divisions": 20,
                "lineWidth": 1,
                "color": "#248eff",
                "position": [0, 0, 0],
                "rotation": [0, 0, 0],
            }
        },
        "publish": {"type": "point"},
        "imageMode": {},
    }
    text = {
        "topicPath": text_path,
        "diffEnabled": False,
        "diffMethod": "custom",
        "diffTopicPath": "",
        "showFullMessageForDiff": False,
        "expansion": "all",
    }
    return {
        "configById": {SCENE_PANEL: scene, TEXT_PANEL: text},
        "globalVariables": {},
        "userNodes": {},
        "linkedGlobalVariables": [],
        "playbackConfig": {"speed": 1.0},
        "layout": {
            "first": SCENE_PANEL,
            "second": TEXT_PANEL,
            "direction": "column",
            "splitPercentage": SCENE_SHARE,
        },
    }


def results_layout(scene_topic: str, table_topic: str, frame: str, boxes: np.ndarray) -> dict:
    """The layout of a results file: its scenes in ``frame``, the camera on the median box
    (``(N, 6)``, metres), and each row's ``explanation`` from ``table_topic``."""
    return scene_layout([scene_topic], frame, f"{table_topic}.explanation", box_centre(boxes))


def session_layout(profile, boxes: np.ndarray) -> dict:
    """The layout of a recorded (or simulated) session: the goal poses and detections in the
    profile's frame, and the annotations (the causes a person gave) as text."""
    topics = [profile.goal_topic, profile.detections_topic]
    text = f"{profile.annotation_topic}.data"
    return scene_layout(topics, profile.frame, text, box_centre(boxes))


def box_centre(boxes: np.ndarray) -> np.ndarray | None:
    """The median centre of ``(N, 6)`` boxes (min xyz, max xyz; metres), where the camera
    looks; None without boxes."""
    boxes = np.asarray(boxes, dtype=float).reshape(-1, 6)
    if not len(boxes):
        return None
    return np.median((boxes[:, :3] + boxes[:, 3:]) / 2, axis=0)


def layout_bytes(layout: dict) -> bytes:
    """The layout as the app exports it: indented JSON, keys in the order written."""
    return (json.dumps(layout, indent=2, ensure_ascii=False) + "\n").encode()


def write_layout(target: str | Path, layout: dict) -> None:
    """Write a layout, atomically."""
    from .atomic import write_bytes_atomically

    write_bytes_atomically(target, layout_bytes(layout))
