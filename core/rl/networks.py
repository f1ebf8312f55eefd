"""The actor-critic: separate policy and value MLPs with orthogonal init (CleanRL), and a numpy mirror for acting.

Acting one step at a time through torch costs tens of microseconds of dispatch overhead per call, as much as a
MuJoCo step. Acting therefore runs on a numpy copy of the policy weights, refreshed after every update; the
log-probabilities PPO needs are recomputed in torch over the whole batch, so the update sees exactly the
distribution it optimises.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

import numpy as np
import torch
from torch import nn

LOG_2PI = math.log(2.0 * math.pi)


def mlp(
    in_dim: int,
    hidden_sizes: Sequence[int],
    out_dim: int,
    *,
    activation: Literal["tanh", "relu"],
    out_gain: float,
) -> nn.Sequential:
    """An MLP with orthogonal weights (gain sqrt 2 for hidden layers, ``out_gain`` for the last) and zero biases."""
    layers: list[nn.Module] = []
    width = in_dim
    for hidden in hidden_sizes:
        layers += [_orthogonal(nn.Linear(width, hidden), math.sqrt(2.0)), _activation(activation)]
        width = hidden
    layers.append(_orthogonal(nn.Linear(width, out_dim), out_gain))
    return nn.Sequential(*layers)


def mlp_forward(net: nn.Sequential, x: torch.Tensor) -> torch.Tensor:
    """``net(x)``, calling each layer's ``forward`` directly: for a 64x64 MLP on a minibatch, ``Module.__call__``'s
    hook handling costs about as much as the arithmetic. Same ops, same result bit for bit; hooks are not run."""
    for layer in net:
        x = layer.forward(x)
    return x


def _orthogonal(layer: nn.Linear, gain: float) -> nn.Linear:
    nn.init.orthogonal_(layer.weight, gain)
    nn.init.zeros_(layer.bias)
    return layer


def _activation(name: Literal["tanh", "relu"]) -> nn.Module:
    return nn.Tanh() if name == "tanh" else nn.ReLU()


class ActorCritic(nn.Module):
    """pi_theta(a|s) (categorical or diagonal Gaussian with state-independent log std) and V(s).

    The critic may carry extra value heads on the same trunk (``value_heads > 1``): head 0 is PPO's V(s) of the
    training reward; head 1, when a method asks for it, is V_p(s) of the primary return, trained by the same
    minibatch steps (``core.rl.ppo.ppo_update``) at almost no extra cost.
    """

    def __init__(
        self,
        *,
        obs_dim: int,
        action_dim: int,
        discrete: bool,
        hidden_sizes: Sequence[int] = (64, 64),
        activation: Literal["tanh", "relu"] = "tanh",
        log_std_init: float = 0.0,
        value_heads: int = 1,
    ) -> None:
        super().__init__()
        if value_heads < 1:
            raise ValueError(f"value_heads must be >= 1, got {value_heads}")
        self.obs_dim = obs_dim
        self.action_dim = action_dim
        self.discrete = discrete
        self.activation_name = activation
        self.value_heads = value_heads
        self.actor = mlp(obs_dim, hidden_sizes, action_dim, activation=activation, out_gain=0.01)
        self.critic = mlp(obs_dim, hidden_sizes, value_heads, activation=activation, out_gain=1.0)
        self.log_std = nn.Parameter(
            torch.full((action_dim,), log_std_init), requires_grad=not discrete
        )

    def policy_parameters(self) -> list[nn.Parameter]:
        """theta: the parameters of pi (actor and log std), without the critic."""
        params = list(self.actor.parameters())
        if not self.discrete:
            params.append(self.log_std)
        return params

    def value(self, obs: torch.Tensor) -> torch.Tensor:
        """V(s) of head 0 (PPO's critic), ``[B, D] -> [B]``."""
        return self.values(obs)[..., 0]

    def values(self, obs: torch.Tensor) -> torch.Tensor:
        """Every value head, ``[B, D] -> [B, value_heads]``."""
        values = mlp_forward(self.critic, obs)
        return values

    def log_prob_entropy(
        self, obs: torch.Tensor, actions: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """log pi(a|s) and the entropy of pi(.|s), each ``[B]``.

        ``actions`` is ``[B]`` int64 for discrete actions, ``[B, A]`` for continuous ones. The Gaussian log-density
        is written out, which is several times cheaper than building a ``torch.distributions`` object per
        minibatch: log N(a; mu, sigma) = -sum_i [(a_i - mu_i)^2 / (2 sigma_i^2) + log sigma_i + log(2 pi) / 2].
        """
        out = mlp_forward(self.actor, obs)
        if self.discrete:
            log_probs = torch.log_softmax(out, dim=-1)
            chosen = log_probs.gather(-1, actions.long().unsqueeze(-1)).squeeze(-1)
            entropy = -(log_probs.exp() * log_probs).sum(-1)
            return chosen, entropy
        log_std = self.log_std.expand_as(out)
        z = (actions - out) * torch.exp(-log_std)
        log_prob = -(0.5 * z.pow(2) + log_std + 0.5 * LOG_2PI).sum(-1)
        entropy = (log_std + 0.5 * (1.0 + LOG_2PI)).sum(-1)
        return log_prob, entropy

    def kl_from_detached(self, obs: torch.Tensor) -> torch.Tensor:
        """mean_s KL(sg(π_θ(·|s)) ‖ π_θ(·|s)): zero in value, its θ-Hessian is the Fisher matrix (TRPO)."""
        out = mlp_forward(self.actor, obs)
        if self.discrete:
            log_probs = torch.log_softmax(out, dim=-1)
            fixed = log_probs.detach()
            return (fixed.exp() * (fixed - log_probs)).sum(-1).mean()
        log_std = self.log_std.expand_as(out)
        fixed_mean, fixed_log_std = out.detach(), log_std.detach()
        # KL(N0 ‖ N1) = log σ1/σ0 + (σ0² + (μ0 − μ1)²) / (2σ1²) − ½, summed over action dimensions.
        kl: torch.Tensor = (
            log_std
            - fixed_log_std
            + (torch.exp(2 * fixed_log_std) + (fixed_mean - out).pow(2))
            / (2 * torch.exp(2 * log_std))
            - 0.5
        )
        return kl.sum(-1).mean()

    def numpy_policy(self) -> NumpyPolicy:
        """A detached numpy copy of pi_theta for fast single-step acting."""
        linears = [m for m in self.actor if isinstance(m, nn.Linear)]
        return NumpyPolicy(
            weights=[layer.weight.detach().cpu().double().numpy().T.copy() for layer in linears],
            biases=[layer.bias.detach().cpu().double().numpy().copy() for layer in linears],
            log_std=self.log_std.detach().cpu().double().numpy().copy(),
            discrete=self.discrete,
            activation=self.activation_name,
        )


class NumpyPolicy:
    """The policy's forward pass in numpy (float64), for acting; sampling draws from a numpy Generator."""

    def __init__(
        self,
        *,
        weights: list[np.ndarray],
        biases: list[np.ndarray],
        log_std: np.ndarray,
        discrete: bool,
        activation: Literal["tanh", "relu"],
    ) -> None:
        self.weights = weights
        self.biases = biases
        self.std = np.exp(log_std)
        self.discrete = discrete
        self.activation = np.tanh if activation == "tanh" else _relu

    def forward(self, obs: np.ndarray) -> np.ndarray:
        """Logits (discrete) or Gaussian means (continuous), ``[B, D] -> [B, A]``."""
        h = obs
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            h = h @ w + b
            if i < last:
                h = self.activation(h)
        return np.asarray(h)

    def act(
        self, obs: np.ndarray, rng: np.random.Generator, *, deterministic: bool = False
    ) -> np.ndarray:
        """Sample actions: ``[B]`` int64 for discrete policies, ``[B, A]`` float64 for continuous ones."""
        out = self.forward(obs)
        if self.discrete:
            if deterministic:
                return np.asarray(np.argmax(out, -1))
            probs = np.exp(out - out.max(-1, keepdims=True))
            cdf = np.cumsum(probs, -1)
            draws = rng.random((out.shape[0], 1)) * cdf[:, -1:]
            return np.asarray(np.minimum(np.sum(cdf < draws, -1), out.shape[-1] - 1))
        if deterministic:
            return out
        sampled: np.ndarray = out + self.std * rng.standard_normal(out.shape)
        return sampled


def _relu(x: np.ndarray) -> np.ndarray:
    return np.asarray(np.maximum(x, 0.0))
