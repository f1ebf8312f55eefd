"""Request and response bodies of the API (Pydantic), kept apart from the ORM models in ``app.db.models``.

Field names are the API contract: scripts and the dashboard rely on them.
"""

from __future__ import annotations

import datetime as dt
import re
from collections.abc import Callable
from typing import TYPE_CHECKING, Annotated, Any, Literal, Self, Union

from pydantic import (
    AliasChoices,
    BaseModel,
    ConfigDict,
    Field,
    ValidationInfo,
    create_model,
    field_validator,
    model_validator,
)

import core
from app.config import MAX_DELAY, MAX_HELPERS, MAX_SEED, MAX_TOTAL_STEPS
from app.db.models import ACTIVE_STATUSES
from app.run_summary import broken_helpers, eta_seconds, helper_nonfinite_fractions, planned_steps

RunStatus = Literal["queued", "running", "finished", "failed", "cancelled", "interrupted"]

HELPER_NAME_PATTERN = re.compile(r"^[A-Za-z_][A-Za-z0-9_.\-]{0,63}$")
"""Helper names become metric-key suffixes (``shaping/helper_weight_mean/<name>``): no ``/``, no spaces."""
MAX_TAGS = 32
MAX_TAG_LENGTH = 64
MAX_NOTES_LENGTH = 10_000

TAG_SPACE = " \t\n\r\f\v"
"""What is stripped from a tag's ends (ASCII only, so that the schema's pattern says exactly the same)."""
# The validators below refuse these with messages that say why; the schema states the same rules, so that
# a client (or a fuzzer) knows them before it asks.
Tag = Annotated[
    str,
    Field(
        json_schema_extra={
            "minLength": 1,
            "maxLength": MAX_TAG_LENGTH,
            "pattern": r"^[^\x00]*[^\x00 \t\n\r\f\v][^\x00]*$",
        }
    ),
]
"""A label: up to MAX_TAG_LENGTH characters, not only spaces, no NUL (stored stripped)."""
Text = Annotated[str, Field(json_schema_extra={"pattern": r"^[^\x00]*$"})]
"""Free text without NUL, which PostgreSQL's text cannot store."""


class ErrorItem(BaseModel):
    """One problem of a refused request (FastAPI's own validation errors have this shape too)."""

    model_config = ConfigDict(extra="allow")

    loc: list[str | int]
    """Where: ``["body", "helpers", 0, "expression"]``, ``["query", "offset"]``."""
    msg: str
    type: str
    position: int | None = None
    """Helper expressions: 0-based offset of the first offending character."""
    end_position: int | None = None
    """Helper expressions: 0-based offset just past the offending part."""
    helper_index: int | None = None
    helper_name: str | None = None
    valid: list[str] | None = None
    """Unknown names (hyperparameters, grid axes): the names that are valid there."""


class ValidationErrorBody(BaseModel):
    """422: nothing was stored; ``detail`` lists every problem found."""

    detail: list[ErrorItem] | str


class ErrorMessage(BaseModel):
    """Any other error: ``detail`` says what went wrong."""

    detail: str


MAX_EVALUATE_SAMPLES = 10_000


class Message(BaseModel):
    detail: str


# --- envs, methods, presets ------------------------------------------------------------------------------


class EnvVariablePublic(BaseModel):
    name: str
    index: int
    description: str


class EnvBuiltinVariablePublic(BaseModel):
    """One of the expression language's own variables (``obs``, ``next_obs``, ``action``, ``t``, ``done``)."""

    name: str
    width: int | None
    """None: one number per step (``t``, ``done``, a discrete ``action``: its index); n: a vector of n."""
    description: str
    """What it is on this env, in words, e.g. "the index of the action taken (0 or 1), one number per
    step; action[0] is the same number"."""


class EnvViewerPublic(BaseModel):
    """How the 3D viewer shows a rollout of this env, known before any rollout starts."""

    scene: Literal["mujoco", "cartpole", "frames"] | None
    """``mujoco``: the env's MuJoCo model posed per frame; ``cartpole``: a cart and pole drawn from CartPole's
    state; ``frames``: images from the env's own renderer; None: no 3D view (rollouts are refused)."""
    reason: str
    """What the scene is, or why there is none."""


