"""execmodel.core: the science, as pure functions and frozen dataclasses on numpy arrays.

Its public names can be imported from here (``from execmodel.core import action_library``) or
from their modules; each is imported from its module on first use, so that importing the
package (which every ``execmodel.core.*`` import does) costs nothing.
"""

from __future__ import annotations

import importlib

#: Module -> the public names it defines.
_PUBLIC: dict[str, tuple[str, ...]] = {
    "actions": (
        "ACTIONS",
        "DEFAULT_ACTION",
        "UnknownAction",
        "action_library",
        "register",
        "unregister",
    ),
    "relations": (
        "AxisSegments",
        "Bound",
        "Cause",
        "Parameter",
        "ParameterKind",
        "Relation",
        "RelationLibrary",
        "axis_segments",
        "centres_of",
        "half_sizes_of",
        "positions",
    ),
    "preconditions": (
        "DEFAULT_MODE",
        "ENTROPY_THRESHOLD",
        "PreconditionSet",
        "learn_preconditions",
        "relation_entropy",
    ),
    "success_model": (
        "AnySuccessModel",
        "SparseSuccessModel",
        "SuccessModel",
        "add_experiences",
        "fit_success_model",
        "fit_work",
    ),
    "model": (
        "ExecutionModel",
        "SearchDefaults",
        "corrected_failures",
        "learn_model",
        "retrain_model",
        "retrain_work",
        "sigma_anchor",
    ),
    "settings": ("CorrectionParams", "SearchParams", "SettingError"),
    "batch": ("FailureBatch", "concatenate_rows"),
    "streams": ("FailureStreams", "UniformPool"),
    "diagnosis": ("Diagnoses", "diagnose_failures", "run_algorithm_1"),
    "correction": ("CORRECTION_ALPHA", "Corrections", "correct_failures"),
    "sampling": ("Proposals", "sample_parameters"),
    "evaluation": ("CategoryCounts", "Evaluation", "evaluate_diagnoses"),
    "explain": ("amount_words", "distance_words", "explain_correction", "explain_diagnosis"),
    "experiences": ("Experiences",),
    "errors": ("DataError",),
    "world": ("Session", "WorldParams", "simulate_session"),
}

_MODULE_OF = {name: module for module, names in _PUBLIC.items() for name in names}

__all__ = [name for names in _PUBLIC.values() for name in names]


def __getattr__(name: str):
    module = _MODULE_OF.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value  # found here directly from now on
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
