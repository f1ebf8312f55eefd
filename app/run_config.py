"""From a run request (an API body) to a ``core.TrainConfig``, with every problem reported.

The API validates a run completely and builds its TrainConfig once, before storing anything; the store keeps
that config whole (``Run.resolved_config``, every hyperparameter) and the worker trains exactly it
(:func:`stored_train_config`), so what was accepted is what trains.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import typing
from collections.abc import Mapping, Sequence
from typing import Any

from pydantic import BaseModel, ConfigDict, ValidationError, create_model

import core
from app.schemas import HELPER_NAME_PATTERN

ErrorItem = dict[str, Any]
"""One 422 detail item, FastAPI's shape (``loc``, ``msg``, ``type``) plus extra keys where useful."""


@dataclasses.dataclass(frozen=True)
class AcceptedRun:
    """A validated run request, as the store keeps it."""

    config: dict[str, Any]
    """The hyperparameters as submitted (only those given), normalised to JSON."""
    resolved_config: dict[str, Any]
    """Every setting it trains with: ``core.config_to_dict`` of the TrainConfig built once from the request."""


class RunValidationError(ValueError):
    """A run request was refused; ``errors`` are the 422 detail items."""

    def __init__(self, errors: list[ErrorItem]) -> None:
        super().__init__("; ".join(str(e["msg"]) for e in errors))
        self.errors = errors


def error_item(
    loc: Sequence[str | int], msg: str, error_type: str = "value_error", **extra: Any
) -> ErrorItem:
    """One 422 item at ``["body", *loc]``."""
    return {"loc": ["body", *loc], "msg": msg, "type": error_type, **extra}


def helper_reward_error_item(
    error: core.HelperRewardError, *, loc: Sequence[str | int], **extra: Any
) -> ErrorItem:
    """A HelperRewardError as a 422 item: ``position``/``end_position`` are 0-based character offsets."""
    return error_item(
        loc,
        error.message,
        "helper_reward",
        position=error.offset,
        end_position=error.end_offset,
        **extra,
    )


def describe_env_or_error(env_id: str) -> core.EnvDescription | str:
    """The env's description, or a message saying why it cannot be used."""
    if env_id not in core.registered_env_ids():
        return core.unknown_env_message(env_id)  # with its "did you mean", and the listed ids once
    try:
        return core.describe_env(env_id)
    except ValueError as error:
        # core.make_env turns what a registered env raises when it is made (gymnasium's errors, a missing
        # module or asset) into ValueError, as core does for spaces it cannot describe: the user's 422.
        # Anything else is a bug, a 500.
        return f"environment {env_id!r} cannot be used: {error}"


def valid_hyperparameter_names(method: str) -> list[str]:
    spec = core.get_method(method)
    return sorted(h.name for h in spec.hyperparameters())


@functools.cache
def _hyperparameter_model(method: str) -> type[BaseModel]:
    """A Pydantic model of the method's flat hyperparameters, typed from the core dataclasses' annotations."""
    spec = core.get_method(method)
    fields: dict[str, Any] = {}
    for cls in (core.PPOConfig, spec.config_cls):
        if cls is None:
            continue
        hints = typing.get_type_hints(cls)
        for field in dataclasses.fields(cls):
            if field.init:
                fields[field.name] = (hints[field.name], None)
    # No NaN or infinity: no hyperparameter means anything with them, and JSON (the stored config) has no
    # such numbers: PostgreSQL refuses to store them.
    return create_model(
        f"{method.capitalize()}Hyperparameters",
        __config__=ConfigDict(extra="forbid", allow_inf_nan=False),
        **fields,
    )


def check_hyperparameters(
    method: str, config: Mapping[str, Any]
) -> tuple[dict[str, Any], list[ErrorItem]]:
    """Type-check flat hyperparameters; returns the JSON-ready values as given and the errors found."""
    valid = valid_hyperparameter_names(method)
    unknown = sorted(set(config) - set(valid))
    if unknown:
        return {}, [
            error_item(
                ["config", name],
                f"unknown hyperparameter {name!r} for method {method!r}; valid: {', '.join(valid)}",
                "unknown_hyperparameter",
                valid=valid,
            )
            for name in unknown
        ]
    try:
        model = _hyperparameter_model(method).model_validate(dict(config))
    except ValidationError as error:
        return {}, [
            error_item(["config", *e["loc"]], e["msg"], e["type"])
            for e in error.errors(include_url=False)
        ]
    return model.model_dump(mode="json", include=set(config)), []


def _typed_hyperparameters(method: str, config: Mapping[str, Any]) -> dict[str, Any]:
    model = _hyperparameter_model(method).model_validate(dict(config))
    return {name: getattr(model, name) for name in config}


def device_errors(device: str, *, check_device: bool) -> list[ErrorItem]:
    """A malformed device, or (``check_device``) one this machine lacks, as 422 items."""
    try:
        core.check_device_spec(device)
    except ValueError as error:
        return [error_item(["device"], str(error))]
    if check_device:
        try:
            core.resolve_device(device)
        except ValueError as error:
            return [error_item(["device"], str(error), "unavailable_device")]
    return []


