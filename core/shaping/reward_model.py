"""The learned reward r_φ = r_p + Σ_i z_φ,i r_h,i + f_φ with a learned discount γ_φ (Eq. (4)), its regulariser
(Eq. (5), with the deviations docs/method.md states) and the statistics the learner logs."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Literal

import torch
from torch import nn

from core.events import helper_metric_key

RewardMode = Literal["shaping", "intrinsic", "intrinsic_only"]
"""How the inner reward is formed (docs/method.md, "The learned reward"):
``shaping`` (Sec. 4.1, 4.2): r_p + Σ z r_h + f;  ``intrinsic`` (Sec. 4.3, "ours"): r_p + f with no helpers;
``intrinsic_only`` (Sec. 4.3, "ours_aux"): f alone, r_p dropped from the inner reward."""

CentreMode = Literal["batch", "stored"]
"""How the state-dependent part of z_φ is centred: over the batch at hand, or by the mean stored last."""

DEFAULT_HIDDEN_SIZES = (64, 64)
"""Width of the z_φ and f_φ MLPs: CleanRL's PPO networks, tanh activations."""
DEFAULT_PENALTY = 1e-3
"""λ_γ and λ_f of the regulariser (``reward_regulariser``)."""


def _mlp(
    input_dim: int, hidden_sizes: Sequence[int], output_dim: int, *, output_bias: float
) -> nn.Sequential:
    """tanh MLP, orthogonal √2 hidden init (CleanRL), last layer zero weights and constant bias.

    The zero last layer makes the output exactly ``output_bias`` everywhere at init, whatever the input.
    """
    layers: list[nn.Module] = []
    width = input_dim
    for hidden in hidden_sizes:
        linear = nn.Linear(width, hidden)
        nn.init.orthogonal_(linear.weight, gain=math.sqrt(2.0))
        nn.init.zeros_(linear.bias)
        layers += [linear, nn.Tanh()]
        width = hidden
    head = nn.Linear(width, output_dim)
    nn.init.zeros_(head.weight)
    nn.init.constant_(head.bias, output_bias)
    layers.append(head)
    return nn.Sequential(*layers)


