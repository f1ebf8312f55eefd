"""Sweeps: from a :class:`~app.schemas.SweepCreate` (a base run and a grid of axes) to the runs it stands for.

Every combination of the axes' values is one run, in grid order (the first axis varies slowest). A
hyperparameter that a point's method does not have (but another method of the sweep does) is left out of
that run (a grid over ``method`` and
``solver`` trains PPO once per seed, not once per solver), and points that then ask for the same run collapse
into one; their ``sweep_point`` says ``None`` for the axis that did not apply.

Each distinct run is validated exactly as ``POST /api/runs`` validates one, and errors name where in the sweep
the bad value is (``["body", "grid", "helpers", "harmful", 0, "expression"]`` with its character position).
"""

from __future__ import annotations

import itertools
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import core
from app.run_config import (
    AcceptedRun,
    ErrorItem,
    RunValidationError,
    error_item,
    valid_hyperparameter_names,
    validate_run_request,
)
from app.schemas import (
    MAX_AXIS_VALUES,
    MAX_SWEEP_RUNS,
    MAX_TAG_LENGTH,
    HelperIn,
    SweepCreate,
    SweepStatus,
)

RUN_FIELD_AXES = ("seed", "method", "env", "delay", "total_steps")
"""Axes that set a field of the run; ``helpers`` sets the helper list; any other axis is a hyperparameter."""
_INTEGER_AXES = ("seed", "delay", "total_steps")


@dataclass(frozen=True)
class Axis:
    name: str
    labels: list[Any]
    """What the user reads: the value itself, or a helper set's name."""
    values: list[Any]
    """What the run gets (a helper set: its list of ``{"name", "expression"}``)."""


@dataclass
class PlannedRun:
    """One run of a sweep, validated and ready to store."""

    env: str
    method: str
    helpers: list[dict[str, str]]
    total_steps: int
    seed: int
    delay: int
    config: dict[str, Any]
    """Normalised hyperparameters, as ``validate_run_request`` returns them."""
    resolved_config: dict[str, Any]
    """Every setting the run trains with (``core.config_to_dict``)."""
    point: dict[str, Any]
    """Axis -> value label (None where the axis does not apply to the run's method)."""


@dataclass
class SweepPlan:
    axes: list[Axis]
    runs: list[PlannedRun]


def _helper_set_label(helpers: Sequence[Mapping[str, str]]) -> str:
    return "+".join(h["name"] for h in helpers) or "none"


def parse_axes(spec: SweepCreate) -> list[Axis]:
    """The grid's axes with their labels and values.

    Raises:
        RunValidationError: an axis is empty, too long, has repeated values or values of the wrong kind.
    """
    errors: list[ErrorItem] = []
    axes: list[Axis] = []
    for name, raw in spec.grid.items():
        loc = ["grid", name]
        if name == "helpers":
            if isinstance(raw, dict):
                labels = list(raw)
                values = [[h.model_dump() for h in helper_set] for helper_set in raw.values()]
            else:
                try:
                    values = [
                        [HelperIn.model_validate(h).model_dump() for h in helper_set]
                        for helper_set in raw
                    ]
                except (TypeError, ValueError) as error:
                    errors.append(
                        error_item(loc, f"helpers: a list of helper lists, or named sets ({error})")
                    )
                    continue
                labels = [_helper_set_label(v) for v in values]
        elif isinstance(raw, dict):
            errors.append(
                error_item(loc, f"axis {name!r}: a list of values (only helpers takes names)")
            )
            continue
        else:
            labels = list(raw)
            values = list(raw)
            if name in _INTEGER_AXES and not all(
                isinstance(v, int) and not isinstance(v, bool) for v in values
            ):
                errors.append(error_item(loc, f"axis {name!r}: every value must be an integer"))
                continue
            if name in ("method", "env") and not all(isinstance(v, str) for v in values):
                errors.append(error_item(loc, f"axis {name!r}: every value must be a string"))
                continue
        if not values:
            errors.append(error_item(loc, f"axis {name!r} has no values"))
            continue
        if len(values) > MAX_AXIS_VALUES:
            errors.append(
                error_item(
                    loc, f"axis {name!r} has {len(values)} values; at most {MAX_AXIS_VALUES}"
                )
            )
            continue
        keys = [json.dumps(label, sort_keys=True) for label in labels]
        if len(set(keys)) != len(keys):
            errors.append(error_item(loc, f"axis {name!r} repeats a value"))
            continue
        axes.append(Axis(name=name, labels=labels, values=values))
    if errors:
        raise RunValidationError(errors)
    size = 1
    for axis in axes:
        size *= len(axis.values)
    if size > MAX_SWEEP_RUNS:
        raise RunValidationError(
            [
                error_item(
                    ["grid"], f"the grid has {size} points; a sweep has at most {MAX_SWEEP_RUNS}"
                )
            ]
        )
    return axes