class EnvPublic(BaseModel):
    id: str
    action_kind: Literal["discrete", "continuous"]
    obs_dim: int
    action_dim: int
    num_actions: int | None
    action_low: list[float] | None
    action_high: list[float] | None
    max_episode_steps: int | None
    variables: list[EnvVariablePublic]
    builtin_variables: list[EnvBuiltinVariablePublic]
    """``obs``, ``next_obs``, ``action``, ``t`` and ``done`` as helper expressions see them on this env."""
    viewer: EnvViewerPublic


class EnvsPublic(BaseModel):
    data: list[EnvPublic]
    count: int


class EnvIdsPublic(BaseModel):
    """Every environment id registered with Gymnasium here; ``GET /api/envs/{id}`` describes one."""

    data: list[str]
    """RewardLab's listed environments first, then every other registered id (sorted)."""
    listed: list[str]
    """The environments RewardLab lists and tests (``GET /api/envs`` describes them)."""
    count: int


class HelperFunctionPublic(BaseModel):
    name: str
    signature: str
    description: str


class HelperFunctionsPublic(BaseModel):
    data: list[HelperFunctionPublic]
    count: int


class HyperparameterPublic(BaseModel):
    name: str
    default: Any
    type: str
    doc: str
    group: str
    """``ppo`` for PPO's hyperparameters, the method id for the method's own."""
    choices: list[Any] | None = None
    """The allowed values of a Literal-typed hyperparameter (solver, mode, ...); None for free values."""


class MethodPublic(BaseModel):
    id: str
    description: str
    uses_helpers: bool
    hyperparameters: list[HyperparameterPublic]


class MethodsPublic(BaseModel):
    data: list[MethodPublic]
    count: int


# --- helper rewards ---------------------------------------------------------------------------------------


class HelperRewardValidate(BaseModel):
    model_config = ConfigDict(extra="forbid")

    env: str
    expression: str


class HelperRewardValidation(BaseModel):
    valid: Literal[True] = True
    env: str
    expression: str


class TransitionSample(BaseModel):
    """One transition to evaluate a helper on; ``action`` is a number for a discrete or 1-d action."""

    model_config = ConfigDict(extra="forbid")

    obs: list[float]
    action: float | list[float]
    next_obs: list[float]
    t: float = 0.0
    """Step index within the episode."""
    done: bool = False
    """Whether the episode ended at this step."""


class HelperRewardEvaluate(BaseModel):
    model_config = ConfigDict(extra="forbid")

    env: str
    expression: str
    samples: list[TransitionSample] = Field(min_length=1, max_length=MAX_EVALUATE_SAMPLES)
    seed: int = Field(default=0, ge=0, le=MAX_SEED)
    """Seed of ``rand()``."""


class EnvSamplesPublic(BaseModel):
    env: str
    seed: int
    samples: list[TransitionSample]
    count: int


class HelperRewardValues(BaseModel):
    values: list[float]
    """One value per sample, exactly what training would use: non-finite values are 0, the rest clipped."""
    num_nonfinite: int
    num_clipped: int
    broken: bool
    """NaN or infinite on more than ``core.HELPER_WARNING_FRACTION`` of these samples: a run with it would
    be announced as broken (or fail, with ``strict_helpers``)."""


# --- runs -------------------------------------------------------------------------------------------------


class HelperIn(BaseModel):
    model_config = ConfigDict(extra="forbid")

    name: str
    expression: str


class HelperPublic(BaseModel):
    name: str
    expression: str


def _without_nul(text: str | None) -> str | None:
    """``text``, refused if it holds a NUL character: PostgreSQL's text cannot store one (SQLite's can)."""
    if text is not None and "\x00" in text:
        raise ValueError("text must not contain the NUL character (U+0000)")
    return text


def _clean_tags(tags: list[str]) -> list[str]:
    cleaned: list[str] = []
    for tag in tags:
        tag = tag.strip(TAG_SPACE)
        if not tag:
            raise ValueError("tags must not be empty")
        if len(tag) > MAX_TAG_LENGTH:
            raise ValueError(f"tags are at most {MAX_TAG_LENGTH} characters, got {len(tag)}")
        _without_nul(tag)
        if tag not in cleaned:
            cleaned.append(tag)
    return cleaned


