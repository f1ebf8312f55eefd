"""The paper's three experiments (Sec. 4.1-4.3, Figures 1-3) as data: tasks, methods, helpers, budgets.

Budgets. The defaults are what the paper ran, with the seeds a reviewer asks for: ``cartpole-*`` 100k steps x 10
seeds x 2 tasks x 5 methods (about 35 minutes each on one core), ``mujoco-*`` 1M steps x 5 seeds x 3 tasks x
5-6 methods (about 90 one-core hours each at 1,000 steps/s). On a small machine pass ``steps`` (``--steps``)
and train tasks in parallel (``--task``); results are kept per budget, so budgets never mix.

PPO. CartPole uses CleanRL's ``ppo.py`` settings (4 envs x 128 steps, 4 epochs of 4 minibatches, lr 2.5e-4,
entropy 0.01), under which the learned-reward methods take an outer step every 512 steps (the CartPole
calibration); MuJoCo uses ``PPOConfig``'s defaults, CleanRL's ``ppo_continuous_action.py``. Every method of an
experiment shares the same PPO settings, seeds and budgets.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

from core.config import HelperSpec, TrainConfig
from core.methods import get_method, make_train_config
from core.rewards.presets import CARTPOLE_ENV_IDS, HELPER_PRESETS, MUJOCO_ENV_IDS

CARTPOLE_PPO: Mapping[str, Any] = MappingProxyType(
    {
        "num_envs": 4,
        "num_steps": 128,
        "num_minibatches": 4,
        "num_epochs": 4,
        "learning_rate": 2.5e-4,
        "ent_coef": 0.01,
    }
)
"""CleanRL ppo.py's CartPole hyperparameters (the rest are PPOConfig's defaults, which are the same)."""

MUJOCO_PPO: Mapping[str, Any] = MappingProxyType({})
"""PPOConfig's defaults: CleanRL ppo_continuous_action.py (2048 x 1 env, 10 epochs, 32 minibatches, lr 3e-4)."""

HELPER_NAME = "helper"
"""Name of the experiment's one helper reward in the configs and metrics."""


@dataclass(frozen=True, kw_only=True)
class MethodVariant:
    """One curve of a figure: a registered method with fixed hyperparameters."""

    label: str
    """The curve's name in the CSV, the figure and the table (``lirpg_in``)."""
    method: str
    """The registered method id (``core.METHODS``)."""
    hyperparameters: Mapping[str, Any] = field(default_factory=dict)
    """The method's hyperparameters that differ from its defaults (flat, as make_train_config takes them)."""
    reference: bool = False
    """A reference line (ppo, naive), drawn dashed."""


@dataclass(frozen=True, kw_only=True)
class Experiment:
    """One of the paper's experiments: every (task, method, seed) run and how it is reported."""

    name: str
    """The id on the command line (``cartpole-harmful``)."""
    title: str
    """What it reproduces, for the report."""
    short_title: str
    """A name for a menu (the dashboard's presets): "CartPole with a harmful helper"."""
    description: str = ""
    """What it tests and what to expect, in a sentence or two, for the dashboard."""
    env_ids: tuple[str, ...]
    """The tasks: one figure panel (PNG) and one table each."""
    methods: tuple[MethodVariant, ...]
    """The curves."""
    helper_presets: Mapping[str, str] = field(default_factory=dict)
    """Helper preset (``core.rewards.presets``) per env id; empty for no helper."""
    delay: int = 0
    """Delayed primary reward (Sec. 4.3): released every ``delay`` steps; 0 = off."""
    default_steps: int
    """Env steps per run when none are given."""
    default_seeds: int
    """Seeds per (task, method) when none are given."""
    ppo_hyperparameters: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    """PPO overrides per env id, shared by every method."""

    def helpers(self, env_id: str) -> tuple[HelperSpec, ...]:
        """The helper rewards of a task (none when the experiment has no helper)."""
        preset = self.helper_presets.get(env_id)
        if preset is None:
            return ()
        return (HelperSpec(name=HELPER_NAME, expression=HELPER_PRESETS[preset].expression),)


@dataclass(frozen=True, kw_only=True)
class ReproductionRun:
    """One training run of a reproduction."""

    label: str
    """``experiment/env_id/method_label/seed<k>``: unique within the experiment, stable across reruns."""
    env_id: str
    method_label: str
    seed: int
    config: TrainConfig


