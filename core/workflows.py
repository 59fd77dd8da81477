"""The commands' work, as pure functions over experiences in memory (no files).

Each command of the command line reads its inputs (``formats``), calls one function here, and
writes and reports what it returns. ``run``, the nightly job, is the composition of the very
functions ``learn``, ``diagnose``, ``correct`` and ``retrain`` call. Heavy steps run where an
:class:`~.execution.Execution` says (here, local processes, a cluster), with its progress.

Bad data is a :class:`~.errors.DataError` naming where the rows came from; a setting out of its
bounds a :class:`~.settings.SettingError` naming its field.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from .actions import DEFAULT_ACTION, action_library
from .batch import FailureBatch
from .correction import CORRECTION_ALPHA, CorrectionParams, Corrections
from .diagnosis import Diagnoses
from .errors import DataError
from .evaluation import Evaluation
from .execution import (
    HERE,
    Execution,
    correct_in_chunks,
    diagnose_in_chunks,
    predict_in_chunks,
)
from .experiences import Experiences, stream_keys
from .model import (
    ExecutionModel,
    corrected_failures,
    data_warnings,
    learn_model,
    retrain_model,
    retrain_work,
)
from .preconditions import DEFAULT_MODE, PreconditionSet
from .relations import RelationLibrary, centres_of
from .settings import SearchParams, SettingError
from .streams import FailureStreams
from .success_model import DEFAULT_KERNEL, fit_work
from .verification import GateThresholds, Verdict

# --------------------------------------------------------------------------------------------
# Which rows: the action, the failures, their random streams
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class OfAction:
    """The rows of one action, and how many rows of other actions were left out."""

    rows: Experiences
    left_out: Mapping[str, int] = field(default_factory=dict)


def of_action(experiences: Experiences, action: str) -> OfAction:
    """The rows of ``action``; none of them (but rows of others) is a DataError."""
    mine = experiences.action == action
    others = sorted(set(experiences.action[~mine].tolist()))
    if others and not mine.any():
        source = str(experiences.source[0])
        raise DataError(source, f"no {action} attempts (the logs hold {', '.join(others)})")
    counts = {a: int((experiences.action == a).sum()) for a in others}
    return OfAction(experiences.take(mine), counts)


def one_action(experiences: Experiences, action: str | None) -> OfAction:
    """The rows of ``action`` (:func:`of_action`), or with None every row when they are of one
    built-in action: rows of several make no one table (each action has its own columns), and
    rows of an action no library is registered for lost its columns when they were read; both
    are a DataError that names them."""
    if action is not None:
        return of_action(experiences, action)
    from .actions import ACTIONS

    actions = _actions_of(experiences)
    if actions and actions[0] not in ACTIONS:  # its own columns are known from its library only
        raise DataError(
            str(experiences.source[0]),
            f"the rows are of {actions[0]}, not a built-in action: give its library with "
            "--action FILE.toml (its columns are read by it)",
        )
    return OfAction(experiences)


def _actions_of(experiences: Experiences) -> list[str]:
    """The experiences' action (none without rows); several are a DataError naming them."""
    actions = sorted(set(experiences.action.tolist()))
    if len(actions) > 1:
        source = str(experiences.source[0])
        raise DataError(
            source,
            f"the logs hold several actions ({', '.join(actions)}): choose one with --action",
        )
    return actions


def library_of(experiences: Experiences, default: str = DEFAULT_ACTION) -> RelationLibrary:
    """The relation library of the experiences' action (``default`` when they hold no row);
    an action without a library, or several actions, is a DataError naming them."""
    actions = _actions_of(experiences)
    name = actions[0] if actions else default
    try:
        return action_library(name)
    except KeyError as error:
        source = str(experiences.source[0]) if len(experiences) else None
        raise DataError(source, str(error.args[0])) from None


@dataclass(frozen=True)
class LoggedFailures:
    """The labelled, non-synthetic failures of the logs: their rows, and the core's batch."""

    failures: Experiences
    batch: FailureBatch

    @property
    def params(self) -> np.ndarray:
        """``(F, P)`` the failed parameters, relative to the box centre, metres."""
        return self.batch.params

    @property
    def half_sizes(self) -> np.ndarray:
        return self.batch.half_sizes

    @property
    def expected(self) -> np.ndarray:
        return self.batch.expected

    def __len__(self) -> int:
        return len(self.failures)

    def take(self, rows) -> LoggedFailures:
        return LoggedFailures(self.failures.take(rows), self.batch.take(rows))

    def streams(self, seed: int, purpose: str) -> FailureStreams:
        """One random stream per failure, from the seed and its key
        (:func:`~.experiences.stream_keys`)."""
        return FailureStreams(seed, stream_keys(self.failures), purpose)


