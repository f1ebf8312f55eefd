"""DPBA, dynamic potential-based advice (Harutyunyan et al. 2015): turn any helper into a potential Φ(s, a).

Φ(s, a) is learned by on-policy TD (SARSA) on the NEGATED helper, and PPO trains on

    r_p + F,   F_t = γ Φ(s_{t+1}, a_{t+1}) − Φ(s_t, a_t)    (F_t = −Φ(s_t, a_t) at termination).

At the TD fixed point Φ(s, a) = −r_h(s, a) + γ E_π[Φ(s', a')], so E_π[F | s, a] = r_h(s, a): the advice is the
helper in expectation, delivered as a potential difference. Several helpers are summed into one r_h.

The next action a'. Inside a batch it is the action the policy really took next (SARSA). Where none was taken,
at a time-limit truncation (the final observation is never acted on) and at the batch's last row (its next
action belongs to the next batch), Φ(s', a') is replaced by its expectation under the current policy:
Σ_a π(a|s') Φ(s', a) for discrete actions (expected SARSA, exact) and Φ(s', μ(s')) at the policy's mean action,
clipped to the action bounds, for continuous ones. Both are deterministic, so no sampler is needed. The policy
is the agent handed to ``after_policy_update``; before the first update Φ ≡ 0 (zero-initialised last layer),
so the missing a' cannot matter there.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from core.baselines.configs import DPBAConfig
from core.baselines.potentials import PotentialShaping
from core.rl.adam import Adam
from core.rl.networks import ActorCritic, mlp
from core.rl.transform import ShapingBatch, TransformContext

# -- the math --------------------------------------------------------------------------------------------------


def sarsa_targets(
    *,
    negated_helper: torch.Tensor,
    next_potentials: torch.Tensor,
    terminated: torch.Tensor,
    gamma: float,
) -> torch.Tensor:
    """y_t = −r_h,t + γ (1 − term_t) Φ(s_{t+1}, a_{t+1}), the on-policy TD target of the potential.

    Args:
        negated_helper: −r_h,t, ``[...]``.
        next_potentials: Φ(s_{t+1}, a_{t+1}) (or its expectation over a' where a' was not taken), ``[...]``.
        terminated: ``[...]`` 0/1; a terminal state's potential is 0 (a truncated one bootstraps).
        gamma: the discount of the potential, the task's.

    Returns:
        y, ``[...]``, detached.
    """
    not_terminal = 1.0 - terminated.to(negated_helper.dtype)
    return (negated_helper + gamma * not_terminal * next_potentials).detach()


def expected_potential(candidate_potentials: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """Φ(s', a') averaged over candidate next actions: Σ_m w_m Φ(s', a'_m), ``[..., M] -> [...]``.

    A taken next action is one candidate with weight 1 (or, for discrete actions, every action with one-hot
    weights); an untaken one is every action weighted by π(·|s') (discrete) or the mean action (continuous).
    """
    if candidate_potentials.shape != weights.shape:
        raise ValueError(
            f"candidate_potentials {tuple(candidate_potentials.shape)} and weights "
            f"{tuple(weights.shape)} must match"
        )
    return (candidate_potentials * weights).sum(-1)


def fit_potential(
    *,
    potential: nn.Module,
    optimizer: Adam,
    inputs: torch.Tensor,
    next_candidates: torch.Tensor,
    next_weights: torch.Tensor,
    negated_helper: torch.Tensor,
    terminated: torch.Tensor,
    gamma: float,
    steps: int,
) -> float:
    """Semi-gradient TD on ½ mean (Φ(x_t) − y_t)², y_t from ``sarsa_targets`` with the current Φ, ``steps`` times.

    Args:
        potential: Φ, ``[B, F] -> [B, 1]``.
        optimizer: over Φ's parameters.
        inputs: x_t = [s_t, a_t] features, ``[B, F]``.
        next_candidates: [s_{t+1}, a'_m] features, ``[B, M, F]``.
        next_weights: w_m of each candidate, ``[B, M]`` (rows sum to 1).
        negated_helper: −r_h,t, ``[B]``.
        terminated: ``[B]`` 0/1.
        gamma: the discount.
        steps: Adam steps.

    Returns:
        The root-mean-square TD error before the last step.
    """
    rms_error = 0.0
    for _ in range(steps):
        with torch.no_grad():
            next_potentials = expected_potential(
                potential(next_candidates).squeeze(-1), next_weights
            )
        targets = sarsa_targets(
            negated_helper=negated_helper,
            next_potentials=next_potentials,
            terminated=terminated,
            gamma=gamma,
        )
        errors = potential(inputs).squeeze(-1) - targets
        loss = 0.5 * errors.pow(2).mean()
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        rms_error = float(errors.detach().pow(2).mean().sqrt())
    return rms_error


# -- the transform ---------------------------------------------------------------------------------------------


class DPBAShaping(PotentialShaping):
    """PPO on r_p + γ Φ(s', a') − Φ(s, a), Φ learned by SARSA on −Σ_i r_h,i after every PPO update."""

    def __init__(self, context: TransformContext, config: DPBAConfig) -> None:
        super().__init__(context)
        self.config = config
        env = context.env
        self.discrete = env.action_kind == "discrete"
        feature_dim = env.num_actions if self.discrete else env.action_dim
        assert feature_dim is not None
        self.potential = mlp(
            env.obs_dim + feature_dim,
            config.potential_hidden_sizes,
            1,
            activation="tanh",
            out_gain=1.0,
        ).to(context.device)
        last = self.potential[-1]
        assert isinstance(last, nn.Linear)
        nn.init.zeros_(last.weight)  # Φ ≡ 0 at init: no advice before anything is learned
        self.optimizer = Adam(
            self.potential.parameters(), lr=config.potential_learning_rate, eps=1e-5
        )
        self.agent: ActorCritic | None = None
        """The policy that acts next (set after each update); gives a' where none was taken."""

    # -- candidates for the next action ------------------------------------------------------------------------

    def _boundary_candidates(
        self, next_obs: torch.Tensor, taken_features: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Candidate a' at s' with no next action taken: π-weighted actions or the mean action, ``[B, M, F]``."""
        batch = next_obs.shape[0]
        env = self.context.env
        if self.discrete:
            assert env.num_actions is not None
            eye = torch.eye(env.num_actions, device=next_obs.device)
            actions = eye.expand(batch, -1, -1)
            if self.agent is None:
                weights = taken_features  # repeat the last action (only before the first update)
            else:
                with torch.no_grad():
                    weights = torch.softmax(self.agent.actor(next_obs), dim=-1)
            features = torch.cat(
                [next_obs.unsqueeze(1).expand(-1, env.num_actions, -1), actions], -1
            )
            return features, weights
        if self.agent is None:
            mean_action = taken_features
        else:
            with torch.no_grad():
                mean_action = self.agent.actor(next_obs)
            low = torch.as_tensor(env.action_low, device=next_obs.device, dtype=mean_action.dtype)
            high = torch.as_tensor(env.action_high, device=next_obs.device, dtype=mean_action.dtype)
            mean_action = torch.maximum(torch.minimum(mean_action, high), low)
        features = torch.cat([next_obs, mean_action], -1).unsqueeze(1)
        return features, torch.ones(batch, 1, device=next_obs.device)

    def _next_candidates(self, batch: ShapingBatch) -> tuple[torch.Tensor, torch.Tensor]:
        """Flat ``[T·N, M, F]`` candidates for (s_{t+1}, a_{t+1}) and their ``[T·N, M]`` weights."""
        steps, n = batch.primary_rewards.shape
        obs, feats = batch.obs, batch.action_features
        boundary_x, boundary_w = self._boundary_candidates(
            batch.next_obs.flatten(0, 1), feats.flatten(0, 1)
        )
        # The action really taken at t + 1, where step t + 1 continues the same episode in this batch.
        taken = torch.cat([obs, feats], -1)
        has_next = torch.zeros(steps, n, dtype=torch.bool, device=obs.device)
        has_next[:-1] = batch.episode_ended[:-1] == 0
        next_taken = torch.zeros_like(taken)
        next_taken[:-1] = taken[1:]
        has_next, next_taken = has_next.flatten(), next_taken.flatten(0, 1)
        if self.discrete:
            # Same M candidates (every action); a taken a' has one-hot weights.
            taken_weights = feats.new_zeros(steps, n, feats.shape[-1])
            taken_weights[:-1] = feats[1:]
            weights = torch.where(has_next.unsqueeze(-1), taken_weights.flatten(0, 1), boundary_w)
            return boundary_x, weights
        candidates = torch.where(has_next[:, None, None], next_taken.unsqueeze(1), boundary_x)
        return candidates, boundary_w

    # -- what PPO sees -----------------------------------------------------------------------------------------

    def potentials(self, batch: ShapingBatch) -> tuple[torch.Tensor, torch.Tensor]:
        """Φ(s, a) of each step and the expected Φ(s', a') of where it arrives (−Φ(s, a) at termination follows)."""
        steps, n = batch.primary_rewards.shape
        inputs = torch.cat([batch.obs, batch.action_features], -1).flatten(0, 1)
        candidates, weights = self._next_candidates(batch)
        with torch.no_grad():
            potentials = self.potential(inputs).squeeze(-1).reshape(steps, n)
            next_potentials = expected_potential(
                self.potential(candidates).squeeze(-1), weights
            ).reshape(steps, n)
        return potentials, next_potentials

    # -- learning the potential --------------------------------------------------------------------------------

    def after_policy_update(
        self, *, batch: ShapingBatch, agent: ActorCritic, reward_scale: float
    ) -> dict[str, float]:
        del reward_scale  # Φ learns the raw helper; PPO scales r_p + F as a whole
        self.agent = agent
        shaping, potentials = self.shaping(batch)
        stats = {
            "shaping/potential_mean": float(potentials.mean()),
            "shaping/shaping_reward_mean": float(shaping.mean()),
        }
        if batch.helper_rewards.shape[-1] == 0:
            return stats  # no helper, no advice: Φ stays 0
        candidates, weights = self._next_candidates(batch)
        stats["shaping/potential_td_error"] = fit_potential(
            potential=self.potential,
            optimizer=self.optimizer,
            inputs=torch.cat([batch.obs, batch.action_features], -1).flatten(0, 1),
            next_candidates=candidates,
            next_weights=weights,
            negated_helper=-batch.helper_rewards.sum(-1).flatten(),
            terminated=batch.terminated.flatten(),
            gamma=self.context.gamma,
            steps=self.config.potential_steps,
        )
        return stats

    def state_dict(self) -> dict[str, Any]:
        return {"potential": self.potential.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.potential.load_state_dict(state["potential"])

    def training_state(self) -> dict[str, Any]:
        return {**super().training_state(), "optimizer": self.optimizer.state_dict()}

    def load_training_state(self, state: dict[str, Any]) -> None:
        super().load_training_state(state)
        self.optimizer.load_state_dict(state["optimizer"])