def _relocate(item: ErrorItem, *, grid_config: set[str], helpers_label: str | None) -> ErrorItem:
    """Point an error of one run at the sweep field it came from (the base run or a grid axis)."""
    loc = list(item["loc"][1:])  # drop "body"
    if loc and loc[0] in RUN_FIELD_AXES and loc[0] in grid_config:
        loc = ["grid", *loc]
    elif loc[:1] == ["config"] and len(loc) > 1 and loc[1] in grid_config:
        loc = ["grid", *loc[1:]]
    elif loc[:1] == ["helpers"] and helpers_label is not None:
        loc = ["grid", "helpers", helpers_label, *loc[1:]]
    return {**item, "loc": ["body", *loc]}


@dataclass
class _Point:
    fields: dict[str, Any]
    config: dict[str, Any]
    point: dict[str, Any]
    helpers_label: str | None


def _make_point(spec: SweepCreate, axes: Sequence[Axis], combination: Sequence[int]) -> _Point:
    """The run at one combination of axis indices: the base run with each axis' value applied."""
    fields: dict[str, Any] = {
        "env": spec.env,
        "method": spec.method,
        "helpers": [h.model_dump() for h in spec.helpers],
        "total_steps": spec.total_steps,
        "seed": spec.seed,
        "delay": spec.delay,
        "device": spec.device,
        "strict_helpers": spec.strict_helpers,
    }
    config = dict(spec.config)
    point: dict[str, Any] = {}
    helpers_label: str | None = None
    for axis, index in zip(axes, combination, strict=True):
        point[axis.name] = axis.labels[index]
        if axis.name in RUN_FIELD_AXES:
            fields[axis.name] = axis.values[index]
        elif axis.name == "helpers":
            fields["helpers"] = axis.values[index]
            helpers_label = str(axis.labels[index])
        else:
            config[axis.name] = axis.values[index]
    if fields["method"] in core.METHODS:  # an unknown method is reported by the per-run validation
        known = valid_hyperparameter_names(fields["method"])
        for name in list(config):
            if name not in known:  # another method of the sweep has it (checked by _check_names)
                del config[name]
                if name in point:
                    point[name] = None
    return _Point(fields=fields, config=config, point=point, helpers_label=helpers_label)


def _check_names(spec: SweepCreate, axes: Sequence[Axis]) -> None:
    """Every hyperparameter (of the base config or an axis) must belong to some method of the sweep.

    Raises:
        RunValidationError: one item per name that none of them has.
    """
    method_axis = next((a for a in axes if a.name == "method"), None)
    methods = [
        m for m in (method_axis.values if method_axis else [spec.method]) if m in core.METHODS
    ]
    if not methods:
        return  # unknown methods are reported by the per-run validation
    valid = sorted(set().union(*(valid_hyperparameter_names(m) for m in methods)))
    names = [(["config", n], n) for n in spec.config] + [
        (["grid", a.name], a.name) for a in axes if a.name not in (*RUN_FIELD_AXES, "helpers")
    ]
    errors = [
        {
            **error_item(
                loc,
                f"unknown hyperparameter {name!r} for method{'s' if len(methods) > 1 else ''} "
                f"{', '.join(methods)}; valid: {', '.join(valid)}",
                "unknown_hyperparameter",
            ),
            "valid": valid,
        }
        for loc, name in names
        if name not in valid
    ]
    if errors:
        raise RunValidationError(errors)


