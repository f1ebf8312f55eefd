"""Potential-based shaping F = γ Φ(next) − Φ(now) (Ng et al. 1999), the formula DPBA and dynamic PBRS share."""

from __future__ import annotations

import torch

from core.rl.transform import RewardTransform, ShapingBatch


def potential_based_shaping(
    *,
    potentials: torch.Tensor,
    next_potentials: torch.Tensor,
    terminated: torch.Tensor,
    gamma: float,
) -> torch.Tensor:
    """F_t = γ (1 − term_t) Φ_{t+1} − Φ_t, with the potential of a terminal state fixed at 0.

    A truncated step (time limit, or the batch's last row) is not terminal: it bootstraps through
    ``next_potentials``, exactly as GAE bootstraps the critic there.

    Args:
        potentials: Φ_t of the state (or state-action pair) the step starts from, ``[T, N]``.
        next_potentials: Φ_{t+1} of where the step arrives, ``[T, N]`` (ignored where terminated).
        terminated: ``[T, N]`` 0/1 or booleans.
        gamma: the discount PPO uses.

    Returns:
        F, ``[T, N]``.
    """
    if not potentials.shape == next_potentials.shape == terminated.shape:
        raise ValueError(
            f"shape mismatch: potentials {tuple(potentials.shape)}, next_potentials "
            f"{tuple(next_potentials.shape)}, terminated {tuple(terminated.shape)}"
        )
    not_terminal = 1.0 - terminated.to(potentials.dtype)
    return gamma * not_terminal * next_potentials - potentials


class PotentialShaping(RewardTransform):
    """PPO on r_p + F, F = γ Φ(next) − Φ(now): what DPBA and dynamic PBRS share. A method says what the
    potentials of a batch's steps are (:meth:`potentials`); the shaping and the training reward follow."""

    def potentials(self, batch: ShapingBatch) -> tuple[torch.Tensor, torch.Tensor]:
        """(Φ_t, Φ_{t+1}) of every step of ``batch``, each ``[T, N]``, without a graph."""
        raise NotImplementedError

    def shaping(self, batch: ShapingBatch) -> tuple[torch.Tensor, torch.Tensor]:
        """(F, Φ_t) of ``batch``, each ``[T, N]``: F_t = γ (1 − term_t) Φ_{t+1} − Φ_t."""
        potentials, next_potentials = self.potentials(batch)
        shaping = potential_based_shaping(
            potentials=potentials,
            next_potentials=next_potentials,
            terminated=batch.terminated,
            gamma=self.context.gamma,
        )
        return shaping, potentials

    def training_rewards(self, batch: ShapingBatch) -> torch.Tensor:
        """r_p + F."""
        shaping, _ = self.shaping(batch)
        return batch.primary_rewards + shaping