def validate_run_request(
    *,
    env: str,
    method: str,
    helpers: Sequence[tuple[str, str]],
    total_steps: int,
    seed: int,
    delay: int,
    config: Mapping[str, Any],
    device: str = "auto",
    strict_helpers: bool = False,
    check_device: bool = False,
) -> AcceptedRun:
    """Check everything about a run that needs core; returns what to store: the normalised hyperparameters
    as submitted and the whole TrainConfig built from them.

    ``check_device`` refuses a CUDA device this machine lacks (the local backend trains here; a Ray
    cluster's GPUs are elsewhere, so its runs are checked by their worker).

    Raises:
        RunValidationError: with one item per problem (all of them, not just the first).
    """
    errors: list[ErrorItem] = []
    description = describe_env_or_error(env)
    if isinstance(description, str):
        errors.append(error_item(["env"], description, "unknown_env"))
    method_known = method in core.METHODS
    if not method_known:
        errors.append(
            error_item(
                ["method"],
                f"unknown method {method!r}; available: {', '.join(core.METHODS)}",
                "unknown_method",
            )
        )

    seen: dict[str, int] = {}
    for index, (name, expression) in enumerate(helpers):
        if not HELPER_NAME_PATTERN.match(name):
            errors.append(
                error_item(
                    ["helpers", index, "name"],
                    f"helper {index}: name {name!r} must start with a letter or _ and use only letters, "
                    "digits, _ . - (at most 64 characters)",
                    "helper_name",
                    helper_index=index,
                )
            )
        elif name in seen:
            errors.append(
                error_item(
                    ["helpers", index, "name"],
                    f"helper {index}: name {name!r} is already used by helper {seen[name]}",
                    "duplicate_helper",
                    helper_index=index,
                )
            )
        else:
            seen[name] = index
        if not isinstance(description, str):
            try:
                core.validate_helper_reward(env, expression)
            except core.HelperRewardError as error:
                errors.append(
                    helper_reward_error_item(
                        error,
                        loc=["helpers", index, "expression"],
                        helper_index=index,
                        helper_name=name,
                    )
                )

    errors += device_errors(device, check_device=check_device)

    normalized: dict[str, Any] = {}
    if method_known:
        normalized, config_errors = check_hyperparameters(method, config)
        errors += config_errors
    train_config = None
    if not errors:
        # Cross-field rules (e.g. num_minibatches divides num_envs * num_steps) live in core's dataclasses,
        # which refuse a value with ValueError; the types were checked above, so a TypeError here is a bug.
        try:
            train_config = build_train_config(
                env=env,
                method=method,
                helpers=helpers,
                total_steps=total_steps,
                seed=seed,
                delay=delay,
                config=normalized,
                run_dir=None,
                device=device,
                strict_helpers=strict_helpers,
            )
        except ValueError as error:
            errors.append(error_item(["config"], str(error)))
    if errors or train_config is None:
        raise RunValidationError(errors)
    return AcceptedRun(config=normalized, resolved_config=core.config_to_dict(train_config))


CHECKPOINTS_PER_RUN = 10
"""A service run saves a checkpoint every tenth of its steps: a resume after a crash repeats at most a tenth."""


def checkpoint_interval(total_steps: int) -> int:
    """Env steps between a service run's checkpoints (the trainer saves at the first iteration past each)."""
    return max(1, math.ceil(total_steps / CHECKPOINTS_PER_RUN))


def build_train_config(
    *,
    env: str,
    method: str,
    helpers: Sequence[tuple[str, str]],
    total_steps: int,
    seed: int,
    delay: int,
    config: Mapping[str, Any],
    run_dir: str | None,
    checkpoint_every_steps: int = 0,
    device: str = "auto",
    strict_helpers: bool = False,
) -> core.TrainConfig:
    """The TrainConfig of a run request (the hyperparameters are JSON: lists become the tuples core expects).

    Raises:
        ValueError: invalid values (core's message).
    """
    return core.make_train_config(
        env_id=env,
        method=method,
        total_steps=total_steps,
        seed=seed,
        delay=delay,
        helpers=tuple(core.HelperSpec(name=name, expression=expr) for name, expr in helpers),
        hyperparameters=_typed_hyperparameters(method, config),
        run_dir=run_dir,
        checkpoint_every_steps=checkpoint_every_steps,
        device=device,
        strict_helpers=strict_helpers,
    )


def stored_train_config(
    *,
    resolved_config: Mapping[str, Any] | None,
    request: Mapping[str, Any],
    run_dir: str,
) -> core.TrainConfig:
    """What a stored run trains: its resolved config, saving checkpoints into ``run_dir``.

    ``request`` (:func:`app.db.crud.runs.train_config_fields`) rebuilds the config of a run stored before the
    whole config was kept.

    Raises:
        ValueError: the stored config is no longer valid (a row from another version of RewardLab).
    """
    if resolved_config is not None:
        config = core.config_from_dict(resolved_config)
    else:
        config = build_train_config(**request, run_dir=None)
    return dataclasses.replace(
        config, run_dir=run_dir, checkpoint_every_steps=checkpoint_interval(config.total_steps)
    )
