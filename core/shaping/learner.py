"""The paper's method: PPO on r_φ (Eq. 4) with φ learned by implicit meta-gradients of the primary return (Eq. 7).

The outer step differentiates the update PPO really made (docs/method.md). For the update of iteration k, on
batch D_k, it waits for the next batch D_{k+1}, collected by the policy that update produced:

    1. Â_p  = GAE(r_p, V_p; task γ) on D_{k+1}, standardised           -> g_p = ∇_θ mean Â_p log π_θ  (fresh data)
    2. Â_φ  = PPO's advantages of D_k as a function of φ: reward scaling, in-graph GAE on r_φ and γ_φ, and the
              per-minibatch standardisation, all differentiable       -> L(θ, φ) = PPO's clipped surrogate
    3. u    = A⁻¹ g_p with A = F/η (fisher), −H_θ (cg, neumann) or I/α (identity), damped
    4. dJ/dφ = uᵀ ∇_φ∇_θ L + ∇_φ R(φ) (the regulariser)                -> clipped, then an Adam ascent step on φ
    5. PPO's update on D_{k+1} also fits V_p (the critic's second head) to D_{k+1}'s primary λ-returns.

Then D_{k+1} is scored with the new φ and PPO updates on it. ``outer_gradient_batch="same"`` measures g_p on D_k
itself (Remark 1's reuse, with truncated importance weights): biased, because θ was just fitted to that data.
``outer_surrogate="raw"`` differentiates the raw, unclipped surrogate of earlier versions (an ablation).
``solver="identity"`` is the one-step meta-gradient: the BiPaRS baseline is exactly this class with that solver.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import torch

from core.events import helper_metric_key
from core.rl.adam import Adam
from core.rl.networks import ActorCritic
from core.rl.normalization import RunningMeanStd
from core.rl.transform import RewardTransform, ShapingBatch, TransformContext
from core.shaping import estimators, implicit
from core.shaping.config import ImplicitShapingConfig
from core.shaping.primary_critic import PrimaryCritic, PrimaryTargets
from core.shaping.reward_model import RewardModel, bonus_reward_statistics, helper_weight_statistics

HELPER_WEIGHT_ADAM_EPS = 1e-6
"""Adam's ε for the weights z̄: the meta-gradient is float32 arithmetic on standardised O(1) quantities, so a
dJ/dz̄ below about 1e-6 is rounding (a helper that only rescales r_p measures 1e-10 to 5e-8), and Adam with its
default ε = 1e-8 would turn such noise into full steps. Real evidence on CartPole is 1e-5 to 1e-1."""


@dataclass(frozen=True)
class InnerProblem:
    """What the outer step needs of one PPO update: its batch, reward scale and minibatch partition."""

    batch: ShapingBatch
    reward_scale: float
    """The scale PPO applied to this batch's training rewards."""
    order: torch.Tensor
    """``[B]`` a permutation splitting the flat batch into PPO-sized minibatches, drawn as PPO shuffles."""