def _validate(point: _Point, *, check_device: bool) -> AcceptedRun:
    fields = point.fields
    return validate_run_request(
        env=fields["env"],
        method=fields["method"],
        helpers=[(h["name"], h["expression"]) for h in fields["helpers"]],
        total_steps=fields["total_steps"],
        seed=fields["seed"],
        delay=fields["delay"],
        config=point.config,
        device=fields["device"],
        strict_helpers=fields["strict_helpers"],
        check_device=check_device,
    )


def plan_sweep(spec: SweepCreate, *, check_device: bool = False) -> SweepPlan:
    """Expand and validate the sweep; nothing is stored. ``check_device``: as in ``validate_run_request``.

    Raises:
        RunValidationError: every problem found, each located in the sweep's body, none repeated.
    """
    axes = parse_axes(spec)
    axis_names = {a.name for a in axes}
    if spec.env is None and "env" not in axis_names:
        raise RunValidationError([error_item(["env"], "give env, or an env axis in the grid")])
    if spec.method is None and "method" not in axis_names:
        raise RunValidationError(
            [error_item(["method"], "give method, or a method axis in the grid")]
        )

    _check_names(spec, axes)
    errors: dict[str, ErrorItem] = {}
    validated: dict[str, AcceptedRun | None] = {}
    runs: list[PlannedRun] = []
    seen_runs: set[str] = set()
    for combination in itertools.product(*(range(len(a.values)) for a in axes)):
        point = _make_point(spec, axes, combination)
        run_key = json.dumps({**point.fields, "config": point.config}, sort_keys=True)
        if run_key in seen_runs:
            continue
        seen_runs.add(run_key)
        # The seed never changes whether a run is valid: validate each run without it once.
        check_key = json.dumps(
            {**point.fields, "seed": None, "config": point.config}, sort_keys=True
        )
        if check_key not in validated:
            try:
                validated[check_key] = _validate(point, check_device=check_device)
            except RunValidationError as error:
                validated[check_key] = None
                for item in error.errors:
                    placed = _relocate(
                        item, grid_config=axis_names, helpers_label=point.helpers_label
                    )
                    errors.setdefault(json.dumps(placed, sort_keys=True, default=str), placed)
        accepted = validated[check_key]
        if accepted is not None:
            # Device and strictness live in the resolved config only.
            fields = {
                k: v for k, v in point.fields.items() if k not in ("device", "strict_helpers")
            }
            runs.append(
                PlannedRun(
                    **fields,
                    config=accepted.config,
                    resolved_config={**accepted.resolved_config, "seed": point.fields["seed"]},
                    point=point.point,
                )
            )
    if errors:
        raise RunValidationError(list(errors.values()))
    return SweepPlan(axes=axes, runs=runs)


def run_tags(*, sweep_id: int, base_tags: Sequence[str], point: Mapping[str, Any]) -> list[str]:
    """A sweep run's tags: the sweep's own, ``sweep:<id>``, and ``<axis>=<label>`` for each axis that applies."""
    tags = list(base_tags)
    for tag in (
        f"sweep:{sweep_id}",
        *(f"{axis}={label_text(label)}" for axis, label in point.items() if label is not None),
    ):
        tag = tag[:MAX_TAG_LENGTH]
        if tag not in tags:
            tags.append(tag)
    return tags


def label_text(label: Any) -> str:
    """An axis value label as text: strings as they are, ``n/a`` for an axis that did not apply."""
    if label is None:
        return "n/a"
    return label if isinstance(label, str) else json.dumps(label)


def sweep_status(*, counts: Mapping[str, int], cancelled: bool) -> SweepStatus:
    """``queued``, ``running``, ``finished``, ``cancelled`` or ``ended`` (see ``SweepPublic.status``)."""
    total = sum(counts.values())
    active = counts.get("queued", 0) + counts.get("running", 0)
    if active:
        return "queued" if counts.get("queued", 0) == total else "running"
    if total and counts.get("finished", 0) == total:
        return "finished"
    return "cancelled" if cancelled else "ended"