Device = Annotated[
    str,
    Field(
        pattern=core.DEVICE_PATTERN.pattern,
        description="Where the run computes: ``auto`` (a CUDA GPU when its worker sees one, else the CPU; "
        "a Ray run that reserved a GPU sees it), ``cpu``, ``cuda`` or ``cuda:N``.",
    ),
]


class RunCreate(BaseModel):
    """A run to train. ``config`` holds flat hyperparameters (see ``GET /api/methods``), only those to change."""

    model_config = ConfigDict(extra="forbid")

    env: str
    method: str
    helpers: list[HelperIn] = Field(default_factory=list, max_length=MAX_HELPERS)
    total_steps: int = Field(default=100_000, ge=1, le=MAX_TOTAL_STEPS)
    seed: int = Field(default=1, ge=0, le=MAX_SEED)
    delay: int = Field(default=0, ge=0, le=MAX_DELAY)
    config: dict[str, Any] = Field(default_factory=dict)
    device: Device = "auto"
    strict_helpers: bool = Field(
        default=False,
        description="Fail the run at the first step where a helper is NaN or infinite (by default such "
        "values become 0 and are counted).",
    )
    tags: list[Tag] = Field(default_factory=list, max_length=MAX_TAGS)
    notes: Text = Field(default="", max_length=MAX_NOTES_LENGTH)

    @field_validator("tags")
    @classmethod
    def _tags(cls, tags: list[str]) -> list[str]:
        return _clean_tags(tags)

    _notes = field_validator("notes")(_without_nul)


class RunUpdate(BaseModel):
    """Fields to change; omitted ones stay as they are."""

    model_config = ConfigDict(extra="forbid")

    tags: list[Tag] | None = Field(default=None, max_length=MAX_TAGS)
    notes: Text | None = Field(default=None, max_length=MAX_NOTES_LENGTH)

    @field_validator("tags")
    @classmethod
    def _tags(cls, tags: list[str] | None) -> list[str] | None:
        return None if tags is None else _clean_tags(tags)

    _notes = field_validator("notes")(_without_nul)


class RunSummary(BaseModel):
    latest_return: float | None = None
    """Mean primary return of the episodes that ended in the latest iteration."""
    final_return: float | None = None
    """Mean primary return of the last 20 episodes, once the run finished."""
    episodes: int = 0
    steps_per_second: float | None = None
    elapsed_seconds: float | None = None
    helper_nonfinite: dict[str, int] = Field(default_factory=dict)
    """Per helper: steps whose value was NaN or inf and was replaced by 0, over the whole run."""
    helper_nonfinite_fraction: dict[str, float] = Field(default_factory=dict)
    """Per helper: that count as a fraction of the run's env steps so far."""


class _ResolvedConfigBase(BaseModel):
    """Every setting of a run (``core.TrainConfig``), each hyperparameter resolved to the value it trains
    with. ``rewardlab train --config`` trains it again from the run folder's ``config.yaml``."""

    env_id: str
    total_steps: int
    seed: int
    delay: int
    helpers: list[HelperPublic]
    ppo: core.PPOConfig
    device: str
    """As asked for (``auto`` included); ``provenance.device`` says what it ran on."""
    torch_threads: int
    run_dir: str | None = None
    checkpoint_every_steps: int = 0
    strict_helpers: bool = False
    """Fail the run when a helper is non-finite on more than ``core.HELPER_WARNING_FRACTION`` of steps."""


def _resolved_config_model(spec: core.MethodSpec) -> type[_ResolvedConfigBase]:
    method_config: Any = (spec.config_cls, ...) if spec.config_cls else (None, None)
    name = "".join(part.capitalize() for part in spec.id.split("_"))
    method: Any = (Literal[spec.id], ...)
    return create_model(
        f"{name}ResolvedConfig",
        __base__=_ResolvedConfigBase,
        method=method,
        method_config=method_config,
    )


if TYPE_CHECKING:  # a union built at import from core.METHODS: mypy sees the common base
    ResolvedConfig = _ResolvedConfigBase
else:
    ResolvedConfig = Annotated[
        Union[tuple(_resolved_config_model(spec) for spec in core.METHODS.values())],  # noqa: UP007
        Field(discriminator="method"),
    ]