class ImplicitShaping(RewardTransform):
    """PPO trains on r_φ with discount γ_φ; φ ascends the implicit meta-gradient of the primary return."""

    primary_value_head = True

    def __init__(self, context: TransformContext, config: ImplicitShapingConfig) -> None:
        super().__init__(context)
        self.config = config
        env = context.env
        intrinsic = config.mode != "shaping"
        self.num_helpers = 0 if intrinsic else len(context.helper_names)
        discrete = env.action_kind == "discrete"
        self.reward_model = RewardModel(
            obs_dim=env.obs_dim,
            num_helpers=self.num_helpers,
            num_actions=env.num_actions if discrete else None,
            action_dim=None if discrete else env.action_dim,
            hidden_sizes=config.reward_hidden_sizes,
            mode=config.mode,
            learn_helper_weights=config.learn_helper_weights and self.num_helpers > 0,
            state_dependent_weights=config.state_dependent_weights,
            learn_bonus=config.learn_bonus or intrinsic,
            learn_gamma=config.learn_gamma,
            task_gamma=context.gamma,
        ).to(context.device)
        self.phi = [p for p in self.reward_model.parameters() if p.requires_grad]
        # One Adam, two step sizes: z̄ (one number per helper, what the verdict reads) moves at its own rate;
        # the networks (δ, g of f, ω of γ_φ) at outer_learning_rate.
        base = self.reward_model.helper_weight_base
        groups: list[dict[str, Any]] = [{"params": [p for p in self.phi if p is not base]}]
        if base is not None:
            groups.append(
                {
                    "params": [base],
                    "lr": config.helper_weight_learning_rate,
                    "betas": (config.helper_weight_momentum, 0.999),
                    "eps": HELPER_WEIGHT_ADAM_EPS,
                }
            )
        self.optimizer = (
            Adam([g for g in groups if g["params"]], lr=config.outer_learning_rate)
            if self.phi
            else None
        )
        self.primary_critic = PrimaryCritic(context)
        self.solve = implicit.make_linear_solver(
            "identity"
            if config.solver == "identity"
            else "neumann"
            if config.solver == "neumann"
            else "cg",
            iterations=config.cg_iterations,
            damping=config.cg_damping,
            neumann_alpha=config.neumann_alpha,
            neumann_terms=config.neumann_terms,
            identity_alpha=config.identity_alpha,
        )
        self.partition_generator = torch.Generator().manual_seed(context.seed + 1_000_003)
        self.primary_magnitude = RunningMeanStd(())
        self.iterations = 0
        self.pending: InnerProblem | None = None
        self.targets: PrimaryTargets | None = None

    # -- what PPO sees ------------------------------------------------------------------------------------------

    def _reward_action(self, batch: ShapingBatch) -> torch.Tensor:
        """Actions as the reward model takes them: indices (discrete) or the clipped env action."""
        return (
            batch.actions if self.context.env.action_kind == "discrete" else batch.action_features
        )

    def _helpers(self, batch: ShapingBatch) -> torch.Tensor | None:
        return batch.helper_rewards if self.num_helpers else None

    def training_rewards(self, batch: ShapingBatch) -> torch.Tensor:
        """r_φ = r_p + Σ_i z_φ,i r_h,i + f_φ (Eq. 4), as a constant for PPO.

        δ of z_φ is centred by the stored mean, which ``before_policy_update`` set from this very batch (so
        the mean of z over the batch is z̄); a rollout outside training uses the centre the run trained with.
        """
        return self.reward_model.shaped_reward(
            batch.primary_rewards,
            self._helpers(batch),
            batch.obs,
            self._reward_action(batch),
            centre="stored",
        )

    def discount(self) -> float:
        return float(self.reward_model.learned_gamma().detach())

    def normalisation_rewards(
        self, batch: ShapingBatch, training_rewards: torch.Tensor
    ) -> torch.Tensor:
        """r_φ (PPO's own choice), or r_p alone with ``reward_normalisation="primary"``."""
        if self.config.reward_normalisation == "primary":
            return batch.primary_rewards
        return training_rewards

    def primary_returns(self, batch: ShapingBatch) -> torch.Tensor | None:
        """The primary λ-returns of the batch, the targets of V_p (computed in ``before_policy_update``)."""
        if self.targets is None:
            self.targets = self.primary_critic.targets(batch)
        return self.targets.returns

    # -- the loop's hooks ---------------------------------------------------------------------------------------

    def before_policy_update(self, *, batch: ShapingBatch, agent: ActorCritic) -> dict[str, float]:
        """The batch the updated policy collected: the outer step of the previous update measures g_p on it."""
        self.primary_magnitude.update(batch.primary_rewards.abs().double().cpu().numpy().ravel())
        bound = self.config.bonus_bound * float(self.primary_magnitude.mean)
        self.reward_model.set_bonus_bound(max(bound, 1e-8))
        self.targets = self.primary_critic.targets(batch)
        stats: dict[str, float] = {}
        if self.pending is not None:
            stats = self._outer_update(self.pending, outer=batch, agent=agent)
            self.pending = None
        self.reward_model.store_helper_weight_centre(batch.obs, self._reward_action(batch))
        return stats

    def after_policy_update(
        self, *, batch: ShapingBatch, agent: ActorCritic, reward_scale: float
    ) -> dict[str, float]:
        """Log z and f on the batch; queue (or, with ``same``, take) the outer step of this update."""
        self.iterations += 1
        if (
            self.targets is None
        ):  # the loop always calls before_policy_update; direct callers may not
            self.targets = self.primary_critic.targets(batch)
        stats = self._reward_statistics(batch)
        if self.optimizer is not None and self.iterations % self.config.outer_every == 0:
            inner = InnerProblem(
                batch=batch,
                reward_scale=reward_scale,
                order=torch.randperm(
                    batch.obs.shape[0] * batch.obs.shape[1], generator=self.partition_generator
                ),
            )
            if self.config.outer_gradient_batch == "same":
                stats |= self._outer_update(inner, outer=batch, agent=agent)
            else:
                self.pending = inner
        stats |= self.targets.explained_variance()
        self.targets = None
        return stats

    # -- the outer step -----------------------------------------------------------------------------------------

    def _outer_update(
        self, inner: InnerProblem, *, outer: ShapingBatch, agent: ActorCritic
    ) -> dict[str, float]:
        """``outer_steps`` ascent steps on φ for the update that produced the current θ from ``inner``."""
        assert self.targets is not None
        config = self.config
        theta = agent.policy_parameters()

        # 1. g_p at the current θ. On the next batch the policy is on-policy (w = 1 in value, ∇w = ∇ log π).
        outer_log_prob, _ = agent.log_prob_entropy(
            outer.obs.flatten(0, 1), outer.actions.flatten(0, 1)
        )
        weights = estimators.importance_weights(
            log_prob=outer_log_prob,
            old_log_prob=outer.log_probs.flatten(),
            max_weight=config.max_importance_weight,
        )
        primary = estimators.standardised_advantages(self.targets.advantages.flatten())
        g_p = implicit.flatten_tensors(
            torch.autograd.grad(
                estimators.primary_surrogate(weights=weights, primary_advantages=primary), theta
            )
        )

        # 2. The inner problem at the current θ: the batch PPO fitted, its log-probs and curvature operator.
        obs = inner.batch.obs.flatten(0, 1)
        log_prob, entropy = agent.log_prob_entropy(obs, inner.batch.actions.flatten(0, 1))
        fisher = (
            implicit.fisher_matvec(agent.kl_from_detached(obs), theta, eta=config.fisher_eta)
            if config.solver == "fisher"
            else None
        )
        stats: dict[str, float] = {}
        for _ in range(config.outer_steps):
            inner_objective = self._inner_objective(inner, log_prob=log_prob, entropy=entropy)
            inner_gradients = implicit.gradient_with_graph(inner_objective, theta)
            matvec = (
                fisher
                if fisher is not None
                else implicit.negated_hessian_matvec(inner_gradients, theta)
            )
            regulariser = self.reward_model.regulariser(
                inner.batch.obs,
                self._reward_action(inner.batch),
                gamma_penalty=config.gamma_penalty,
                bonus_penalty=config.bonus_penalty,
                state_dependence_penalty=config.state_dependence_penalty,
            )
            direct = (
                torch.autograd.grad(
                    regulariser, self.phi, allow_unused=True, materialize_grads=True
                )
                if regulariser.requires_grad
                else None
            )
            # 3-4. u = A⁻¹ g_p, then uᵀB plus the regulariser's direct gradient.
            result = implicit.implicit_gradient(
                outer_gradient=g_p,
                matvec=matvec,
                mixed_vjp=implicit.hessian_phi_theta_vjp(inner_gradients, self.phi),
                solve=self.solve,
                direct_gradients=direct,
                compare_with_identity=config.solver != "identity",
            )
            stats = self._ascend(result, regulariser)
        return stats

    def _inner_objective(
        self, inner: InnerProblem, *, log_prob: torch.Tensor, entropy: torch.Tensor
    ) -> torch.Tensor:
        """L(θ, φ): the objective of PPO's update on ``inner`` as a function of φ (and θ)."""
        context, batch = self.context, inner.batch
        # δ of z_φ centred over the batch inside the graph: no uniform change of z leaks into δ.
        shaped = self.reward_model.shaped_reward(
            batch.primary_rewards,
            self._helpers(batch),
            batch.obs,
            self._reward_action(batch),
            centre="batch",
        )
        if self.config.outer_surrogate == "raw" or self.config.reward_normalisation == "primary":
            # The scale does not depend on φ (raw: by assumption; primary: it is measured on r_p).
            rewards = (shaped * inner.reward_scale).clamp(-context.reward_clip, context.reward_clip)
        else:
            rewards = estimators.scale_following_rewards(
                shaped,
                reward_scale=inner.reward_scale,
                episode_ended=batch.episode_ended,
                gamma=context.gamma,
                reward_clip=context.reward_clip,
            )
        advantages = estimators.shaped_advantages(
            shaped_rewards=rewards,
            values=batch.values,
            next_values=batch.next_values,
            terminated=batch.terminated,
            episode_ended=batch.episode_ended,
            learned_gamma=self.reward_model.learned_gamma(),
            gae_lambda=context.gae_lambda,
        ).flatten()
        old_log_prob = batch.log_probs.flatten()
        if self.config.outer_surrogate == "raw":
            weights = estimators.importance_weights(
                log_prob=log_prob,
                old_log_prob=old_log_prob,
                max_weight=self.config.max_importance_weight,
            )
            return estimators.inner_surrogate(
                weights=weights,
                shaped_advantages=advantages,
                entropy=entropy,
                entropy_coef=context.ent_coef,
            )
        if context.ppo.normalize_advantages:
            advantages = estimators.minibatch_standardised(
                advantages, order=inner.order, minibatch_size=context.ppo.minibatch_size
            )
        return estimators.clipped_inner_surrogate(
            log_prob=log_prob,
            old_log_prob=old_log_prob,
            advantages=advantages,
            clip_coef=context.ppo.clip_coef,
            entropy=entropy,
            entropy_coef=context.ent_coef,
        )

    def _ascend(
        self, result: implicit.ImplicitGradient, regulariser: torch.Tensor
    ) -> dict[str, float]:
        """Clip the meta-gradient's norm and take one Adam ascent step on φ; the step's metrics.

        The evidence per helper, dJ/dz̄_i before clipping, is logged as ``shaping/helper_weight_gradient/<name>``.
        """
        assert self.optimizer is not None
        norm = result.stats["meta_gradient_norm"]
        limit = self.config.outer_max_grad_norm
        factor = limit / norm if limit > 0 and norm > limit else 1.0
        stats: dict[str, float] = {}
        self.optimizer.zero_grad(set_to_none=True)
        for param, ascent in zip(self.phi, result.phi_gradients, strict=True):
            if param is self.reward_model.helper_weight_base:
                stats |= {
                    helper_metric_key("shaping/helper_weight_gradient", name): float(value)
                    for name, value in zip(self.context.helper_names, ascent, strict=True)
                }
            param.grad = (
                -factor * ascent
            )  # Adam minimises; the meta-gradient is an ascent direction.
        self.optimizer.step()
        stats |= {
            "shaping/implicit_grad_norm": norm,
            "shaping/implicit_grad_clipped": float(factor < 1.0),
            "shaping/u_norm": result.stats["u_norm"],
            "shaping/outer_gradient_norm": result.stats["outer_gradient_norm"],
            "shaping/solver_iterations": result.stats["iterations"],
            "shaping/negative_curvature": result.stats["negative_curvature"],
            "shaping/regulariser": float(regulariser.detach()),
        }
        if "cosine_to_identity" in result.stats:
            stats["shaping/meta_gradient_cosine"] = result.stats["cosine_to_identity"]
        if "relative_residual" in result.stats:
            stats["shaping/solver_residual"] = result.stats["relative_residual"]
        return stats

    # -- reporting and checkpoints ------------------------------------------------------------------------------

    def _reward_statistics(self, batch: ShapingBatch) -> dict[str, float]:
        """z_φ per helper over the batch (mean, std, p10, p90, fraction < 0), f_φ mean, std and bound, γ_φ."""
        stats = {"shaping/learned_gamma": self.discount()}
        with torch.no_grad():
            if self.num_helpers:
                weights = self.reward_model.helper_weights(
                    batch.obs, self._reward_action(batch), centre="stored"
                )
                stats |= helper_weight_statistics(weights, self.context.helper_names)
            if self.reward_model.learns_bonus:
                stats |= bonus_reward_statistics(
                    self.reward_model.bonus(batch.obs, self._reward_action(batch))
                )
                stats["shaping/bonus_bound"] = float(self.reward_model.bonus_bound)
        return stats

    def reward_terms(self, batch: ShapingBatch) -> dict[str, torch.Tensor]:
        with torch.no_grad():
            action = self._reward_action(batch)
            terms = {"bonus": self.reward_model.bonus(batch.obs, action)}
            if self.num_helpers:
                terms["helper_weight"] = self.reward_model.helper_weights(
                    batch.obs, action, centre="stored"
                )
        # A view of z̄ made under no_grad still shares the parameter's requires_grad: hand out plain values.
        return {name: term.detach() for name, term in terms.items()}

    def state_dict(self) -> dict[str, Any]:
        return {
            "reward_model": self.reward_model.state_dict(),
            "helper_names": list(self.context.helper_names),
            "mode": self.config.mode,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        model_state = dict(state["reward_model"])
        # Checkpoints from before f_φ was bounded hold no bound: their f is the unbounded network output.
        if self.reward_model.learns_bonus:
            model_state.setdefault("bonus_bound", torch.tensor(math.inf))
        # Checkpoints from before z_φ = z̄ + δ − mean δ: their z was the network output itself.
        if self.reward_model.learns_helper_weights and "helper_weight_base" not in model_state:
            model_state["helper_weight_base"] = torch.zeros(self.num_helpers)
            model_state["helper_weight_centre"] = torch.zeros(self.num_helpers)
        self.reward_model.load_state_dict(model_state)

    def training_state(self) -> dict[str, Any]:
        """φ and its Adam, the r_p scalers, the partition generator and the outer-step counter.

        The outer step queued for the next batch (``pending``) is not kept: a resumed run skips that one step.
        """
        return {
            **super().training_state(),
            "optimizer": None if self.optimizer is None else self.optimizer.state_dict(),
            "primary_scaler": self.primary_critic.scaler.state_dict(),
            "primary_magnitude": self.primary_magnitude.state_dict(),
            "partition_generator": self.partition_generator.get_state(),
            "iterations": self.iterations,
        }

    def load_training_state(self, state: dict[str, Any]) -> None:
        super().load_training_state(state)
        if self.optimizer is not None:
            self.optimizer.load_state_dict(state["optimizer"])
        self.primary_critic.scaler.load_state_dict(state["primary_scaler"])
        self.primary_magnitude.load_state_dict(state["primary_magnitude"])
        self.partition_generator.set_state(state["partition_generator"])
        self.iterations = int(state["iterations"])
        self.pending = None