def precondition_masks(
    model: ExecutionModel, modes: Sequence[str], sources: Sequence[str] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """The model's R_q for each row's mode; a mode it cannot serve is a DataError naming the
    file of the first row in that mode."""
    modes = list(modes)
    for mode in dict.fromkeys(modes):
        try:
            model.preconditions_for(mode)
        except KeyError as error:
            where = None if sources is None else str(sources[modes.index(mode)])
            raise DataError(where, error.args[0]) from None
    return model.precondition_masks(modes)


def logged_failures(experiences: Experiences, model: ExecutionModel) -> LoggedFailures:
    """The labelled, non-synthetic failures among ``experiences`` (of the model's action)."""
    failures = experiences.take(experiences.failed & ~experiences.synthetic)
    library = model.library
    modes = modes_of(library, failures)
    required, expected = precondition_masks(model, modes, failures.source)
    params, half_sizes = parameters_of(library, failures)
    batch = FailureBatch(library, params, half_sizes, model.thresholds, required, expected)
    return LoggedFailures(failures, batch)


def parameters_of(library: RelationLibrary, rows: Experiences) -> tuple[np.ndarray, np.ndarray]:
    """The action parameters and half box sizes of the rows (``(N, P)`` each); a column the
    action needs that the rows lack is a DataError naming the file of the first row."""
    try:
        return library.parameters_of(rows)
    except KeyError as error:
        raise _missing_column(library, rows, error) from None


def modes_of(library: RelationLibrary, rows: Experiences) -> list[str]:
    """Each row's mode by the library's rule; a column the rule needs that the rows lack is a
    DataError naming the file of the first row."""
    try:
        return library.modes_of(rows).tolist()
    except KeyError as error:
        raise _missing_column(library, rows, error) from None


def _missing_column(library: RelationLibrary, rows: Experiences, error: KeyError) -> DataError:
    source = str(rows.source[0]) if len(rows) else None
    return DataError(source, f"{error.args[0]} (the {library.action} action needs it)")


def absolute_points(library: RelationLibrary, params: np.ndarray, rows: Experiences) -> np.ndarray:
    """``(N, P)`` parameters as the robot's own coordinates of each row's object: a position in
    the base frame (m), an angle as the gripper's yaw (rad), a scalar as it is (the diagnoses'
    ``falsifying_*`` columns)."""
    if library.positions_only:
        return library.box_absolute(params, rows.boxes)
    gripper, extra = library.raw_of(params, rows)
    points = np.empty_like(np.asarray(params, dtype=float))
    for p, parameter in enumerate(library.parameters):
        own = parameter.columns[0] if parameter.kind != "position" else None
        points[:, p] = gripper[:, parameter.axis] if own is None else extra[own]
    return points


def relative_points(library: RelationLibrary, points: np.ndarray, rows: Experiences) -> np.ndarray:
    """The inverse of :func:`absolute_points`: ``(N, P)`` parameters of absolute points."""
    if library.positions_only:  # each parameter's absolute coordinate, less the box centre's
        return np.asarray(points, dtype=float) - centres_of(rows.boxes)[:, list(library.axes)]
    points = np.asarray(points, dtype=float)
    gripper = np.array(rows.gripper, dtype=float)
    extra = dict(rows.extra)
    for p, parameter in enumerate(library.parameters):
        if parameter.kind == "position":
            gripper[:, parameter.axis] = points[:, p]
        else:
            extra[parameter.columns[0]] = points[:, p]
    return library.parameters_of(replace(rows, gripper=gripper, extra=extra))[0]


def relation_names(library: RelationLibrary, found: np.ndarray) -> list[list[str]]:
    """The names of the relations flagged in each row of ``(N, n_relations)`` bool."""
    return [[library.names[k] for k in np.flatnonzero(row)] for row in np.asarray(found)]


def annotations_of(experiences: Experiences) -> dict[str, tuple[str, ...]]:
    """Episode id -> ground-truth relations, of the failures that carry an annotation."""
    return {
        eid: tuple(relations)
        for eid, relations, failed in zip(
            experiences.episode_id, experiences.failure_relations, experiences.failed, strict=True
        )
        if failed and relations is not None
    }


def annotated_failures(
    failures: LoggedFailures, library: RelationLibrary
) -> tuple[LoggedFailures, np.ndarray]:
    """The failures that carry a ground-truth annotation, and ``(F, n_relations)`` bool truth.

    No annotated failure, or a relation name outside the library, is a DataError naming the
    file and the first offending row (its index in that file and its episode id).
    """
    rows = failures.failures
    annotated = np.array([r is not None for r in rows.failure_relations], dtype=bool)
    if not annotated.any():
        where = str(rows.source[0]) if len(rows) else None
        raise DataError(where, "no annotated failures (failure_relations) to score against")
    truth = np.zeros((len(rows), len(library.names)), dtype=bool)
    row_in_file: dict[str, int] = {}
    for i, relations in enumerate(rows.failure_relations):
        source = str(rows.source[i])
        row_in_file[source] = row_in_file.get(source, -1) + 1
        for name in relations or ():
            if name not in library.names:
                raise DataError(
                    source,
                    f"failure {rows.episode_id[i]!r} (failure {row_in_file[source]} of the "
                    f"file): unknown relation {name!r} in failure_relations",
                )
            truth[i, library.index(name)] = True
    kept = np.flatnonzero(annotated)
    return failures.take(kept), truth[kept]


# --------------------------------------------------------------------------------------------
# Search settings
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SearchOptions:
    """What a user may set of the search; None: the model's tuned Σ and α, else the Σ anchor
    and SearchParams' α (the paper's 0.8). Defaults: the paper's experiment 1."""

    runs: int = SearchParams.runs
    alpha: float | None = None
    samples: int = SearchParams.samples
    sigma_ratio: float | None = None
    expansion: float = SearchParams.expansion
    max_expansions: int = SearchParams.max_expansions


#: The paper's search settings, Σ and α as the model has them.
PAPER_SEARCH = SearchOptions()


def search_settings(model: ExecutionModel, options: SearchOptions = PAPER_SEARCH) -> SearchParams:
    """SearchParams from the options and the model (a field out of bounds: SettingError)."""
    tuned = model.search
    if options.sigma_ratio is not None:
        sigma = tuple(options.sigma_ratio * s for s in model.sigma_anchor)
    else:
        sigma = tuple(model.sigma_anchor) if tuned is None else tuned.sigma
    alpha = options.alpha
    if alpha is None:
        alpha = SearchParams.alpha if tuned is None else tuned.alpha
    return SearchParams(
        sigma=sigma,
        samples=options.samples,
        expansion=options.expansion,
        max_expansions=options.max_expansions,
        runs=options.runs,
        alpha=alpha,
    )


# --------------------------------------------------------------------------------------------
# learn, diagnose, correct, retrain
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Learned:
    """A model learned from the logs, and the labelled real experiences it learned from."""

    model: ExecutionModel
    labelled: Experiences
    left_out: Mapping[str, int] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()  # what the user should know: too few successes or failures


def learn(
    experiences: Experiences,
    library: RelationLibrary,
    preconditions: Mapping[str, PreconditionSet] | None = None,
    execution: Execution = HERE,
    kernel: str = DEFAULT_KERNEL,
) -> Learned:
    """An execution model of ``library``'s action from the labelled real experiences
    (``preconditions`` given: those instead of the learned ones; ``kernel`` F's, see
    ``success_model.KERNELS``); data that cannot make one is a DataError naming the first
    row's file. ``Learned.warnings`` says when the data are too few to trust the model."""
    selected = of_action(experiences, library.action)
    rows = selected.rows
    labelled = rows.take(rows.labelled & ~rows.synthetic)
    params, half_sizes = parameters_of(library, labelled)
    with execution.progress("Fitting the success model", fit_work(len(labelled))) as advance:
        try:
            model = learn_model(
                library,
                params,
                half_sizes,
                labelled.success,
                modes_of(library, labelled),
                preconditions=preconditions,
                progress=advance,
                kernel=kernel,
            )
        except ValueError as error:
            source = str(experiences.source[0]) if len(experiences) else None
            raise DataError(source, str(error)) from None
    successes = int(np.sum(labelled.success))
    warnings = data_warnings(successes, len(labelled) - successes)
    return Learned(model, labelled, selected.left_out, tuple(warnings))


@dataclass(frozen=True)
class Diagnosed:
    """The diagnoses of the logs' failures, with the search that made them."""

    failures: LoggedFailures
    search: SearchParams
    diagnoses: Diagnoses
    left_out: Mapping[str, int] = field(default_factory=dict)


def diagnose_logged(
    model: ExecutionModel,
    failures: LoggedFailures,
    search: SearchParams,
    seed: int,
    execution: Execution = HERE,
) -> Diagnoses:
    """Algorithm 1 on every failure, each from its own stream of ``seed``."""
    streams = failures.streams(seed, "diagnosis")
    with execution.progress("Diagnosing", len(failures)) as advance:
        return diagnose_in_chunks(execution, failures.batch, search, streams, advance)


def diagnose(
    model: ExecutionModel,
    experiences: Experiences,
    options: SearchOptions = PAPER_SEARCH,
    seed: int = 0,
    execution: Execution = HERE,
) -> Diagnosed:
    """``diagnose``: the failures of the model's action, diagnosed with the options' search."""
    selected = of_action(experiences, model.action)
    failures = logged_failures(selected.rows, model)
    search = search_settings(model, options)
    return Diagnosed(
        failures,
        search,
        diagnose_logged(model, failures, search, seed, execution),
        selected.left_out,
    )


def correct_logged(
    model: ExecutionModel,
    failures: LoggedFailures,
    diagnosed: np.ndarray,
    falsifying: np.ndarray,
    correction: CorrectionParams | None,
    seed: int,
    execution: Execution = HERE,
) -> Corrections:
    """Corrections of the failures with the model's F (``correction`` None: the defaults),
    each from its own stream of ``seed``."""
    f = model.success_model
    return correct_in_chunks(
        execution,
        failures.batch,
        np.asarray(diagnosed, dtype=bool),
        np.asarray(falsifying, dtype=float),
        f,
        correction or CorrectionParams(),
        failures.streams(seed, "correction"),
        f.successes,
    )


def diagnoses_to_correct(
    model: ExecutionModel,
    failures: LoggedFailures,
    alpha: float | None,
    method: str,
    seed: int,
    execution: Execution = HERE,
) -> tuple[np.ndarray, np.ndarray]:
    """D and x_f for a correction without given diagnoses: the paper's search, Σ as the model
    has it, α = 0.2 for the middle-of-R method (``CORRECTION_ALPHA``: moving a parameter that
    was not a cause costs nothing there, leaving a real cause in place makes it fail)."""
    if alpha is None and method == "centre":
        alpha = CORRECTION_ALPHA
    search = search_settings(model, replace(PAPER_SEARCH, alpha=alpha))
    found = diagnose_logged(model, failures, search, seed, execution)
    return found.relations, found.falsifying


@dataclass(frozen=True)
class Corrected:
    """The corrections of the logs' failures, and the diagnoses they correct."""

    failures: LoggedFailures
    diagnosed: np.ndarray  # (F, n_relations) bool: the relations each correction moves
    falsifying: np.ndarray  # (F, P) x_f relative to the box centre
    corrections: Corrections
    left_out: Mapping[str, int] = field(default_factory=dict)

    @property
    def words(self) -> list[str]:
        """Per failure: "moved 14 mm back and 6 mm down; predicted success 0.82", or ""."""
        from .explain import explain_correction

        c, params = self.corrections, self.failures.params
        library = self.failures.batch.library
        return [
            explain_correction(c.corrected[i] - params[i], c.predicted_success[i], library)
            if ok
            else ""
            for i, ok in enumerate(c.ok)
        ]


def correct(
    model: ExecutionModel,
    experiences: Experiences,
    correction: CorrectionParams,
    seed: int = 0,
    given: Callable[[LoggedFailures], tuple[np.ndarray, np.ndarray]] | None = None,
    alpha: float | None = None,
    execution: Execution = HERE,
) -> Corrected:
    """``correct``: the failures of the model's action corrected from ``given(failures)``
    (D and x_f of a diagnoses file), or from a diagnosis made here at ``alpha``."""
    selected = of_action(experiences, model.action)
    failures = logged_failures(selected.rows, model)
    if given is not None:
        diagnosed, falsifying = given(failures)
    else:
        diagnosed, falsifying = diagnoses_to_correct(
            model, failures, alpha, correction.method, seed, execution
        )
    corrections = correct_logged(
        model, failures, diagnosed, falsifying, correction, seed, execution
    )
    return Corrected(failures, diagnosed, falsifying, corrections, selected.left_out)


@dataclass(frozen=True)
class Retrained:
    """A model whose F was refitted, and the rows it was refitted with."""

    model: ExecutionModel
    failed: Experiences  # the real failures that synthetic experiences correct, as 0
    synthetic: Experiences  # their corrections, as 1


def retrain(
    model: ExecutionModel,
    experiences: Experiences,
    only_corrections: bool = False,
    learned_from: Callable[[Sequence[str]], bool] = lambda sources: True,
    execution: Execution = HERE,
) -> Retrained:
    """``retrain``: F refitted with the corrected failures as 0 and their corrections as 1.

    ``learned_from(sources)``: whether the model's F already counts the experiences of these
    files (a sparse F keeps no rows, so it cannot tell; an exact F skips known rows itself).
    """
    rows = of_action(experiences, model.action).rows
    synthetic = rows.take(rows.synthetic)
    if len(synthetic) == 0:
        others = experiences.take(experiences.synthetic)
        if len(others):  # corrections, but of another action than the model's
            actions = ", ".join(sorted(set(others.action.tolist())))
            raise DataError(
                str(others.source[0]),
                f"synthetic experiences of {actions}, not of {model.action} (the model's action)",
            )
        source = str(rows.source[0]) if len(rows) else None
        raise DataError(source, "no synthetic experiences (write them with `correct`)")
    failed = rows.take(
        corrected_failures(rows.failed, rows.synthetic, rows.episode_id, rows.source_episode_id)
    )
    known = learned_from(sorted({str(s) for s in failed.source}))
    failed_params, failed_half = parameters_of(model.library, failed)
    synthetic_params, synthetic_half = parameters_of(model.library, synthetic)
    halves = {"failed_half_sizes": failed_half, "synthetic_half_sizes": synthetic_half}
    work = retrain_work(model, failed_params, synthetic_params, only_corrections, known, **halves)
    with execution.progress("Refitting the success model", work) as advance:
        try:
            refitted = retrain_model(
                model, failed_params, synthetic_params, only_corrections, advance, known, **halves
            )
        except ValueError as error:
            raise DataError(None, f"cannot refit the success model: {error}") from None
    return Retrained(refitted, failed, synthetic)


# --------------------------------------------------------------------------------------------
# run: the nightly job
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Nightly:
    """What ``run`` computed: the model (learned or given), the diagnoses, the corrections and
    the retrained model; with a model to verify against, the gate's verdict and the attempts
    held out for it."""

    model: ExecutionModel
    diagnosed: Diagnosed
    corrected: Corrected
    retrained: ExecutionModel
    learned: Learned | None = None  # None when the model was given
    verdict: Verdict | None = None
    held_out: int = 0  # attempts held out of learning and retraining for the verdict


#: Share of the night's attempts that ``run --verify-against`` holds out of learning and
#: retraining, to verify the retrained model on attempts it has not seen.
VERIFY_HOLDOUT = 0.2


def held_out_keys(experiences: Experiences, share: float, seed: int) -> frozenset[str]:
    """The stream keys of a seeded ``share`` of the attempts (an attempt read twice is held out
    or kept as one), at least one when there are two or more, never all."""
    unique = sorted(set(stream_keys(experiences)))
    count = min(len(unique) - 1, max(1, round(share * len(unique))))
    rng = np.random.default_rng((seed, 0x4B1D))  # a stream of its own, not the search's
    return frozenset(unique[i] for i in rng.permutation(len(unique))[: max(count, 0)])


def rows_with_keys(rows: Experiences, keys: frozenset[str]) -> np.ndarray:
    """``(len(rows),)`` bool: the rows whose stream key is one of ``keys``."""
    return np.fromiter((key in keys for key in stream_keys(rows)), dtype=bool, count=len(rows))


def nightly(
    experiences: Experiences,
    library: RelationLibrary,
    model: ExecutionModel | None = None,
    preconditions: Mapping[str, PreconditionSet] | None = None,
    seed: int = 0,
    learned_from: Callable[[Sequence[str]], bool] = lambda sources: True,
    execution: Execution = HERE,
    verify_against: ExecutionModel | None = None,
    thresholds: GateThresholds | None = None,
) -> Nightly:
    """Learn (unless ``model`` is given), diagnose with the paper's search, correct by the
    middle of R the relations found in a fifth of the runs or more, and refit F.

    With ``verify_against`` (the model on the robot), :data:`VERIFY_HOLDOUT` of the attempts
    are held out of learning and retraining; every failure is still diagnosed and corrected,
    and the retrained model is verified against ``verify_against`` on the held-out attempts.
    """
    training, held_keys = experiences, frozenset()
    if verify_against is not None:  # stream keys are a pass over every row: only when asked
        held_keys = held_out_keys(experiences, VERIFY_HOLDOUT, seed)
        held = rows_with_keys(experiences, held_keys)
        if not held.any():  # too few attempts for the seeded share to hold one
            raise DataError(
                None,
                f"no attempt fell in the seeded {VERIFY_HOLDOUT:.0%} held out to verify on "
                f"(the logs hold {len(experiences)}): too few to verify",
            )
        training = experiences.take(~held)
    learned = None
    if model is None:
        learned = learn(training, library, preconditions, execution)
        model = learned.model
    found = diagnose(model, experiences, PAPER_SEARCH, seed, execution)
    moved = found.diagnoses.relations | (found.diagnoses.support > CORRECTION_ALPHA)
    failures = found.failures
    corrections = correct_logged(
        model, failures, moved, found.diagnoses.falsifying, None, seed, execution
    )
    corrected = Corrected(failures, moved, found.diagnoses.falsifying, corrections, found.left_out)
    ok = corrections.ok
    if verify_against is not None:  # the held-out failures teach the retrained model nothing
        ok = ok & ~rows_with_keys(failures.failures, held_keys)
    # A model learned here counts these failures already; a given one may not (a sparse F).
    known = learned is not None or learned_from(sorted({str(s) for s in failures.failures.source}))
    retrained = retrain_model(
        model,
        failures.params[ok],
        corrections.corrected[ok],
        failures_learned=known,
        failed_half_sizes=failures.half_sizes[ok],
        synthetic_half_sizes=failures.half_sizes[ok],  # a correction is on its failure's box
    )
    if verify_against is None:
        return Nightly(model, found, corrected, retrained, learned)
    checked = experiences.take(held)
    verdict = verify(retrained, verify_against, checked, thresholds, None, execution)
    return Nightly(model, found, corrected, retrained, learned, verdict, int(held.sum()))


# --------------------------------------------------------------------------------------------
# simulate
# --------------------------------------------------------------------------------------------


def simulated_session(
    action: str,
    episodes: int,
    seed: int,
    objects_seed: int | None,
    model: ExecutionModel | None,
    start_ns: int,
    prefix: str,
) -> tuple[Experiences, list]:
    """``simulate``: a session of the simulated world of ``action`` (the drawer handle, the
    object grasp or the pull), with the random policy or ``model``'s proposals; returns its
    experiences (one attempt every 30 s from ``start_ns``) and, for the handle world, the other
    detected boxes of each attempt (the recording's clutter)."""
    period = 30 * 10**9
    if model is not None and model.action != action:
        raise DataError(
            None, f"the policy is a model of {model.action}, not of the simulated {action} world"
        )
    if action == "grasp_handle":
        from . import world
        from .experiences import simulated_experiences

        def policy(boxes, rng):
            return propose_grasps(model, boxes, rng)

        session = world.simulate_session(
            episodes, seed, objects_seed, None if model is None else policy
        )
        outcomes = session.outcomes
        rows = simulated_experiences(
            session.handles.detected_boxes,
            session.commanded,
            outcomes.success,
            outcomes.failure_relations,
            start_ns=start_ns,
            period_ns=period,
            prefix=prefix,
        ).take(session.proposed)
        others = [o for o, kept in zip(session.others, session.proposed, strict=True) if kept]
        return rows, others
    if action not in ("grasp_object", "pull"):
        raise DataError(None, f"no simulated world for the {action} action")
    if model is not None and action != "grasp_object":
        raise DataError(None, f"the simulated {action} world runs the random policy only")
    if action == "grasp_object":
        from . import world_object as simulated

        def object_policy(boxes, yaw, rng):
            detected = _detected(boxes, {"object_yaw": np.asarray(yaw, dtype=float)}, action)
            gripper, extra, accepted = _proposed(model, detected, rng)
            return gripper, extra["gripper_yaw"], accepted

        policy = None if model is None else object_policy
        session = simulated.simulate_session(episodes, seed, objects_seed, policy)
    else:
        from . import world_pull as simulated

        session = simulated.simulate_session(episodes, seed, objects_seed)
    return simulated.session_experiences(session, start_ns, period, prefix), []


def _detected(boxes: np.ndarray, extra: Mapping[str, np.ndarray], action: str) -> Experiences:
    """Detected objects as experiences without a grasp or an outcome (what a policy sees)."""
    n = len(boxes)
    nothing = np.zeros(n, dtype=bool)
    return Experiences(
        episode_id=np.array([f"detected-{i}" for i in range(n)], dtype=object),
        stamp=np.zeros(n, dtype="datetime64[ns]"),
        action=np.full(n, action, dtype=object),
        object_type=np.full(n, "", dtype=object),
        gripper=np.zeros((n, 3)),
        boxes=np.asarray(boxes, dtype=float),
        success=nothing,
        labelled=nothing,
        mode=np.full(n, "", dtype=object),
        failure_relations=(None,) * n,
        synthetic=nothing,
        source_episode_id=np.full(n, None, dtype=object),
        source=np.full(n, "", dtype=object),
        extra=dict(extra),
    )


# --------------------------------------------------------------------------------------------
# predict, sample
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Scores:
    """F, its predictive std and whether the preconditions hold, for each experience."""

    experiences: Experiences
    success: np.ndarray  # (N,) F
    spread: np.ndarray  # (N,) the GP's predictive standard deviation
    holds: np.ndarray  # (N,) bool
    auc: float | None  # of F against the known real outcomes; None without both outcomes
    left_out: Mapping[str, int] = field(default_factory=dict)


def score(model: ExecutionModel, experiences: Experiences, execution: Execution = HERE) -> Scores:
    """``predict``: every experience of the model's action scored by F and R."""
    selected = of_action(experiences, model.action)
    rows = selected.rows
    params, half_sizes = parameters_of(model.library, rows)
    modes = modes_of(model.library, rows)
    required, expected = precondition_masks(model, modes, rows.source)
    values = model.library.evaluate(params, half_sizes, model.thresholds)
    holds = ~np.any(required & (values != expected), axis=1)
    success, spread = predict_in_chunks(execution, model.success_model, params, half_sizes)
    return Scores(rows, success, spread, holds, _auc(success, rows), selected.left_out)


def _auc(scores: np.ndarray, experiences: Experiences) -> float | None:
    """Area under the ROC curve of F against the known real outcomes (None without both)."""
    known = experiences.labelled & ~experiences.synthetic
    labels = experiences.success[known]
    if len(np.unique(labels)) < 2:
        return None
    from sklearn.metrics import roc_auc_score

    return float(roc_auc_score(labels, np.asarray(scores)[known]))


def sample(
    model: ExecutionModel, handles: Experiences, seed: int
) -> tuple[np.ndarray, dict[str, np.ndarray], np.ndarray]:
    """``sample``: what the model proposes for the handles' detected objects, from ``seed``:
    the gripper ``(N, 3)``, the action's other columns (an angle's gripper column, a scalar's)
    and accepted ``(N,)``. The preconditions are those of each handle's mode."""
    return _proposed(model, handles, np.random.default_rng(seed))


def _proposed(
    model: ExecutionModel, handles: Experiences, rng: np.random.Generator
) -> tuple[np.ndarray, dict[str, np.ndarray], np.ndarray]:
    """:func:`sample`'s proposals, from ``rng``."""
    library = model.library
    if library.positions_only:
        commanded, accepted = propose_grasps(model, handles.boxes, rng, modes=handles.mode)
        return commanded, {}, accepted
    from .relations import half_sizes_of
    from .sampling import sample_parameters

    halves = half_sizes_of(handles.boxes)
    zeros = np.zeros(len(handles))
    half = np.stack(
        [halves[:, p.axis] if p.kind == "position" else zeros for p in library.parameters], axis=1
    )
    try:
        modes = modes_of(library, handles)
        # The columns the proposals are written from (an angle's object column), checked
        # before any draw; the values are made again from the proposals below.
        library.raw_of(np.zeros((len(handles), library.n_parameters)), handles)
    except KeyError as error:
        source = str(handles.source[0]) if len(handles) else None
        raise DataError(
            source, f"cannot propose {model.action} parameters: {error.args[0]}"
        ) from None
    required, expected = precondition_masks(model, modes)
    try:
        proposals = sample_parameters(
            library, model.success_model, half, model.thresholds, required, expected, rng
        )
    except ValueError as error:
        raise DataError(None, f"cannot sample from the model: {error}") from None
    gripper, extra = library.raw_of(np.nan_to_num(proposals.params), handles)
    return gripper, extra, proposals.accepted


def propose_grasps(
    model: ExecutionModel,
    boxes: np.ndarray,
    rng: np.random.Generator,
    modes: Sequence[str] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Grasps the model proposes for detected boxes: absolute ``(N, 3)`` and accepted ``(N,)``."""
    from .sampling import sample_parameters

    library = model.library
    if not library.positions_only or sorted(library.axes) != [0, 1, 2]:
        raise DataError(
            None,
            "proposals are drawn for actions of a position along each of x, y and z only, "
            f"not {model.action}",
        )
    half = library.box_half_sizes(boxes)  # in the library's order of the axes
    modes = [DEFAULT_MODE] * len(boxes) if modes is None else list(modes)
    required, expected = precondition_masks(model, modes)
    try:
        proposals = sample_parameters(
            library, model.success_model, half, model.thresholds, required, expected, rng
        )
    except ValueError as error:
        raise DataError(None, f"cannot sample from the model: {error}") from None
    grasps = np.empty((len(boxes), 3))
    grasps[:, list(library.axes)] = library.box_absolute(proposals.params, boxes)
    return grasps, proposals.accepted


# --------------------------------------------------------------------------------------------
# sweep, tune: the search against annotated failures
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Annotated:
    """The annotated failures of the model's action and their truth ``(F, n_relations)``."""

    failures: LoggedFailures
    truth: np.ndarray


def annotated(model: ExecutionModel, experiences: Experiences) -> Annotated:
    selected = of_action(experiences, model.action)
    failures, truth = annotated_failures(logged_failures(selected.rows, model), model.library)
    return Annotated(failures, truth)


def sweep(
    model: ExecutionModel,
    experiences: Experiences,
    options: SearchOptions,
    parameter: str,
    values: Sequence[float],
    repeats: int,
    seed: int,
    execution: Execution = HERE,
):
    """The paper's Fig. 3: the annotated failures diagnosed ``repeats`` times per value of
    ``parameter``; returns the annotated failures and the sweep's rows."""
    from .diagnosis import diagnose_failures
    from .search_tuning import sweep as sweep_diagnoses
    from .search_tuning import sweep_values

    chosen = sweep_values(parameter, values)
    base = search_settings(model, options)
    data = annotated(model, experiences)
    with execution.progress("Sweeping", len(chosen) * repeats) as advance:

        def diagnose_at(search: SearchParams, run_seed: int) -> np.ndarray:
            streams = data.failures.streams(run_seed, "diagnosis")
            found = diagnose_failures(data.failures.batch, search, streams)
            advance(1)
            return found.relations

        rows = sweep_diagnoses(
            diagnose_at, data.truth, base, model.sigma_anchor, parameter, chosen, repeats, seed
        )
    return data, chosen, rows


def tune(
    model: ExecutionModel,
    experiences: Experiences,
    options: SearchOptions,
    seed: int,
    min_precision: float | None,
    folds: int,
    per_parameter: bool,
    execution: Execution = HERE,
):
    """``tune``: Algorithm 1's support at every Σ of the grid (one seed for all), then Σ and α
    chosen by cross-validation; returns the annotated failures, the choice and the new model."""
    from .diagnosis import diagnose_failures
    from .model import SearchDefaults
    from .search_tuning import PER_PARAMETER_RATIOS, TUNING_RATIOS, tune_search

    base = search_settings(model, replace(options, alpha=None, sigma_ratio=1.0))
    data = annotated(model, experiences)
    n_params = len(model.sigma_anchor)
    grid = len(PER_PARAMETER_RATIOS) ** n_params if per_parameter else len(TUNING_RATIOS)
    streams = data.failures.streams(seed, "diagnosis")  # one seed for every Σ of the grid
    with execution.progress("Tuning", grid) as advance:

        def support_of(ratios: tuple[float, ...]) -> np.ndarray:
            sigma = tuple(r * a for r, a in zip(ratios, model.sigma_anchor, strict=True))
            found = diagnose_failures(data.failures.batch, replace(base, sigma=sigma), streams)
            advance(1)
            return found.support

        tuned = tune_search(
            support_of,
            data.truth,
            n_params,
            np.random.default_rng([seed, 2]),
            min_precision=min_precision,
            folds=folds,
            per_parameter=per_parameter,
        )
    sigma = tuple(r * a for r, a in zip(tuned.ratios, model.sigma_anchor, strict=True))
    new_model = replace(model, search=SearchDefaults(sigma=sigma, alpha=tuned.alpha))
    return data, tuned, new_model


__all__ = [
    "Annotated",
    "Corrected",
    "DataError",
    "Diagnosed",
    "Learned",
    "LoggedFailures",
    "Nightly",
    "OfAction",
    "PAPER_SEARCH",
    "Retrained",
    "Scores",
    "SearchOptions",
    "SettingError",
    "annotated",
    "annotated_failures",
    "annotations_of",
    "correct",
    "correct_logged",
    "diagnose",
    "diagnose_logged",
    "diagnoses_to_correct",
    "learn",
    "library_of",
    "logged_failures",
    "nightly",
    "of_action",
    "precondition_masks",
    "propose_grasps",
    "relation_names",
    "retrain",
    "score",
    "simulated_session",
    "search_settings",
    "sweep",
    "tune",
]


def evaluate(
    experiences: Experiences,
    library: RelationLibrary,
    episode_ids: Sequence[str],
    relations: Sequence[Sequence[str]],
) -> Evaluation:
    """``evaluate``: the diagnosed ``relations`` of each episode against the annotations of
    the logged ``experiences`` (the paper's accounting); logs without annotated failures are a
    DataError naming the first file."""
    from .evaluation import evaluate_diagnoses

    annotated = annotations_of(experiences)
    if not annotated:
        source = str(experiences.source[0]) if len(experiences) else None
        raise DataError(source, "no annotated failures (failure_relations) in the truth logs")
    found = dict(zip(episode_ids, relations, strict=True))
    return evaluate_diagnoses(annotated, found, library)


# --------------------------------------------------------------------------------------------
# verify: the promotion gate
# --------------------------------------------------------------------------------------------

#: Attempts of the simulated closed loop ``verify --world`` runs for each model.
CLOSED_LOOP_EPISODES = 1000


def closed_loop_success(
    model: ExecutionModel, seed: int, episodes: int = CLOSED_LOOP_EPISODES
) -> float:
    """Share of the grasps ``model`` proposes that succeed in the simulated world of its action
    (``simulate --policy``), on the handles of ``seed``."""
    rows, _ = simulated_session(model.action, episodes, seed, None, model, 0, "verify")
    return float(rows.success.mean()) if len(rows) else 0.0


def verify(
    new: ExecutionModel,
    current: ExecutionModel,
    experiences: Experiences,
    thresholds: GateThresholds | None = None,
    world_seed: int | None = None,
    execution: Execution = HERE,
) -> Verdict:
    """``verify``: the gate's verdict on promoting ``new`` over ``current``, from held-out
    ``experiences`` (the caller has left out those either model was trained on); with
    ``world_seed``, the simulated closed loop of both models too."""
    from .verification import (
        check_comparable,
        gate_reasons,
        held_out_scores,
        lost_preconditions,
        precondition_changes,
        rejected,
    )

    thresholds = GateThresholds() if thresholds is None else thresholds
    check_comparable(new.action, current.action)
    rows = of_action(experiences, new.action).rows
    known = np.flatnonzero(rows.labelled & ~rows.synthetic)
    if len(known) == 0:
        raise DataError(None, f"no recorded {new.action} attempt with an outcome to verify on")
    rows = rows.take(known)
    by_new, by_current = score(new, rows, execution), score(current, rows, execution)
    outcome = rows.success.astype(bool)
    new_scores = held_out_scores(by_new.success, by_new.holds, outcome)
    current_scores = held_out_scores(by_current.success, by_current.holds, outcome)
    new_sets = {mode: dict(s.values) for mode, s in new.preconditions.items()}
    current_sets = {mode: dict(s.values) for mode, s in current.preconditions.items()}
    params, half_sizes = parameters_of(current.library, rows)
    values = current.library.evaluate(params, half_sizes, current.thresholds)
    names = [relation.name for relation in current.library.relations]
    modes = modes_of(current.library, rows)
    lost = lost_preconditions(new_sets, current_sets, names, values, modes, outcome)
    newly = rejected(by_new.success, by_new.holds) & ~rejected(by_current.success, by_current.holds)
    newly_rejected = float(newly[outcome].mean()) if outcome.any() else float("nan")
    loop = None
    if world_seed is not None:
        loop = (closed_loop_success(new, world_seed), closed_loop_success(current, world_seed))
    return Verdict(
        new=new_scores,
        current=current_scores,
        attempts=len(rows),
        successes=int(outcome.sum()),
        newly_rejected=newly_rejected,
        changes=precondition_changes(new_sets, current_sets),
        lost=lost,
        closed_loop=loop,
        reasons=gate_reasons(new_scores, current_scores, newly_rejected, lost, loop, thresholds),
    )