"""A run's whole config: a union of one model per method, told apart by ``method``."""


class Provenance(BaseModel):
    """What trained a run: set by its worker when training starts."""

    versions: dict[str, str]
    """rewardlab, Python, torch, gymnasium, mujoco, numpy."""
    git_commit: str | None
    """RewardLab's commit when it runs from a git checkout (``+dirty`` with uncommitted changes)."""
    device: str
    """What it computed on: ``cpu`` or ``cuda:0 (<GPU name>)``."""
    torch_cuda: str | None
    """The CUDA version torch was built for (None for a CPU build)."""


# Built with RunPublic.model_validate(run, from_attributes=True) from a stored app.db.models.Run. The fields
# from planned_steps on, summary.helper_nonfinite_fraction and worker_pid outside "running" follow from the
# others: _derive computes them, whatever the input said. (Not a docstring: that would become the schema's
# description in the OpenAPI document.)
class RunPublic(BaseModel):
    id: int
    status: RunStatus
    source: Literal["api", "cli"]
    env: str
    method: str
    helpers: list[HelperPublic]
    total_steps: int
    env_steps: int
    iteration: int
    seed: int
    delay: int
    config: dict[str, Any]
    tags: list[str] = Field(validation_alias=AliasChoices("tag_names", "tags"))
    """The tag names, in the order the user gave them (a stored run's ``tag_names``)."""
    notes: str
    created_at: dt.datetime
    started_at: dt.datetime | None
    finished_at: dt.datetime | None
    heartbeat_at: dt.datetime | None
    error: str | None
    worker_pid: int | None
    """The training process while the run is running; null otherwise."""
    cancel_requested: bool
    run_dir: str | None
    summary: RunSummary
    sweep_id: int | None = None
    """The sweep the run belongs to, if any."""
    sweep_point: dict[str, Any] | None = None
    """Its point of the sweep's grid: axis -> value label (``{"method": "ppo", "seed": 2}``)."""
    resumes: int = 0
    """How many times the run was resumed after an interruption (``POST /api/runs/{id}/resume``)."""
    resolved_config: ResolvedConfig | None = None
    """Every setting the run trains with, built once when it was accepted (null for runs stored before
    RewardLab kept it); ``config`` holds only what the request changed."""
    provenance: Provenance | None = None
    """Versions, git commit and device of the worker that trained it (null until it starts)."""
    planned_steps: int | None = None
    """The env steps it trains: ``total_steps`` rounded up to whole rollouts (``num_envs * num_steps``)."""
    eta_seconds: float | None = None
    """While it runs: the seconds left at its current speed (null before its first iteration)."""
    broken_helpers: list[str] = Field(default_factory=list)
    """Helpers NaN or infinite on more than ``core.HELPER_WARNING_FRACTION`` of the run's steps so far."""
    warnings: list[str] = Field(default_factory=list)
    """What the designer should know about the run, in words: a helper NaN or infinite on more than 1% of
    its steps (those values became 0, so the helper is not the one that was written)."""

    @field_validator("helpers", "config", "summary", "resumes", mode="before")
    @classmethod
    def _stored_null_as_empty(cls, value: Any, info: ValidationInfo) -> Any:
        # A JSON column's NOT NULL lets JSON's own null through, and resumes predates its default.
        empty: dict[str | None, Callable[[], Any]] = {
            "helpers": list,
            "config": dict,
            "summary": dict,
            "resumes": int,
        }
        return empty[info.field_name]() if value is None else value

    @model_validator(mode="after")
    def _derive(self) -> Self:
        fractions = helper_nonfinite_fractions(self.summary.helper_nonfinite, self.env_steps)
        self.summary.helper_nonfinite_fraction = fractions
        if self.status != "running":
            self.worker_pid = None
        if self.resolved_config is not None:
            ppo = self.resolved_config.ppo
            self.planned_steps = planned_steps(
                self.total_steps, num_envs=ppo.num_envs, num_steps=ppo.num_steps
            )
        else:
            self.planned_steps = None
        self.eta_seconds = eta_seconds(
            running=self.status == "running",
            env_steps=self.env_steps,
            target_steps=self.planned_steps or self.total_steps,
            steps_per_second=self.summary.steps_per_second,
        )
        self.broken_helpers = broken_helpers(fractions)
        so_far = " so far" if self.status in ACTIVE_STATUSES else ""
        self.warnings = [
            f"helper {name!r} was NaN or infinite on {fractions[name]:.0%} of the steps{so_far}; "
            "those values became 0, so it is not the reward that was written (strict_helpers fails "
            "such a run instead)"
            for name in self.broken_helpers
        ]
        return self