_SHAPING_CURVES = (
    MethodVariant(label="ppo", method="ppo", reference=True),
    MethodVariant(label="naive", method="naive", reference=True),
    MethodVariant(label="dpba", method="dpba"),
    MethodVariant(label="bipars", method="bipars"),
    MethodVariant(label="implicit", method="implicit"),
)


def _cartpole(
    name: str,
    presets: str | Mapping[str, str],
    title: str,
    short_title: str,
    description: str,
    methods: tuple[MethodVariant, ...] = _SHAPING_CURVES,
) -> Experiment:
    return Experiment(
        name=name,
        title=title,
        short_title=short_title,
        description=description,
        env_ids=CARTPOLE_ENV_IDS,
        methods=methods,
        helper_presets=dict(presets)
        if not isinstance(presets, str)
        else dict.fromkeys(CARTPOLE_ENV_IDS, presets),
        default_steps=100_000,
        default_seeds=10,
        ppo_hyperparameters=dict.fromkeys(CARTPOLE_ENV_IDS, CARTPOLE_PPO),
    )


_TORQUE_PRESETS = {
    "Hopper-v5": "torque_hopper",
    "HalfCheetah-v5": "torque_halfcheetah",
    "Walker2d-v5": "torque_walker2d",
}

_EXPERIMENTS = (
    _cartpole(
        "cartpole-harmful",
        "cartpole_harmful",
        "Figure 1a: a harmful helper (-0.1 near upright) on discrete and continuous CartPole",
        "CartPole with a harmful helper",
        "Sec. 4.1: a helper that penalises keeping the pole upright; the learned weight should turn "
        "negative.",
    ),
    _cartpole(
        "cartpole-random",
        "cartpole_random",
        "Figure 1b: a random helper (uniform in [-1, 1]) on discrete and continuous CartPole",
        "CartPole with a random helper",
        "Sec. 4.1: a helper drawn uniformly from [-1, 1] every step; its weight should fade.",
    ),
    _cartpole(
        "cartpole-harmful-pd",
        {
            "CartPole-v1": "cartpole_harmful_pd",
            "ContinuousCartPole-v0": "continuous_cartpole_harmful_pd",
        },
        "A strongly harmful helper: -1 whenever the agent pushes as a balancing PD controller would",
        "CartPole with a strongly harmful helper",
        "Harder than Sec. 4.1 (BARFI's test): naive shaping with this helper is paid for the wrong push, "
        "so methods should separate in returns, not only in the learned weight.",
    ),
    _cartpole(
        "cartpole-random-function",
        "cartpole_random_function",
        "A random helper that is a fixed function of the state (+-1), not fresh noise every step",
        "CartPole with a random function of the state",
        "Harder than Sec. 4.1's random helper: the same state always gets the same value, so a policy "
        "can chase it; its weight should fade.",
    ),
    Experiment(
        name="mujoco-torque",
        title="Figure 2: the torque helper w (0.25 - mean |a|) on MuJoCo (learning to shape rewards)",
        short_title="MuJoCo with a torque helper",
        description="Sec. 4.2: the RCPO torque helper w (0.25 - mean|a|) on the locomotion tasks.",
        env_ids=MUJOCO_ENV_IDS,
        methods=(
            MethodVariant(label="ppo", method="ppo", reference=True),
            MethodVariant(label="naive", method="naive", reference=True),
            MethodVariant(label="pbrs", method="pbrs"),
            MethodVariant(label="dpba", method="dpba"),
            MethodVariant(label="bipars", method="bipars"),
            MethodVariant(label="implicit", method="implicit"),
        ),
        helper_presets=_TORQUE_PRESETS,
        default_steps=1_000_000,
        default_seeds=5,
        ppo_hyperparameters=dict.fromkeys(MUJOCO_ENV_IDS, MUJOCO_PPO),
    ),
    Experiment(
        name="mujoco-delayed",
        title="Figure 3: primary reward delayed by 20 steps, no helper (learning optimal rewards)",
        short_title="MuJoCo with delayed rewards",
        description="Sec. 4.3 (LIRPG's setting): the primary reward released every 20 steps and no helper; "
        "ours learns an intrinsic reward f.",
        env_ids=MUJOCO_ENV_IDS,
        methods=(
            MethodVariant(label="ppo", method="ppo", reference=True),
            MethodVariant(
                label="lirpg", method="lirpg", hyperparameters={"lirpg_variant": "mixed"}
            ),
            MethodVariant(
                label="lirpg_in",
                method="lirpg",
                hyperparameters={"lirpg_variant": "intrinsic_only"},
            ),
            MethodVariant(
                label="implicit", method="implicit", hyperparameters={"mode": "intrinsic"}
            ),
            MethodVariant(
                label="implicit_in", method="implicit", hyperparameters={"mode": "intrinsic_only"}
            ),
        ),
        delay=20,
        default_steps=1_000_000,
        default_seeds=5,
        ppo_hyperparameters=dict.fromkeys(MUJOCO_ENV_IDS, MUJOCO_PPO),
    ),
)

