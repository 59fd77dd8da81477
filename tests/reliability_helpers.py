"""Helpers shared by the reliability modules (``test_bad_input_corpus``, ``test_killed_writes``,
``test_atomic_writes``, ``test_input_files``, ``test_fuzz``): small inputs of the kinds our own
writers make, and the environment of a command run as a process.
"""

from __future__ import annotations

import os

import numpy as np
from cli_runner import CONTROLLED


def process_env() -> dict[str, str]:
    """This process's environment without the variables the tests set explicitly."""
    return {k: v for k, v in os.environ.items() if k not in CONTROLLED}


def small_experiences():
    """Three simulated attempts (one success, two failures), as our own writers take them."""
    from execmodel.core.experiences import simulated_experiences

    boxes = np.array([[0.70, -0.06, 0.53, 0.72, 0.07, 0.56]] * 3)
    gripper = boxes[:, :3] + 0.01
    return simulated_experiences(
        boxes,
        gripper,
        np.array([True, False, False]),
        [(), ("above",), ("below",)],
        1_767_700_000 * 10**9,
        10**9,
    )


def diagnosis_columns(failures, model_id: str) -> dict[str, list]:
    """The columns of a diagnoses table for ``failures`` (Experiences), one plausible
    diagnosis each, made by ``model_id``."""
    f = len(failures)
    columns = {
        "episode_id": failures.episode_id.tolist(),
        "stamp": failures.stamp,
        "relations": [["above"]] * f,
        "support": [[1.0]] * f,
        "falsifying_x": failures.gripper[:, 0].tolist(),
        "falsifying_y": failures.gripper[:, 1].tolist(),
        "falsifying_z": (failures.gripper[:, 2] - 0.01).tolist(),
        "expansions": [1] * f,
        "exhausted_runs": [0] * f,
        "already_violated": [[]] * f,
        "explanation": ["The gripper was above the handle."] * f,
        "model_id": [model_id] * f,
    }
    constants = {
        "runs": 2,
        "alpha": 0.8,
        "samples": 200,
        "sigma_x": 0.003,
        "sigma_y": 0.013,
        "sigma_z": 0.002,
        "expansion": 0.05,
        "max_expansions": 200,
        "seed": 0,
    }
    columns.update({name: [value] * f for name, value in constants.items()})
    return columns