class RunEstimate(BaseModel):
    """How long a run would take here, from the speed of this service's earlier finished runs."""

    planned_steps: int
    """``total_steps`` rounded up to whole rollouts: what it trains."""
    steps_per_second: float | None
    """The median speed of the runs it is based on (null when there are none)."""
    seconds: float | None
    """The estimated duration (null without a basis)."""
    basis: str
    """Which runs the speed comes from, in words."""


class RunsPublic(BaseModel):
    data: list[RunPublic]
    count: int
    """Runs matching the filters (before limit/offset)."""


# --- metrics ----------------------------------------------------------------------------------------------


class MetricSeries(BaseModel):
    steps: list[int]
    values: list[float]
    points: int | None = None
    """How many points the series has at full resolution, when ``max_points`` reduced it; else null."""
    final: float | None = None
    """With ``final_points``: the mean of the series' last ``final_points`` values, at full resolution."""
    area: float | None = None
    """With ``final_points``: the area under the series (trapezoidal, at full resolution) divided by the steps
    it spans, i.e. its average over training (one point: its value)."""


class MetricsPublic(BaseModel):
    series: dict[str, MetricSeries]
    """Metric key -> points in step order. ``episode/return`` and ``episode/length`` have one point per
    finished episode (steps = the run's env steps when it ended); every other key one point per iteration."""
    last_step: int | None
    """The largest step returned: pass it as ``after`` to get only newer points next time."""


class HelperVerdictPublic(BaseModel):
    """What the learner concluded about a helper so far: keep, fade or flip (``core.helper_verdict``)."""

    model_config = ConfigDict(from_attributes=True)

    verdict: Literal["keep", "fade", "flip"]
    weight: float
    """z̄: the mean z over the last quarter of the outer steps."""
    interval: tuple[float, float]
    """95% bootstrap interval of z̄ (over iterations and states)."""
    confidence: float
    """Fraction of bootstrap replicates of z̄ in the verdict's band."""
    window_start_step: int
    iterations: int


class HelperWeightSeries(BaseModel):
    name: str
    steps: list[int]
    mean: list[float | None]
    std: list[float | None]
    p10: list[float | None]
    p90: list[float | None]
    flipped_fraction: list[float | None]
    verdict: HelperVerdictPublic | None
    """None until two outer steps were logged, and for methods with fixed weights."""


class VerdictBands(BaseModel):
    """The verdict's rule: keep at z̄ ≥ keep_at_least, flip at z̄ ≤ flip_at_most, fade in between."""

    keep_at_least: float
    flip_at_most: float
    window_fraction: float
    """The verdict reads this last fraction of the outer steps."""


class HelperWeightsPublic(BaseModel):
    helpers: list[HelperWeightSeries]
    bands: VerdictBands
    final: bool
    """True once the run stopped: the verdicts no longer change."""
    learns_helper_weights: bool
    fixed_helper_weight: float | None = None
    """The weight every helper keeps throughout, for a method that weights helpers without learning it
    (naive shaping: 1); null otherwise."""
    """Whether the run's method learns helper weights at all (ppo, naive, dpba and pbrs do not)."""