EXPERIMENTS: Mapping[str, Experiment] = MappingProxyType({e.name: e for e in _EXPERIMENTS})
"""The paper's experiments by name (cartpole-harmful, cartpole-random, mujoco-torque, mujoco-delayed) and two
harder CartPole ones (cartpole-harmful-pd, cartpole-random-function)."""


def get_experiment(name: str) -> Experiment:
    """The experiment, or a ValueError listing the valid names."""
    try:
        return EXPERIMENTS[name]
    except KeyError:
        raise ValueError(
            f"unknown experiment {name!r}; available: {', '.join(EXPERIMENTS)}"
        ) from None


def reproduction_runs(
    experiment: Experiment,
    *,
    seeds: int | None = None,
    steps: int | None = None,
    ppo_overrides: Mapping[str, Any] | None = None,
    env_ids: Sequence[str] | None = None,
    only_seeds: Sequence[int] | None = None,
) -> list[ReproductionRun]:
    """Every (task, method, seed) run of the experiment, seeds 1..``seeds``, in the order they are trained.

    Args:
        experiment: one of ``EXPERIMENTS``.
        seeds: seeds per curve (default: the experiment's).
        steps: env steps per run (default: the experiment's).
        ppo_overrides: PPO hyperparameters applied on top of the experiment's, for every run (tests use a
            tiny PPO; a bigger machine might raise ``num_envs``).
        env_ids: only these of the experiment's tasks (default: all), for a machine that affords fewer.
        only_seeds: only these of the seeds 1..``seeds`` (default: all), so several processes can share a
            reproduction, one seed each.

    Raises:
        ValueError: non-positive seeds or steps, a task not in the experiment, or invalid hyperparameters.
    """
    seeds = experiment.default_seeds if seeds is None else seeds
    steps = experiment.default_steps if steps is None else steps
    if seeds < 1 or steps < 1:
        raise ValueError(f"seeds and steps must be >= 1, got seeds={seeds}, steps={steps}")
    unknown = sorted(set(env_ids or ()) - set(experiment.env_ids))
    if unknown:
        raise ValueError(
            f"{experiment.name} has no task(s) {', '.join(unknown)}; its tasks: {', '.join(experiment.env_ids)}"
        )
    outside = sorted(set(only_seeds or ()) - set(range(1, seeds + 1)))
    if outside:
        raise ValueError(f"seeds {outside} are outside 1..{seeds}")
    runs = []
    for env_id in experiment.env_ids:
        if env_ids and env_id not in env_ids:
            continue
        for variant in experiment.methods:
            get_method(variant.method)  # fail early with the valid ids
            hyperparameters = {
                **experiment.ppo_hyperparameters.get(env_id, {}),
                **(ppo_overrides or {}),
                **variant.hyperparameters,
            }
            for seed in range(1, seeds + 1):
                if only_seeds and seed not in only_seeds:
                    continue
                config = make_train_config(
                    env_id=env_id,
                    method=variant.method,
                    total_steps=steps,
                    seed=seed,
                    delay=experiment.delay,
                    helpers=experiment.helpers(env_id),
                    hyperparameters=hyperparameters,
                )
                runs.append(
                    ReproductionRun(
                        label=f"{experiment.name}/{env_id}/{variant.label}/seed{seed}",
                        env_id=env_id,
                        method_label=variant.label,
                        seed=seed,
                        config=config,
                    )
                )
    return runs


def reproduction_configs(
    experiment: Experiment | str, *, seeds: int | None = None, steps: int | None = None
) -> list[tuple[str, TrainConfig]]:
    """``(label, TrainConfig)`` for every run of the experiment: the door for a caller with its own run store."""
    if isinstance(experiment, str):
        experiment = get_experiment(experiment)
    return [
        (run.label, run.config) for run in reproduction_runs(experiment, seeds=seeds, steps=steps)
    ]
