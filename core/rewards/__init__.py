"""Helper rewards: the expression language designers type, its compiler, and the paper's presets.

>>> from core.envs.registry import describe_env
>>> helper = compile_helper_reward("-0.1 * (abs(theta) < 0.05)", describe_env("CartPole-v1"))
>>> output = helper(batch)          # batch: HelperInputs of B transitions -> output.values has shape (B,)

The names below are imported on first use, so the presets (``core.rewards.presets``) load without numpy.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from core._lazy import lazy_exports

if TYPE_CHECKING:  # the same names, for type checkers and editors
    from core.rewards.errors import HelperRewardError
    from core.rewards.expression import (
        HELPER_FUNCTIONS,
        MAX_EXPONENT,
        OUTPUT_BOUND,
        HelperFunction,
        HelperInputs,
        HelperOutput,
        HelperReward,
        compile_helper_reward,
    )
    from core.rewards.presets import HELPER_PRESETS, HelperPreset
    from core.rewards.source import MAX_SOURCE_CHARS
    from core.rewards.validation import sample_helper_inputs, validate_helper_reward

_PUBLIC: dict[str, tuple[str, str]] = {
    "HelperRewardError": ("core.rewards.errors", "HelperRewardError"),
    "HELPER_FUNCTIONS": ("core.rewards.expression", "HELPER_FUNCTIONS"),
    "MAX_EXPONENT": ("core.rewards.expression", "MAX_EXPONENT"),
    "OUTPUT_BOUND": ("core.rewards.expression", "OUTPUT_BOUND"),
    "HelperFunction": ("core.rewards.expression", "HelperFunction"),
    "HelperInputs": ("core.rewards.expression", "HelperInputs"),
    "HelperOutput": ("core.rewards.expression", "HelperOutput"),
    "HelperReward": ("core.rewards.expression", "HelperReward"),
    "compile_helper_reward": ("core.rewards.expression", "compile_helper_reward"),
    "HELPER_PRESETS": ("core.rewards.presets", "HELPER_PRESETS"),
    "HelperPreset": ("core.rewards.presets", "HelperPreset"),
    "MAX_SOURCE_CHARS": ("core.rewards.source", "MAX_SOURCE_CHARS"),
    "sample_helper_inputs": ("core.rewards.validation", "sample_helper_inputs"),
    "validate_helper_reward": ("core.rewards.validation", "validate_helper_reward"),
}

__all__ = [
    "HELPER_FUNCTIONS",
    "HELPER_PRESETS",
    "MAX_EXPONENT",
    "MAX_SOURCE_CHARS",
    "OUTPUT_BOUND",
    "HelperFunction",
    "HelperInputs",
    "HelperOutput",
    "HelperPreset",
    "HelperReward",
    "HelperRewardError",
    "compile_helper_reward",
    "sample_helper_inputs",
    "validate_helper_reward",
]

__getattr__, __dir__ = lazy_exports(__name__, globals(), _PUBLIC)