class HelperWeightMapPublic(BaseModel):
    """One helper's learned weight z_φ(s, a) over a grid of two observation variables, at one checkpoint.

    At each grid state s the action is the policy's own deterministic action π(s) (argmax for discrete
    actions, the Gaussian mean clipped to the box for continuous ones): z_φ(s, π(s)) is the weight the helper
    gets where the agent would act there. Every other variable is held at its median over the states one
    deterministic episode of the checkpoint's policy visited (``held``); those states are ``visited``.
    """

    run_id: int
    helper: str
    helpers: list[str]
    """The run's helpers (the page's helper selector)."""
    x: str
    """The variable along the grid's columns."""
    y: str
    """The variable along the grid's rows."""
    variables: list[str]
    """Every observation variable of the run's env (``GET /api/envs/{id}``'s ``variables``)."""
    checkpoint: int
    """Env steps of the checkpoint mapped."""
    checkpoints: list[int]
    """Env steps of every checkpoint of the run, ascending (the page's slider)."""
    x_values: list[float]
    """n ascending grid values of ``x`` (cell centres)."""
    y_values: list[float]
    """n ascending grid values of ``y``."""
    z: list[list[float]]
    """n rows of n: ``z[j][i]`` is z_φ at ``x = x_values[i]``, ``y = y_values[j]``."""
    visited: list[tuple[float, float]]
    """``(x, y)`` of each state the policy acted in during the episode, in order."""
    held: dict[str, float]
    """Every other variable, held at its median over the visited states."""
    colour_bound: float
    """The diverging colour scale runs from −colour_bound (flipped) through 0 to +colour_bound (trusted):
    max |z| over the grid, at least 1 (the weight every helper starts at)."""
    base_weight: float
    """z̄, the helper's weight at the checkpoint (what the verdict reads)."""
    state_dependent: bool
    """False when the run learns one weight per helper (``state_dependent_weights`` off): z is z̄ everywhere."""
    seed: int
    """Seed of the episode's reset."""
    episode_return: float
    """The episode's primary return."""


# --- presets ----------------------------------------------------------------------------------------------


class PresetPublic(BaseModel):
    id: str
    experiment: str
    title: str
    description: str
    run: RunCreate
    """A ready-to-submit body for ``POST /api/runs``."""


class PresetsPublic(BaseModel):
    data: list[PresetPublic]
    count: int


# --- rollouts (the 3D viewer) -----------------------------------------------------------------------------

RolloutStatus = Literal["pending", "running", "ready", "failed"]
MAX_ROLLOUT_STEPS = 10_000
"""Longest rollout a request may ask for (MuJoCo envs end at 1,000 steps anyway)."""


class RolloutCreate(BaseModel):
    """A rollout to compute: which checkpoint of the run, and the seed of the episode."""

    model_config = ConfigDict(extra="forbid")

    checkpoint: Literal["latest", "best"] | Annotated[int, Field(ge=0, le=2**31 - 1)] = "latest"
    """``latest``; ``best`` (the checkpoint whose nearest ``rollout/episode_return`` is highest); or the env
    step number of one of the run's checkpoints."""
    seed: int = Field(default=0, ge=0, le=MAX_SEED)
    """Seed of the env reset (and of sampling, when ``deterministic`` is false)."""
    max_steps: int = Field(default=1000, ge=1, le=MAX_ROLLOUT_STEPS)
    """The episode is cut after this many steps if it has not ended."""

    @field_validator("checkpoint", mode="before")
    @classmethod
    def _checkpoint(cls, value: Any) -> Any:
        if isinstance(value, str) and value.strip().isdigit():
            return int(value)
        if isinstance(value, int) and not isinstance(value, bool) and value < 0:
            raise ValueError("a checkpoint step is a non-negative env step number")
        return value


class RolloutPublic(BaseModel):
    id: int
    run_id: int
    status: RolloutStatus
    checkpoint: str
    """What was asked for: ``latest``, ``best`` or a step number."""
    checkpoint_step: int
    """Env steps of the checkpoint that was rolled out."""
    seed: int
    max_steps: int
    created_at: dt.datetime
    ready_at: dt.datetime | None
    num_steps: int | None
    """Steps of the episode, once ready."""
    episode_return: float | None
    """Its true primary return, once ready."""
    error: str | None
    viewer_url: str
    """``/api/runs/{id}/rollouts/{rid}/view``: loads this rollout into a live viewer of its own (one viser
    server per opened rollout, so two play side by side) and redirects to it."""
    recording_url: str
    """The ``.viser`` recording (ready rollouts only)."""
    video_url: str
    """The rollout as an mp4 (ready rollouts only; rendered on the first request, then kept)."""
    replay_url: str
    """viser's own client replaying the recording, without the live viewer."""


class RolloutsPublic(BaseModel):
    data: list[RolloutPublic]
    count: int


