"""The execution model: relational preconditions per mode plus the success model F."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from .actions import action_library
from .preconditions import DEFAULT_MODE, PreconditionSet, learn_preconditions
from .relations import RelationLibrary, allowed_extent
from .success_model import (
    ARD_KERNEL,
    DEFAULT_KERNEL,
    FRACTION,
    NEAR_FACE,
    AnySuccessModel,
    SparseSuccessModel,
    add_experiences,
    fit_success_model,
    fit_work,
    to_inputs,
)

#: How the ARD kernel's F measures each parameter of an action (``success_model.FRAMES``);
#: an action not named here: from the box centre, as its parameters are. The handle grasp:
#: x from the handle's front face (the fingers reach a fixed distance beyond the face they
#: meet, whatever the handle's depth), y and z as fractions of the handle's half width and
#: half height (where on the handle the fingers close, whatever its size). Measured in
#: docs/experiments.md ("The success model F"): held-out AUC 0.80 → 0.86 at 100 attempts.
SUCCESS_FRAMES = {"grasp_handle": (NEAR_FACE, FRACTION, FRACTION)}

#: Σ anchor: this fraction of the mean detected box size, per axis (the paper's 10%), or of the
#: band the preconditions leave a position where it is narrower than the box.
SIGMA_ANCHOR_FRACTION = 0.1


@dataclass(frozen=True)
class SearchDefaults:
    """Search settings a model carries for diagnosis (``execmodel tune`` chooses them).

    Attributes
    ----------
    sigma : tuple[float, ...]
        ``(n_parameters,)`` initial Σ of the search region, standard deviations in each
        parameter's unit (metres for positions).
    alpha : float
        α, the fraction of runs a relation must be found in.
    """

    sigma: tuple[float, ...]
    alpha: float


@dataclass(frozen=True)
class ExecutionModel:
    """A parameterised execution model M = (R, F) of one action.

    Attributes
    ----------
    action : str
        the relation library's action name (e.g. ``"grasp_handle"``).
    thresholds : mapping of str to float
        relation thresholds, in their parameters' unit (metres for positions).
    preconditions : Mapping[str, PreconditionSet]
        mode q -> R_q.
    success_model : SuccessModel or SparseSuccessModel
        F, on parameters relative to the box centre.
    sigma_anchor : tuple[float, ...]
        ``(n_parameters,)`` the Σ anchor, standard deviations in each parameter's unit.
    search : SearchDefaults, optional
        search settings for diagnosis, when they were tuned; None: Σ anchor and α = 0.8.
    """

    action: str
    thresholds: Mapping[str, float]
    preconditions: Mapping[str, PreconditionSet]
    success_model: AnySuccessModel
    sigma_anchor: tuple[float, ...]
    search: SearchDefaults | None = None

    @property
    def library(self) -> RelationLibrary:
        """The action's relation library, from the registry (:func:`.actions.action_library`;
        an unregistered action is :class:`.actions.UnknownAction`)."""
        return action_library(self.action)

    def precondition_masks(self, modes: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
        """``(required, expected)``, each ``(N, n_relations)`` bool, for the modes of N rows.

        A mode the model has not seen falls back to the default mode's preconditions (those of
        experiences without a mode) when the model has them; otherwise it is a KeyError.
        """
        n_rel = len(self.library.relations)
        required = np.zeros((len(modes), n_rel), dtype=bool)
        expected = np.zeros((len(modes), n_rel), dtype=bool)
        cache: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        for i, mode in enumerate(modes):
            if mode not in cache:
                cache[mode] = self.preconditions_for(mode).masks(self.library)
            required[i], expected[i] = cache[mode]
        return required, expected

    def preconditions_for(self, mode: str) -> PreconditionSet:
        """R_q of mode q, or of the default mode for a mode the model has not seen."""
        if mode in self.preconditions:
            return self.preconditions[mode]
        if DEFAULT_MODE in self.preconditions:
            return self.preconditions[DEFAULT_MODE]
        known = ", ".join(repr(m) for m in sorted(self.preconditions)) or "none"
        raise KeyError(f"the model has no preconditions for mode {mode!r} (it has {known})")


def sigma_anchor(
    library, half_sizes: np.ndarray | None = None, extents: np.ndarray | None = None
) -> tuple[float, ...]:
    """Σ anchor per parameter, in its unit: a position's is 10% of the mean over the data of
    the extent its relations work at (metres), an angle's or a scalar's the one its library
    declares (``Parameter.sigma_anchor``; none declared is a ValueError naming the parameter).

    A position's extent in a row is the box's size along its axis (the paper's anchor) or,
    where the row's preconditions confine the position to a narrower band than the box, that
    band's width (``extents``, :func:`precondition_extents`). A handle is thinner than the 5 cm
    reach band in front of it, so its anchor is the box's; an object 10 cm deep is not, and a
    search that starts at a tenth of its depth along x crosses the reach band's ends from most
    of the attempts inside it on its first round, blaming them for failures of y, z or the yaw.

    ``half_sizes`` is ``(N, P)``: half the box size along each parameter's axis; ``extents``
    ``(N, P)`` or None (the boxes alone), ``inf`` where nothing confines a position.
    ``sigma_anchor(half_sizes)`` alone treats every column as a position.
    """
    if half_sizes is None:  # the columns of a position-only library
        library, half_sizes = None, library
    sizes = 2.0 * np.asarray(half_sizes, dtype=float)
    if extents is not None:
        # Only a band narrower than the box counts, so the anchor of a position that nothing
        # confines more tightly stays the paper's, bit for bit.
        extents = np.asarray(extents, dtype=float)
        sizes = np.where((extents > 0) & (extents < sizes), extents, sizes)
    from_boxes = SIGMA_ANCHOR_FRACTION * sizes.mean(axis=0)
    if library is None or library.positions_only:
        return tuple(float(v) for v in from_boxes)
    anchors = []
    for p, parameter in enumerate(library.parameters):
        if parameter.kind == "position":
            anchors.append(float(from_boxes[p]))
        elif parameter.sigma_anchor is None:
            raise ValueError(
                f"parameter {parameter.name!r}: a {parameter.kind} needs a declared Σ anchor"
            )
        else:
            anchors.append(float(parameter.sigma_anchor))
    return tuple(anchors)


def precondition_extents(
    library: RelationLibrary,
    half_sizes: np.ndarray,
    thresholds: Mapping[str, float],
    preconditions: Mapping[str, PreconditionSet],
    modes: Sequence[str],
) -> np.ndarray:
    """``(N, P)`` the width of the band each row's preconditions leave each position, metres
    (:func:`.relations.allowed_extent`): those of its mode, or of the default mode for a mode
    without its own, as diagnosis takes them (:meth:`ExecutionModel.preconditions_for`);
    ``inf`` where nothing bounds it on both sides, where no preconditions apply, and for the
    other kinds."""
    half_sizes = np.asarray(half_sizes, dtype=float)
    extents = np.full(half_sizes.shape, np.inf)
    modes = np.asarray(list(modes), dtype=object)
    for mode in dict.fromkeys(modes.tolist()):
        chosen = preconditions.get(mode, preconditions.get(DEFAULT_MODE))
        if chosen is None:
            continue
        rows = np.flatnonzero(modes == mode)
        required, expected = chosen.masks(library)
        shape = (len(rows), len(required))
        for p, parameter in enumerate(library.parameters):
            if parameter.kind != "position":
                continue
            extents[rows, p] = allowed_extent(
                library,
                p,
                half_sizes[rows],
                thresholds,
                np.broadcast_to(required, shape),
                np.broadcast_to(expected, shape),
            )
    return extents


def success_scales(library: RelationLibrary, anchors: Sequence[float]) -> tuple[float, ...] | None:
    """What F divides each parameter by: the Σ anchors for a library whose parameters are not
    all positions (metres, radians and seconds in one isotropic kernel would be wrong), None
    (the parameters as they are) for a position-only one."""
    return None if library.positions_only else tuple(float(a) for a in anchors)


def success_frame(library: RelationLibrary, kernel: str) -> tuple[str, ...] | None:
    """How F of ``kernel`` measures the parameters of ``library`` (:data:`SUCCESS_FRAMES`):
    None (from the box centre) for the paper's kernel, which the paper fitted on the
    parameters themselves, and for a library of other parameters than the registered one's."""
    frame = SUCCESS_FRAMES.get(library.action)
    if kernel != ARD_KERNEL or frame is None or not library.positions_only:
        return None
    return frame if len(frame) == library.n_parameters else None


def learn_model(
    library: RelationLibrary,
    params: np.ndarray,
    half_sizes: np.ndarray,
    success: np.ndarray,
    modes: Sequence[str],
    thresholds: Mapping[str, float] | None = None,
    preconditions: Mapping[str, PreconditionSet] | None = None,
    progress: Callable[[int], None] | None = None,
    kernel: str = DEFAULT_KERNEL,
) -> ExecutionModel:
    """Learn an execution model from labelled experiences.

    Parameters
    ----------
    library : RelationLibrary
        the action's relations (a registered library: the model names its action).
    params : ndarray
        ``(N, P)`` parameters relative to the box centre, metres (angles, radians; scalars):
        ``library.parameters_of(experiences)[0]``.
    half_sizes : ndarray
        ``(N, P)`` half box sizes along each position's axis, metres, 0 for the other kinds
        (``library.parameters_of(experiences)[1]``).
    success : ndarray
        ``(N,)`` bool outcomes.
    modes : Sequence[str]
        ``(N,)`` modes.
    thresholds : mapping of str to float, optional
        relation thresholds (library defaults where absent).
    preconditions : Mapping[str, PreconditionSet], optional
        given preconditions, replacing the learned ones (the operator's hand-set R).
    progress : callable, optional
        called with rows done while F is fitted, ``success_model.fit_work(N)`` in all.
    kernel : str
        F's kernel, ``success_model.ARD_KERNEL`` (the default) or ``PAPER_KERNEL``.

        Raises ValueError for data that cannot make a model: fewer than two experiences, no
        success, or boxes of zero size along a position's axis (the Σ anchor would be 0).

    A library whose parameters are not all positions gets an F fitted on the parameters
    divided by their Σ anchors (:func:`success_scales`); one named in :data:`SUCCESS_FRAMES`
    an ARD F on its parameters measured from the box (:func:`success_frame`).
    """
    success = np.asarray(success, dtype=bool)
    if len(success) < 2:
        raise ValueError("fewer than two labelled experiences to learn from")
    if not success.any():
        raise ValueError("no successful experience: preconditions and F need some")
    flat = np.flatnonzero(np.all(np.asarray(half_sizes) <= 0, axis=0))
    flat = [a for a in flat if library.parameters[a].kind == "position"]
    if len(flat):
        axes = ", ".join(library.parameter_names[a] for a in flat)
        raise ValueError(f"every box has zero size along {axes}: Σ anchor would be 0")
    values = library.thresholds(thresholds)
    params = library.wrap_angles(params)
    if preconditions is None:
        relation_values = library.evaluate(params, half_sizes, values)
        preconditions = learn_preconditions(library, relation_values, success, modes)
    extents = precondition_extents(library, half_sizes, values, preconditions, modes)
    anchors = sigma_anchor(library, half_sizes, extents)
    frame = success_frame(library, kernel)
    return ExecutionModel(
        action=library.action,
        thresholds=values,
        preconditions=dict(preconditions),
        success_model=fit_success_model(
            to_inputs(params, half_sizes, frame),
            np.asarray(success, dtype=float),
            progress=progress,
            scales=success_scales(library, anchors),
            kernel=kernel,
            frame=frame,
        ),
        sigma_anchor=anchors,
    )


#: Fewer successes or failures than this and ``learn`` warns that the model cannot be trusted.
FEW_OUTCOMES = 10


def data_warnings(n_successes: int, n_failures: int) -> list[str]:
    """What a user should know about the amount of data a model was learned from: one line for
    fewer than :data:`FEW_OUTCOMES` successes or failures, saying what to do; none otherwise."""
    few = [
        f"{count} {name}"
        for count, name in ((n_successes, "successes"), (n_failures, "failures"))
        if count < FEW_OUTCOMES
    ]
    if not few:
        return []
    return [
        f"only {' and '.join(few)} to learn from: F's predictions and the preconditions are "
        f"guesses until the logs hold at least {FEW_OUTCOMES} of each; record more attempts "
        "(or simulate some) and learn again before trusting predict, sample or correct"
    ]


def corrected_failures(
    failed: np.ndarray, synthetic: np.ndarray, episode_ids: np.ndarray, source_ids: np.ndarray
) -> np.ndarray:
    """``(N,)`` bool: the real failures that a synthetic experience corrects.

    ``failed`` and ``synthetic`` flag the N rows; ``episode_ids`` are their ids and
    ``source_ids`` the failures the synthetic rows correct (None elsewhere). These failures go
    into the retrained F as 0, their corrections as 1.
    """
    corrected = {s for s, is_synthetic in zip(source_ids, synthetic, strict=True) if is_synthetic}
    return failed & ~synthetic & np.isin(episode_ids, list(corrected))


def _rows_among(rows: np.ndarray, known: np.ndarray) -> np.ndarray:
    """``(K,)`` bool: which of the ``(K, P)`` rows equal one of the ``(N, P)`` known rows (as
    ``==`` compares them), by sorting rather than comparing every pair."""

    def as_records(values: np.ndarray) -> np.ndarray:
        values = np.ascontiguousarray(values, dtype=float) + 0.0  # -0.0 becomes 0.0
        return values.view(np.dtype((np.void, values.itemsize * values.shape[1]))).ravel()

    if len(rows) == 0 or len(known) == 0:
        return np.zeros(len(rows), dtype=bool)
    return np.isin(as_records(rows), as_records(known))


def _inputs_of(model: ExecutionModel, params, half_sizes) -> np.ndarray:
    """``(K, P)`` F's inputs of parameters relative to the box centre (``to_inputs`` in F's
    frame: the parameters themselves without one; with one, the half sizes are needed)."""
    params = np.asarray(params, dtype=float).reshape(-1, len(model.sigma_anchor))
    return to_inputs(params, half_sizes, model.success_model.frame)


def _retraining_set(
    model: ExecutionModel,
    failed_params,
    synthetic_params,
    only_corrections: bool,
    failed_half_sizes=None,
    synthetic_half_sizes=None,
) -> tuple[np.ndarray, np.ndarray]:
    """``(N, P)`` F's inputs and ``(N,)`` 0/1 outcomes an exact F is refitted on."""
    failed_params = _inputs_of(model, failed_params, failed_half_sizes)
    synthetic_params = _inputs_of(model, synthetic_params, synthetic_half_sizes)
    parts_x = [failed_params, synthetic_params]
    parts_y = [np.zeros(len(failed_params)), np.ones(len(synthetic_params))]
    if not only_corrections:
        old = model.success_model
        failed_params = failed_params[~_rows_among(failed_params, old.train_params)]
        parts_x = [old.train_params, failed_params, synthetic_params]
        parts_y = [old.train_success, np.zeros(len(failed_params)), parts_y[1]]
    return np.concatenate(parts_x), np.concatenate(parts_y)


def retrain_work(
    model: ExecutionModel,
    failed_params: np.ndarray,
    synthetic_params: np.ndarray,
    only_corrections: bool = False,
    failures_learned: bool = True,
    failed_half_sizes: np.ndarray | None = None,
    synthetic_half_sizes: np.ndarray | None = None,
) -> int:
    """The rows :func:`retrain_model` reports to its ``progress`` in all, for the same inputs."""
    if isinstance(model.success_model, SparseSuccessModel) and not only_corrections:
        added = len(np.asarray(synthetic_params).reshape(-1, len(model.sigma_anchor)))
        if not failures_learned:
            added += len(np.asarray(failed_params).reshape(-1, len(model.sigma_anchor)))
        return added
    _, success = _retraining_set(
        model,
        failed_params,
        synthetic_params,
        only_corrections,
        failed_half_sizes,
        synthetic_half_sizes,
    )
    return fit_work(len(success))


def retrain_model(
    model: ExecutionModel,
    failed_params: np.ndarray,
    synthetic_params: np.ndarray,
    only_corrections: bool = False,
    progress: Callable[[int], None] | None = None,
    failures_learned: bool = True,
    failed_half_sizes: np.ndarray | None = None,
    synthetic_half_sizes: np.ndarray | None = None,
) -> ExecutionModel:
    """A new model whose F is refitted: failed experiences labelled 0, synthetic ones 1.

    The old model's training experiences are kept unless ``only_corrections``; a failed
    experience that is already among them (the same parameters) is not added a second time. The
    preconditions, thresholds, Σ anchor and search settings are kept from the old model.

    A sparse F holds no training rows: its experiences are kept as its sums over rows, and the
    synthetic ones are added to them with its hyperparameters and inducing points
    (``success_model.add_experiences``), the failures too unless ``failures_learned`` (they come
    from the logs F was learned from, so they are among its experiences already: the caller
    knows, F cannot tell). ``only_corrections`` fits a new F on the failures and corrections
    alone, as for an exact F.

    Parameters
    ----------
    failed_params, synthetic_params : ndarray
        ``(K, P)`` and ``(S, P)`` parameters relative to the box centre, metres.
    failed_half_sizes, synthetic_half_sizes : ndarray, optional
        ``(K, P)`` and ``(S, P)`` the half sizes of their boxes: needed when F measures the
        parameters from the box (``success_model.frame``).
    progress : callable, optional
        called with rows done while F is fitted, ``success_model.fit_work`` of its rows in all.
    """
    old = model.success_model
    if isinstance(old, SparseSuccessModel) and not only_corrections:
        synthetic_params = _inputs_of(model, synthetic_params, synthetic_half_sizes)
        added, labels = synthetic_params, np.ones(len(synthetic_params))
        if not failures_learned:
            failed_params = _inputs_of(model, failed_params, failed_half_sizes)
            added = np.concatenate([failed_params, synthetic_params])
            labels = np.concatenate([np.zeros(len(failed_params)), labels])
        refitted = add_experiences(old, added, labels)
        if progress is not None:
            progress(len(added))
    else:
        params, success = _retraining_set(
            model,
            failed_params,
            synthetic_params,
            only_corrections,
            failed_half_sizes,
            synthetic_half_sizes,
        )
        refitted = fit_success_model(
            params,
            success,
            old.jitter,
            progress=progress,
            scales=old.scales,
            kernel=old.kernel,
            frame=old.frame,
        )
    return ExecutionModel(
        action=model.action,
        thresholds=dict(model.thresholds),
        preconditions=dict(model.preconditions),
        success_model=refitted,
        sigma_anchor=model.sigma_anchor,
        search=model.search,
    )
