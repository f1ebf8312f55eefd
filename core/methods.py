"""The registry of training methods: an id, a description, a hyperparameter dataclass and a reward transform.

Reading the registry imports no torch (the CLI's ``--help`` and the API's catalog read it): each method's
transform class is named by its module and imported when a run builds it.
"""

from __future__ import annotations

import dataclasses
import importlib
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from core.baselines.configs import BiparsConfig, DPBAConfig, LirpgConfig
from core.config import (
    HelperSpec,
    Hyperparameter,
    MethodConfig,
    MethodId,
    PPOConfig,
    TrainConfig,
    describe_hyperparameters,
)
from core.shaping.config import ImplicitShapingConfig

if TYPE_CHECKING:
    from core.rl.transform import RewardTransform, TransformContext


@dataclass(frozen=True, kw_only=True)
class MethodSpec:
    """One training method as the CLI, the API and the dashboard offer it."""

    id: MethodId
    description: str
    config_cls: type[MethodConfig] | None
    """The method's own frozen hyperparameter dataclass; None when PPO's are all it has."""
    transform: str
    """``module:Class`` of its reward transform, built as ``Class(context)`` or ``Class(context, config)``."""
    uses_helpers: bool
    """Whether helper rewards r_h enter the training reward."""
    learns_helper_weights: bool = False
    """Whether it learns a weight z per helper (and so gives each helper a verdict)."""
    fixed_helper_weight: float | None = None
    """The weight every helper has throughout, for methods that weight helpers but learn no weight (naive: 1)."""

    def hyperparameters(self) -> list[Hyperparameter]:
        """PPO's hyperparameters followed by the method's own."""
        params = describe_hyperparameters(PPOConfig, group="ppo")
        if self.config_cls is not None:
            params += describe_hyperparameters(self.config_cls, group=self.id)
        return params

    def default_config(self) -> MethodConfig | None:
        return self.config_cls() if self.config_cls is not None else None

    def make_transform(self, context: TransformContext, config: Any) -> RewardTransform:
        """The method's reward transform for one run (its module imported now, with torch)."""
        module_name, _, class_name = self.transform.partition(":")
        transform_cls = getattr(importlib.import_module(module_name), class_name)
        transform: RewardTransform = (
            transform_cls(context) if self.config_cls is None else transform_cls(context, config)
        )
        return transform


METHODS: dict[str, MethodSpec] = {}


def register_method(spec: MethodSpec) -> None:
    """Add a method; its own hyperparameter names must not shadow PPO's (configs are flat in the API)."""
    if spec.config_cls is not None:
        ppo_names = {h.name for h in describe_hyperparameters(PPOConfig, group="ppo")}
        clash = ppo_names & {
            h.name for h in describe_hyperparameters(spec.config_cls, group=spec.id)
        }
        if clash:
            raise ValueError(f"method {spec.id!r} redefines PPO hyperparameters: {sorted(clash)}")
    METHODS[spec.id] = spec


register_method(
    MethodSpec(
        id="ppo",
        description="PPO on the primary reward alone; helpers are evaluated and logged but not trained on.",
        config_cls=None,
        transform="core.rl.transform:RewardTransform",
        uses_helpers=False,
    )
)
register_method(
    MethodSpec(
        id="naive",
        description="Naive shaping: PPO on r_p + sum of the helpers, every weight fixed at 1.",
        config_cls=None,
        transform="core.rl.transform:NaiveShaping",
        uses_helpers=True,
        fixed_helper_weight=1.0,
    )
)
register_method(
    MethodSpec(
        id="implicit",
        description="The paper's method: PPO on r_p + z_phi * r_h + f_phi with phi learned by implicit "
        "meta-gradients of the primary return (Eq. 4-7).",
        config_cls=ImplicitShapingConfig,
        transform="core.shaping.learner:ImplicitShaping",
        uses_helpers=True,
        learns_helper_weights=True,
    )
)


# -- the literature's baselines (issue 5), each a reward transform on the same PPO loop -------------------------
register_method(
    MethodSpec(
        id="dpba",
        description="DPBA (Harutyunyan et al. 2015): PPO on r_p + gamma Phi(s', a') - Phi(s, a), the potential "
        "Phi learned by on-policy TD on the negated sum of the helpers.",
        config_cls=DPBAConfig,
        transform="core.baselines.dpba:DPBAShaping",
        uses_helpers=True,
    )
)
register_method(
    MethodSpec(
        id="pbrs",
        description="Dynamic PBRS (Devlin & Kudenko 2012): PPO on r_p + gamma Phi(s', t+1) - Phi(s, t) with the "
        "time-varying potential Phi(s_t, t) = the helper paid on arriving in s_t.",
        config_cls=None,
        transform="core.baselines.pbrs:DynamicPBRS",
        uses_helpers=True,
    )
)
register_method(
    MethodSpec(
        id="bipars",
        description="BiPaRS-MGL (Hu et al. 2020): our reward model z_phi(s, a) * r_h, learned by the one-step "
        "meta-gradient (the implicit learner with the identity solver).",
        config_cls=BiparsConfig,
        transform="core.baselines.bipars:BiparsShaping",
        uses_helpers=True,
        learns_helper_weights=True,
    )
)
register_method(
    MethodSpec(
        id="lirpg",
        description="LIRPG (Zheng et al. 2018): intrinsic reward tanh(MLP(s, a)) learned through one "
        "differentiable look-ahead policy step; PPO on r_p + lambda f (mixed) or lambda f (intrinsic_only).",
        config_cls=LirpgConfig,
        transform="core.baselines.lirpg:LirpgShaping",
        uses_helpers=False,
    )
)