class RewardModel(nn.Module):
    """φ: helper weights z_φ(s, a) ∈ ℝ^K, bonus f_φ(s, a) ∈ ℝ and discount γ_φ = σ(ω) (Eq. (4)).

    At init z_φ ≡ 1 (every helper fully trusted), f_φ ≡ 0 and γ_φ = the task γ, so the first inner reward is
    the naive r_p + Σ r_h. z_φ is unbounded so a helper can be faded (z → 0) or flipped (z < 0). It has two parts:

        z_φ,i(s, a) = z̄_i + δ_i(s, a) − mean_D δ_i

    z̄_i, one number per helper, is the helper's weight (what the verdict reads); δ_i, an MLP with a zero last
    layer, is where the learner trusts it more or less than that, centred over the states D the policy visits
    (the batch being scored; for a single state, the mean stored from the last batch). So the mean of z over the
    batch IS z̄, and z̄ moves only with the meta-gradient of a uniform change of the helper's weight, which is
    exactly zero for a helper that only rescales the reward (PPO is indifferent to scale); a state-dependent δ
    cannot drag the mean along when the policy's state distribution shifts. f_φ is bounded:
    f_φ = c tanh(g_φ(s, a) / c) with g_φ an MLP and c = ``bonus_bound`` (a buffer the learner ties to the scale
    of r_p; ``inf`` gives the unbounded f = g of older checkpoints). A switched-off part is a constant
    (z = 1, f = 0, γ_φ = task γ) and owns no parameters.

    Inputs are batched over any leading shape ``[...]`` (``[B]`` or ``[T, N]``): observations ``[..., obs_dim]``
    (normalised, as the policy sees them), actions ``[...]`` integer indices when built with ``num_actions``
    (one-hot encoded here) or ``[..., action_dim]`` floats when built with ``action_dim``.
    """

    fixed_gamma: torch.Tensor
    bonus_bound: torch.Tensor
    helper_weight_centre: torch.Tensor

    def __init__(
        self,
        *,
        obs_dim: int,
        num_helpers: int,
        num_actions: int | None = None,
        action_dim: int | None = None,
        hidden_sizes: Sequence[int] = DEFAULT_HIDDEN_SIZES,
        mode: RewardMode = "shaping",
        learn_helper_weights: bool = True,
        state_dependent_weights: bool = True,
        learn_bonus: bool = False,
        learn_gamma: bool = False,
        task_gamma: float = 0.99,
    ) -> None:
        """Build the reward model.

        Args:
            obs_dim: observation size.
            num_helpers: K, the number of helper rewards (0 for the intrinsic modes).
            num_actions: for discrete actions (one-hot inputs); give exactly one of num_actions, action_dim.
            action_dim: for continuous actions ``[..., action_dim]``.
            hidden_sizes: MLP widths for z_φ and f_φ.
            mode: ``shaping``, ``intrinsic`` or ``intrinsic_only`` (see ``RewardMode``).
            learn_helper_weights: learn z_φ (else z ≡ 1).
            state_dependent_weights: z_φ = z̄ + δ(s, a) − mean δ (else z_φ = z̄, one weight per helper).
            learn_bonus: learn f_φ (else f ≡ 0); required by the intrinsic modes.
            learn_gamma: learn γ_φ = σ(ω) (else γ_φ ≡ task_gamma).
            task_gamma: the environment's discount, the init of γ_φ, in (0, 1).

        Raises:
            ValueError: on inconsistent arguments, naming them.
        """
        super().__init__()
        if (num_actions is None) == (action_dim is None):
            raise ValueError(
                f"give exactly one of num_actions (discrete) or action_dim (continuous); "
                f"got num_actions={num_actions}, action_dim={action_dim}"
            )
        if not 0.0 < task_gamma < 1.0:
            raise ValueError(
                f"task_gamma must be in (0, 1) so that logit(γ) exists, got {task_gamma}"
            )
        if mode not in ("shaping", "intrinsic", "intrinsic_only"):
            raise ValueError(
                f"mode must be 'shaping', 'intrinsic' or 'intrinsic_only', got {mode!r}"
            )
        if mode != "shaping" and not learn_bonus:
            raise ValueError(f"mode={mode!r} learns the intrinsic reward f_φ: set learn_bonus=True")
        if obs_dim < 1 or num_helpers < 0:
            raise ValueError(
                f"need obs_dim >= 1 and num_helpers >= 0, got {obs_dim}, {num_helpers}"
            )
        self.obs_dim = obs_dim
        self.num_helpers = num_helpers
        self.num_actions = num_actions
        self.action_dim = num_actions if num_actions is not None else action_dim
        assert self.action_dim is not None
        self.mode: RewardMode = mode
        self.task_gamma = task_gamma
        input_dim = obs_dim + self.action_dim
        learns_weights = learn_helper_weights and num_helpers > 0
        # z̄ (one weight per helper, 1 at init) and the state-dependent deviation δ (0 at init).
        self.helper_weight_base = nn.Parameter(torch.ones(num_helpers)) if learns_weights else None
        self.helper_weight_net = (
            _mlp(input_dim, hidden_sizes, num_helpers, output_bias=0.0)
            if learns_weights and state_dependent_weights
            else None
        )
        # mean_D δ of the last batch scored: the centre of δ where no batch is at hand (one state, a rollout).
        self.register_buffer(
            "helper_weight_centre", torch.zeros(num_helpers), persistent=learns_weights
        )
        self.bonus_net = _mlp(input_dim, hidden_sizes, 1, output_bias=0.0) if learn_bonus else None
        # ω = logit(γ): 0.99 -> 4.595. When fixed, γ is a non-persistent buffer: no parameter, but it follows
        # .to(device) / .double() like the networks do.
        self.gamma_logit = (
            nn.Parameter(torch.tensor(math.log(task_gamma / (1.0 - task_gamma))))
            if learn_gamma
            else None
        )
        self.register_buffer("fixed_gamma", torch.tensor(task_gamma), persistent=False)
        # c of f = c tanh(g / c); saved with a learned f so a checkpoint reproduces the f it trained with.
        self.register_buffer("bonus_bound", torch.tensor(math.inf), persistent=learn_bonus)

    def set_bonus_bound(self, bound: float) -> None:
        """Set c > 0 of f_φ = c tanh(g_φ / c) (``math.inf``: unbounded)."""
        if not bound > 0:
            raise ValueError(f"the bound of f_phi must be > 0, got {bound}")
        self.bonus_bound.fill_(bound)

    @classmethod
    def for_spaces(cls, observation_space: Any, action_space: Any, **kwargs: Any) -> RewardModel:
        """Build from gymnasium spaces: ``Discrete(n)`` gives one-hot actions, ``Box`` continuous ones.

        ``kwargs`` are the remaining keyword arguments of ``__init__`` (num_helpers, switches, task_gamma, ...).
        """
        obs_dim = math.prod(observation_space.shape)
        if hasattr(action_space, "n") and not action_space.shape:
            return cls(obs_dim=obs_dim, num_actions=int(action_space.n), **kwargs)
        return cls(obs_dim=obs_dim, action_dim=math.prod(action_space.shape), **kwargs)

    @property
    def learns_helper_weights(self) -> bool:
        return self.helper_weight_base is not None

    @property
    def learns_bonus(self) -> bool:
        return self.bonus_net is not None

    @property
    def learns_gamma(self) -> bool:
        return self.gamma_logit is not None

    def _inputs(self, obs_norm: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """[obs, action] ``[..., obs_dim + action_dim]``, actions one-hot when discrete."""
        if obs_norm.shape[-1] != self.obs_dim:
            raise ValueError(f"obs_norm must be [..., {self.obs_dim}], got {tuple(obs_norm.shape)}")
        if self.num_actions is not None:
            if action.shape != obs_norm.shape[:-1]:
                raise ValueError(
                    f"discrete action must be [...] indices matching obs {tuple(obs_norm.shape[:-1])}, "
                    f"got {tuple(action.shape)}"
                )
            encoded = nn.functional.one_hot(action.long(), self.num_actions).to(obs_norm.dtype)
        else:
            if action.shape != (*obs_norm.shape[:-1], self.action_dim):
                raise ValueError(
                    f"continuous action must be [..., {self.action_dim}] matching obs "
                    f"{tuple(obs_norm.shape[:-1])}, got {tuple(action.shape)}"
                )
            encoded = action.to(obs_norm.dtype)
        return torch.cat([obs_norm, encoded], dim=-1)

    def helper_weights(
        self, obs_norm: torch.Tensor, action: torch.Tensor, *, centre: CentreMode = "batch"
    ) -> torch.Tensor:
        """z_φ(s, a) = z̄ + δ(s, a) − mean δ, ``[..., K]``; ones without parameters when switched off.

        ``centre="batch"`` centres δ over the given states (a batch the policy collected, in the graph);
        ``"stored"`` subtracts the mean stored by ``store_helper_weight_centre`` (any states, e.g. one step).
        """
        if self.helper_weight_base is None:
            return obs_norm.new_ones((*obs_norm.shape[:-1], self.num_helpers))
        base = self.helper_weight_base.to(obs_norm.dtype)
        if self.helper_weight_net is None:
            return base.expand(*obs_norm.shape[:-1], self.num_helpers)
        deviation: torch.Tensor = self.helper_weight_net(self._inputs(obs_norm, action))
        if centre == "batch":
            offset = deviation.reshape(-1, self.num_helpers).mean(0)
        else:
            offset = self.helper_weight_centre.to(deviation.dtype)
        return base + deviation - offset

    def helper_weight_deviation(
        self, obs_norm: torch.Tensor, action: torch.Tensor
    ) -> torch.Tensor | None:
        """δ(s, a) − mean δ over the given states, ``[..., K]`` (None without a state-dependent part)."""
        if self.helper_weight_net is None:
            return None
        deviation: torch.Tensor = self.helper_weight_net(self._inputs(obs_norm, action))
        return deviation - deviation.reshape(-1, self.num_helpers).mean(0)

    def store_helper_weight_centre(self, obs_norm: torch.Tensor, action: torch.Tensor) -> None:
        """Remember mean δ over a batch, the centre ``helper_weights(..., centre="stored")`` uses."""
        if self.helper_weight_net is None:
            return
        with torch.no_grad():
            deviation = self.helper_weight_net(self._inputs(obs_norm, action))
            self.helper_weight_centre.copy_(deviation.reshape(-1, self.num_helpers).mean(0))

    def bonus(self, obs_norm: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """f_φ(s, a) = c tanh(g_φ(s, a) / c), ``[...]``, in (−c, c); zeros without parameters when switched off."""
        if self.bonus_net is None:
            return obs_norm.new_zeros(obs_norm.shape[:-1])
        raw = self.bonus_net(self._inputs(obs_norm, action)).squeeze(-1)
        bound = self.bonus_bound.to(raw.dtype)
        return raw if torch.isinf(bound) else bound * torch.tanh(raw / bound)

    def learned_gamma(self) -> torch.Tensor:
        """γ_φ = σ(ω) ∈ (0, 1), a 0-d tensor (a constant equal to the task γ when not learned).

        Note: in float32, σ(ω) rounds to exactly 1 once ω ≳ 17 (γ > 1 − 6e-8); its penalty keeps ω away.
        """
        if self.gamma_logit is None:
            return self.fixed_gamma
        return torch.sigmoid(self.gamma_logit)

    def shaped_reward(
        self,
        primary_reward: torch.Tensor,
        helper_rewards: torch.Tensor | None,
        obs_norm: torch.Tensor,
        action: torch.Tensor,
        *,
        centre: CentreMode = "batch",
    ) -> torch.Tensor:
        """r_φ = r_p + Σ_i z_φ,i(s, a) r_h,i + f_φ(s, a) (Eq. (4)); r_p is dropped in mode ``intrinsic_only``.

        Args:
            primary_reward: r_p, ``[...]``.
            helper_rewards: r_h, ``[..., K]`` (None allowed when K = 0).
            obs_norm: normalised observations ``[..., obs_dim]``.
            action: ``[...]`` indices (discrete) or ``[..., action_dim]``.
            centre: how δ of z_φ is centred (``helper_weights``).

        Returns:
            r_φ, ``[...]``, with a graph to φ (differentiate it through in-graph GAE).
        """
        batch_shape = obs_norm.shape[:-1]
        if primary_reward.shape != batch_shape:
            raise ValueError(
                f"primary_reward must be {tuple(batch_shape)}, got {tuple(primary_reward.shape)}"
            )
        reward = (
            torch.zeros_like(primary_reward) if self.mode == "intrinsic_only" else primary_reward
        )
        if self.num_helpers > 0:
            if helper_rewards is None or helper_rewards.shape != (*batch_shape, self.num_helpers):
                got = None if helper_rewards is None else tuple(helper_rewards.shape)
                raise ValueError(
                    f"helper_rewards must be {(*batch_shape, self.num_helpers)}, got {got}"
                )
            weights = self.helper_weights(obs_norm, action, centre=centre)
            reward = reward + (weights * helper_rewards).sum(dim=-1)
        if self.bonus_net is not None:
            reward = reward + self.bonus(obs_norm, action)
        return reward

    def forward(
        self,
        primary_reward: torch.Tensor,
        helper_rewards: torch.Tensor | None,
        obs_norm: torch.Tensor,
        action: torch.Tensor,
    ) -> torch.Tensor:
        """Same as ``shaped_reward`` (δ centred over the batch)."""
        return self.shaped_reward(primary_reward, helper_rewards, obs_norm, action)

    def regulariser(
        self,
        obs_norm: torch.Tensor,
        action: torch.Tensor,
        *,
        gamma_penalty: float = DEFAULT_PENALTY,
        bonus_penalty: float = DEFAULT_PENALTY,
        state_dependence_penalty: float = 0.0,
    ) -> torch.Tensor:
        """The regulariser of the learned parts only (see ``reward_regulariser``), a 0-d tensor to MAXIMISE."""
        bound = float(self.bonus_bound)
        return reward_regulariser(
            learned_gamma=self.learned_gamma() if self.learns_gamma else None,
            task_gamma=self.task_gamma,
            bonus_reward=self.bonus(obs_norm, action) if self.learns_bonus else None,
            bonus_scale=bound if math.isfinite(bound) else 1.0,
            helper_weight_deviation=self.helper_weight_deviation(obs_norm, action)
            if state_dependence_penalty
            else None,
            gamma_penalty=gamma_penalty,
            bonus_penalty=bonus_penalty,
            state_dependence_penalty=state_dependence_penalty,
        )


def reward_regulariser(
    *,
    learned_gamma: torch.Tensor | None,
    task_gamma: float,
    bonus_reward: torch.Tensor | None,
    bonus_scale: float = 1.0,
    helper_weight_deviation: torch.Tensor | None = None,
    gamma_penalty: float = DEFAULT_PENALTY,
    bonus_penalty: float = DEFAULT_PENALTY,
    state_dependence_penalty: float = 0.0,
) -> torch.Tensor:
    """R(φ) = −λ_γ (γ_φ − γ)² − λ_f mean_t (f_φ / c)² − λ_δ mean_t Σ_i (δ_i − mean δ_i)², added to J_p and MAXIMISED.

    Deviations from Eq. (5) as printed (−λ_γ γ_φ² + λ_f σ(f_φ²)), stated in docs/method.md: maximised, the
    printed λ_f term rewards a non-zero f (σ(f²) grows from 0.5 toward 1) and −λ_γ γ_φ² pulls γ_φ toward 0; neither
    holds the learned reward back (on delayed Hopper f_φ grew to +1.8 per step). Here f pays a quadratic price
    for its size relative to the scale c of r_p, and γ_φ for its distance from the task discount γ, so both stay
    at their init unless the primary return pays for moving them. The last term lets z_φ stray from z̄ across
    states only where the primary return pays for it: a state-dependent weight on a constant helper is a free
    learned bonus, and without a price it couples z̄ to whatever that bonus does. A part given as None
    contributes nothing.

    Args:
        learned_gamma: γ_φ, 0-d, or None.
        task_gamma: γ, the task discount γ_φ is pulled toward.
        bonus_reward: f_φ over the batch, ``[...]``, or None.
        bonus_scale: c > 0, the scale f is measured in (the bound of f).
        helper_weight_deviation: δ − mean δ over the batch, ``[..., K]``, or None.
        gamma_penalty: λ_γ.
        bonus_penalty: λ_f (λ_r in the paper).
        state_dependence_penalty: λ_δ.
    """
    reference = learned_gamma if learned_gamma is not None else bonus_reward
    total = torch.zeros(()) if reference is None else reference.new_zeros(())
    if learned_gamma is not None:
        total = total - gamma_penalty * (learned_gamma - task_gamma).square()
    if bonus_reward is not None:
        total = total - bonus_penalty * (bonus_reward / bonus_scale).square().mean()
    if helper_weight_deviation is not None:
        deviation = helper_weight_deviation.reshape(-1, helper_weight_deviation.shape[-1])
        total = total - state_dependence_penalty * deviation.square().sum(-1).mean()
    return total


def helper_weight_statistics(
    helper_weights: torch.Tensor, helper_names: Sequence[str] | None = None
) -> dict[str, float]:
    """Per-helper z_φ over the batch: mean, std, 10th and 90th percentiles, fraction < 0 (a flip).

    The dashboard plots them; the verdict (``core.shaping.verdict``) reads the mean and std.

    Args:
        helper_weights: z_φ, ``[..., K]``.
        helper_names: K names for the keys; defaults to "0".."K−1".

    Returns:
        ``shaping/helper_weight_{mean,std,p10,p90,flipped_fraction}/<name>`` per helper.
    """
    num_helpers = helper_weights.shape[-1]
    names = (
        [str(index) for index in range(num_helpers)] if helper_names is None else list(helper_names)
    )
    if len(names) != num_helpers:
        raise ValueError(f"{len(names)} helper names for {num_helpers} helper weights")
    flat = helper_weights.detach().reshape(-1, num_helpers).double()
    stats: dict[str, float] = {}
    if flat.shape[0] == 0:
        return stats
    quantiles = torch.quantile(
        flat, torch.tensor([0.1, 0.9], dtype=flat.dtype, device=flat.device), dim=0
    )
    for index, name in enumerate(names):
        column = flat[:, index]
        values = {
            "shaping/helper_weight_mean": float(column.mean()),
            "shaping/helper_weight_std": float(column.std(correction=0)),
            "shaping/helper_weight_p10": float(quantiles[0, index]),
            "shaping/helper_weight_p90": float(quantiles[1, index]),
            "shaping/helper_weight_flipped_fraction": float((column < 0).double().mean()),
        }
        stats |= {helper_metric_key(key, name): value for key, value in values.items()}
    return stats


def bonus_reward_statistics(bonus_reward: torch.Tensor) -> dict[str, float]:
    """f_φ over the batch: ``shaping/bonus_reward_mean`` and ``shaping/bonus_reward_std`` (population std)."""
    flat = bonus_reward.detach().reshape(-1).double()
    return {
        "shaping/bonus_reward_mean": float(flat.mean()),
        "shaping/bonus_reward_std": float(flat.std(correction=0)),
    }
