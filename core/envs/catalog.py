"""The env ids RewardLab lists, without Gymnasium: the CLI's help and the API's catalog read them."""

from __future__ import annotations

CONTINUOUS_CARTPOLE_ID = "ContinuousCartPole-v0"

LISTED_ENV_IDS: tuple[str, ...] = (
    "CartPole-v1",
    CONTINUOUS_CARTPOLE_ID,
    "Hopper-v5",
    "HalfCheetah-v5",
    "Walker2d-v5",
)
"""The environments RewardLab lists and tests; any other registered Gymnasium id also works by name."""


def list_env_ids() -> tuple[str, ...]:
    """The env ids RewardLab lists in its UI and tests."""
    return LISTED_ENV_IDS