RETIRED_HYPERPARAMETERS: Mapping[str, str] = {
    "primary_critic_learning_rate": "the primary critic now trains at PPO's learning rate and schedule",
    "primary_critic_steps": "the primary critic now trains on PPO's schedule "
    "(num_epochs passes of num_minibatches minibatches)",
}
"""Hyperparameters earlier versions had, with why they went: refused with that reason, dropped from checkpoints."""


def get_method(method_id: str) -> MethodSpec:
    """The registered method, or a ValueError listing the valid ids."""
    try:
        return METHODS[method_id]
    except KeyError:
        raise ValueError(f"unknown method {method_id!r}; available: {', '.join(METHODS)}") from None


def make_train_config(
    *,
    env_id: str,
    method: str,
    total_steps: int,
    seed: int = 1,
    delay: int = 0,
    helpers: tuple[HelperSpec, ...] = (),
    hyperparameters: Mapping[str, Any] | None = None,
    run_dir: str | None = None,
    checkpoint_every_steps: int = 0,
    device: str = "auto",
    strict_helpers: bool = False,
) -> TrainConfig:
    """Build a TrainConfig from flat hyperparameters, each routed to PPO's or the method's dataclass.

    Raises:
        ValueError: unknown method or hyperparameter names (with the valid ones), or invalid values.
    """
    spec = get_method(method)
    hyperparameters = dict(hyperparameters or {})
    retired = sorted(set(hyperparameters) & set(RETIRED_HYPERPARAMETERS))
    if retired:
        raise ValueError(
            "; ".join(
                f"hyperparameter {name!r} was removed: {RETIRED_HYPERPARAMETERS[name]}"
                for name in retired
            )
        )
    ppo_names = {f.name for f in dataclasses.fields(PPOConfig)}
    method_names = (
        {f.name for f in dataclasses.fields(spec.config_cls)} if spec.config_cls else set()
    )
    unknown = sorted(set(hyperparameters) - ppo_names - method_names)
    if unknown:
        raise ValueError(
            f"unknown hyperparameter(s) for method {method!r}: {', '.join(unknown)}; "
            f"valid: {', '.join(sorted(ppo_names | method_names))}"
        )
    ppo = PPOConfig(**{k: v for k, v in hyperparameters.items() if k in ppo_names})
    method_config: MethodConfig | None = None
    if spec.config_cls is not None:
        method_config = spec.config_cls(
            **{k: v for k, v in hyperparameters.items() if k in method_names}
        )
    return TrainConfig(
        env_id=env_id,
        method=spec.id,
        total_steps=total_steps,
        seed=seed,
        delay=delay,
        helpers=helpers,
        ppo=ppo,
        method_config=method_config,
        run_dir=run_dir,
        checkpoint_every_steps=checkpoint_every_steps,
        device=device,
        strict_helpers=strict_helpers,
    )


def config_from_dict(data: Mapping[str, Any]) -> TrainConfig:
    """The TrainConfig that ``core.config_to_dict`` wrote (from a checkpoint, ``config.yaml`` or the store).

    Lists become tuples again; fields missing from an older file take their defaults, and hyperparameters
    retired since are dropped.

    Raises:
        ValueError: a required field (env_id, method, total_steps) missing, unknown method or
            hyperparameters, or invalid values (core's message).
    """
    missing = [name for name in ("env_id", "method", "total_steps") if name not in data]
    if missing:
        raise ValueError(
            f"the run config has no {', '.join(missing)} (it needs env_id, method and total_steps)"
        )

    def hyperparameters(group: Mapping[str, Any] | None) -> dict[str, Any]:
        return {
            k: tuple(v) if isinstance(v, list) else v
            for k, v in (group or {}).items()
            if k not in RETIRED_HYPERPARAMETERS
        }

    defaults = TrainConfig()
    return make_train_config(
        env_id=data["env_id"],
        method=data["method"],
        total_steps=data["total_steps"],
        seed=data.get("seed", defaults.seed),
        delay=data.get("delay", defaults.delay),
        helpers=tuple(
            HelperSpec(name=h["name"], expression=h["expression"]) for h in data.get("helpers", ())
        ),
        hyperparameters=hyperparameters(data.get("ppo"))
        | hyperparameters(data.get("method_config")),
        run_dir=data.get("run_dir"),
        checkpoint_every_steps=data.get("checkpoint_every_steps", defaults.checkpoint_every_steps),
        device=data.get("device", defaults.device),
        strict_helpers=data.get("strict_helpers", defaults.strict_helpers),
    )