# --- checkpoints ------------------------------------------------------------------------------------------


class CheckpointPublic(BaseModel):
    """One saved checkpoint of a run: policy, observation statistics and the learned reward."""

    env_steps: int
    size_bytes: int
    episode_return: float | None
    """The last ``rollout/episode_return`` logged at or before the checkpoint (what ``best`` compares)."""
    download_url: str
    """``GET`` it for the file (``torch.load(path, weights_only=True)``, or ``core.load_policy`` and
    ``core.load_shaped_reward``)."""


class CheckpointsPublic(BaseModel):
    data: list[CheckpointPublic]
    count: int
    latest: int | None
    """The env steps of the newest checkpoint (``.../checkpoints/latest``)."""
    best: int | None
    """The env steps of the checkpoint ``.../checkpoints/best`` downloads."""


# --- sweeps -----------------------------------------------------------------------------------------------

SWEEP_NAME_PATTERN = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.\-]{0,47}$")
MAX_SWEEP_RUNS = 256
"""Most runs one sweep may expand to."""
MAX_AXIS_VALUES = 64
MAX_SWEEP_AXES = 10
SweepStatus = Literal["queued", "running", "finished", "cancelled", "ended"]

AxisValues = list[Any] | dict[str, list[HelperIn]]
"""An axis of the grid: a list of values, or for ``helpers`` named helper sets (``{"none": [], ...}``)."""


class SweepCreate(BaseModel):
    """A grid of runs. The top-level fields are the base run (as in ``POST /api/runs``); every combination
    of the ``grid`` axes' values becomes one run, each axis overriding its field.

    Axes: ``seed``, ``method``, ``env``, ``delay``, ``total_steps``, ``helpers`` (named helper sets, or a
    list of helper lists), and any hyperparameter of ``GET /api/methods`` (``learning_rate``, ``solver``...).
    """

    model_config = ConfigDict(extra="forbid")

    name: str = Field(description="Letters, digits, ``_``, ``.`` and ``-``; at most 48 characters.")
    env: str | None = None
    method: str | None = None
    helpers: list[HelperIn] = Field(default_factory=list, max_length=MAX_HELPERS)
    total_steps: int = Field(default=100_000, ge=1, le=MAX_TOTAL_STEPS)
    seed: int = Field(default=1, ge=0, le=MAX_SEED)
    delay: int = Field(default=0, ge=0, le=MAX_DELAY)
    config: dict[str, Any] = Field(default_factory=dict)
    device: Device = "auto"
    strict_helpers: bool = False
    # Each run adds ``sweep:<id>`` and one ``<axis>=<value>`` per axis to these.
    tags: list[Tag] = Field(default_factory=list, max_length=MAX_TAGS - 1 - MAX_SWEEP_AXES)
    notes: Text = Field(default="", max_length=MAX_NOTES_LENGTH)
    grid: dict[str, AxisValues] = Field(min_length=1, max_length=MAX_SWEEP_AXES)

    @field_validator("name")
    @classmethod
    def _name(cls, name: str) -> str:
        if not SWEEP_NAME_PATTERN.match(name):
            raise ValueError(
                "a sweep name is 1-48 letters, digits, '_', '.' or '-', not starting with '.' or '-'"
            )
        return name

    @field_validator("tags")
    @classmethod
    def _tags(cls, tags: list[str]) -> list[str]:
        return _clean_tags(tags)

    _notes = field_validator("notes")(_without_nul)


class SweepAxisPublic(BaseModel):
    name: str
    values: list[Any]
    """Value labels in grid order (helper sets by name)."""


class SweepPublic(BaseModel):
    id: int
    name: str
    created_at: dt.datetime
    cancelled_at: dt.datetime | None
    status: SweepStatus
    """``queued`` (no run started), ``running`` (some run queued or running), ``finished`` (every run
    finished), ``cancelled`` (cancelled, nothing left running), ``ended`` (over, some runs not finished)."""
    axes: list[SweepAxisPublic]
    num_runs: int
    status_counts: dict[str, int]
    run_ids: list[int]
    spec: dict[str, Any]
    """The sweep as submitted."""


class SweepsPublic(BaseModel):
    data: list[SweepPublic]
    count: int
