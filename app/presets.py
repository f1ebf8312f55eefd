"""The paper's experiments as ready-to-submit ``POST /api/runs`` bodies (``GET /api/presets``).

Built from ``core.EXPERIMENTS``, the same definitions ``rewardlab reproduce`` runs: every (experiment, task,
method) curve becomes one preset with the experiment's helper, delay, budget and PPO settings and the curve's
own hyperparameters, so a designer who clicks a preset trains what the paper's figure trained (seed 1).
"""

from __future__ import annotations

from typing import Any

import core
from app.schemas import HelperIn, PresetPublic, RunCreate


def _json_value(value: Any) -> Any:
    """Hyperparameters as the API takes them (tuples become lists)."""
    return list(value) if isinstance(value, tuple) else value


def build_presets() -> list[PresetPublic]:
    """Every curve of every experiment whose method is registered, in the experiments' order."""
    presets = []
    for experiment in core.EXPERIMENTS.values():
        for env_id in experiment.env_ids:
            helper_name = experiment.helper_presets.get(env_id)
            helper = core.HELPER_PRESETS[helper_name] if helper_name else None
            for variant in experiment.methods:
                spec = core.METHODS.get(variant.method)
                if spec is None:
                    continue
                config = {
                    **experiment.ppo_hyperparameters.get(env_id, {}),
                    **variant.hyperparameters,
                }
                helper_text = f" Helper {helper.name}: {helper.description}" if helper else ""
                presets.append(
                    PresetPublic(
                        id=f"{experiment.name}/{env_id}/{variant.label}",
                        experiment=experiment.name,
                        title=f"{experiment.short_title}: {env_id}, {variant.label}",
                        description=f"{experiment.description}{helper_text} Method: "
                        f"{spec.description}",
                        run=RunCreate(
                            env=env_id,
                            method=variant.method,
                            helpers=[HelperIn(name=helper.name, expression=helper.expression)]
                            if helper
                            else [],
                            total_steps=experiment.default_steps,
                            seed=1,
                            delay=experiment.delay,
                            config={key: _json_value(value) for key, value in config.items()},
                            tags=[experiment.name, variant.label],
                            notes=experiment.title,
                        ),
                    )
                )
    return presets
