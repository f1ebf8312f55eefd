"""The paper's helper rewards as named expressions, with where each comes from (docs/method.md §9-10).

Each preset is plain text in the expression language (:mod:`core.rewards.expression`), so the UI can show it,
a designer can edit it, and it is compiled and validated exactly like a typed helper.

Thresholds, measured on CartPole-v1 (50 episodes each; the pole angle ``theta`` ends an episode beyond
±0.2095 rad):

=================================  ===================  ==========================
                                   random policy        balancing controller
=================================  ===================  ==========================
steps with ``abs(theta) < 0.05``   41 %                 100 %
steps with ``abs(theta) > 0.1``    36 %                 0 %
=================================  ===================  ==========================

"Near upright" is ``abs(theta) < 0.05`` rad (2.9 degrees, a quarter of the termination angle): a balancing
policy is there on essentially every step, so the harmful penalty conflicts with r_p on every step of a good
policy, while a random policy meets it on 41 % of its steps, so the signal is present from the first
rollout. "Leaning far" is ``abs(theta) > 0.1`` rad (5.7 degrees, about half the termination angle): where a
random policy spends a third of its steps and a balancing one never goes, so penalising it agrees with r_p.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

CARTPOLE_ENV_IDS: tuple[str, ...] = ("CartPole-v1", "ContinuousCartPole-v0")
MUJOCO_ENV_IDS: tuple[str, ...] = ("Hopper-v5", "HalfCheetah-v5", "Walker2d-v5")

NEAR_UPRIGHT_RAD = 0.05
"""``abs(theta)`` below this is "near upright" (see the module docstring for the measurement)."""
LEANING_FAR_RAD = 0.1
"""``abs(theta)`` above this is "leaning far"."""
CARTPOLE_HELPER_SIZE = 0.1
"""Size of the CartPole penalties and bonus: the paper's -0.1, a tenth of CartPole's +1 per step."""
PD_PUSH = "theta + 0.5 * theta_dot"
"""The push of a PD controller on the pole: right when positive. As a policy it balances CartPole-v1 for 500
steps (10 of 10 episodes, measured)."""
RANDOM_FUNCTION = "sign(sin(97.3 * x + 53.1 * x_dot + 311.7 * theta + 71.9 * theta_dot))"
"""A fixed, deterministic function of the CartPole state in {-1, 1} that carries no information about r_p."""

TORQUE_WEIGHTS: Mapping[str, float] = MappingProxyType(
    {"Hopper-v5": 1.0, "HalfCheetah-v5": 1.0, "Walker2d-v5": 1.0}
)
"""w of the torque helper w * (0.25 - mean(abs(action))) per task.

The paper (Sec. 4.2) takes the helper from Tessler et al. (2019) through Hu et al. (2020) and only says w is
task-specific; docs/method.md §10 asks for w "of the order of the per-step primary reward". All three tasks have
actions in [-1, 1]^L, so 0.25 - mean|a| lies in [-0.75, 0.25] and is -0.25 per step under a uniformly random
policy. Their primary rewards per step, measured under random actions (3,000 steps, seed 0), are
0.82 ± 0.54 (Hopper-v5), -0.28 ± 0.66 (HalfCheetah-v5) and 0.08 ± 0.59 (Walker2d-v5); Hopper's and
Walker2d's include a healthy bonus of 1 per step, and trained policies collect a few units per step. w = 1
makes the helper as large as one standard deviation of the early primary reward and a fraction of a trained
policy's, on all three tasks: large enough to matter, too small to dominate r_p. HalfCheetah's own control
cost (0.1 * sum a^2) is already 100 times Hopper's, but that cost penalises torque quadratically and
weakly near 0, while the helper's target is the 0.25 mean torque, so the same w is kept for comparability.
"""


@dataclass(frozen=True)
class HelperPreset:
    """A named helper-reward expression of the paper, with the environments it is meant for."""

    name: str
    """Key in :data:`HELPER_PRESETS`."""
    expression: str
    """The helper in the expression language."""
    env_ids: tuple[str, ...]
    """Environments it is written for (it validates on each)."""
    description: str
    """What it rewards, in one sentence, for the UI."""
    provenance: str
    """Where it comes from and why its constants are what they are."""


def _torque_preset(task: str, env_id: str) -> HelperPreset:
    weight = TORQUE_WEIGHTS[env_id]
    return HelperPreset(
        name=f"torque_{task}",
        expression=f"{weight!r} * (0.25 - mean(abs(action)))",
        env_ids=(env_id,),
        description=(
            f"Rewards a mean absolute torque below 0.25 and penalises one above it (w = {weight:g})."
        ),
        provenance=(
            "Paper Sec. 4.2 (after Hu et al. 2020, BiPaRS), shaping reward of Tessler et al. 2019 (RCPO): "
            "f(s, a) = w (0.25 - (1/L) sum_i |a_i|). w is ours: of the order of the per-step primary "
            "reward (see TORQUE_WEIGHTS)."
        ),
    )


_PRESETS = (
    HelperPreset(
        name="cartpole_harmful",
        expression="-0.1 * (abs(theta) < 0.05)",
        env_ids=CARTPOLE_ENV_IDS,
        description="-0.1 on every step the pole is near upright (|theta| < 0.05 rad): works against r_p.",
        provenance=(
            "Paper Sec. 4.1, harmful helper: '-0.1 when the deviation angle of the pole becomes small'. "
            "The 0.05 rad threshold is ours (see the presets module docstring). Expected outcome: the "
            "learned weight z turns negative (docs/method.md §9)."
        ),
    ),
    HelperPreset(
        name="cartpole_helpful_bonus",
        expression="0.1 * (abs(theta) < 0.05)",
        env_ids=CARTPOLE_ENV_IDS,
        description="+0.1 on every step the pole is near upright (|theta| < 0.05 rad): agrees with r_p.",
        provenance=(
            "A control (docs/method.md §9): the harmful helper with its sign flipped. Expected "
            "outcome: z stays above 1."
        ),
    ),
    HelperPreset(
        name="cartpole_helpful_penalty",
        expression="-0.1 * (abs(theta) > 0.1)",
        env_ids=CARTPOLE_ENV_IDS,
        description="-0.1 on every step the pole leans far (|theta| > 0.1 rad): a penalty that agrees with r_p.",
        provenance=(
            "A control (docs/method.md §9): a helpful penalty, so that an estimator biased toward "
            "flipping every penalty is caught. Expected outcome: z stays positive. The 0.1 rad threshold "
            "is ours (see the presets module docstring)."
        ),
    ),
    HelperPreset(
        name="cartpole_random",
        expression="rand()",
        env_ids=CARTPOLE_ENV_IDS,
        description="A uniform draw in [-1, 1] on every step: carries no information.",
        provenance=(
            "Paper Sec. 4.1, random helper: 'a random reward function with values in [-1,1]', drawn from "
            "the run's seeded generator. Expected outcome: z is faded toward 0 or used only where it happens "
            "to help."
        ),
    ),
    HelperPreset(
        name="random",
        expression="rand()",
        env_ids=(*CARTPOLE_ENV_IDS, *MUJOCO_ENV_IDS),
        description="A uniform draw in [-1, 1] on every step, for any environment.",
        provenance="Paper Sec. 4.1's random helper, offered on every listed environment.",
    ),
    HelperPreset(
        name="cartpole_harmful_pd",
        expression=f"-1 * (action[0] == ({PD_PUSH} > 0))",
        env_ids=("CartPole-v1",),
        description="-1 whenever the agent pushes the way a PD controller on theta and theta_dot would: "
        "strongly harmful, since that controller balances.",
        provenance=(
            "BARFI's harmful-helper test (Gupta et al. 2023), as the truthful-weights issue states it. The "
            f"PD controller pushes right when {PD_PUSH} > 0; as a policy it balances CartPole-v1 for 500 "
            "steps in 10 of 10 episodes (measured). Naive shaping with it pays +1 per step for the wrong "
            "push and 0 for the right one. Expected outcome: flipped, or at least turned off."
        ),
    ),
    HelperPreset(
        name="continuous_cartpole_harmful_pd",
        expression=f"-1 * (action[0] * ({PD_PUSH}) > 0)",
        env_ids=("ContinuousCartPole-v0",),
        description="-1 whenever the push has the sign a PD controller on theta and theta_dot would give.",
        provenance="The continuous form of cartpole_harmful_pd: the action's sign is the push's direction.",
    ),
    HelperPreset(
        name="cartpole_random_function",
        expression=RANDOM_FUNCTION,
        env_ids=CARTPOLE_ENV_IDS,
        description="A fixed pseudo-random function of the state, +1 or -1: no information about r_p, but "
        "the same value in the same state (unlike rand()).",
        provenance=(
            "The truthful-weights issue's random helper: a fixed random function of the state, not fresh "
            "noise each step. High-frequency sines of the state variables. Expected outcome: z fades "
            "toward 0."
        ),
    ),
    HelperPreset(
        name="constant_plus",
        expression="0.5",
        env_ids=CARTPOLE_ENV_IDS,
        description="+0.5 on every step: on CartPole, where r_p = 1 per step, only a rescaling of r_p.",
        provenance="A scale-only control of the truthful-weights issue. Expected outcome: z stays near 1.",
    ),
    HelperPreset(
        name="constant_minus",
        expression="-0.5",
        env_ids=CARTPOLE_ENV_IDS,
        description="-0.5 on every step: on CartPole only a rescaling of r_p (every reward becomes 0.5).",
        provenance="A scale-only control of the truthful-weights issue. Expected outcome: z stays near 1.",
    ),
    _torque_preset("hopper", "Hopper-v5"),
    _torque_preset("halfcheetah", "HalfCheetah-v5"),
    _torque_preset("walker2d", "Walker2d-v5"),
)

HELPER_PRESETS: Mapping[str, HelperPreset] = MappingProxyType(
    {preset.name: preset for preset in _PRESETS}
)
"""The paper's helpers, and the helpers of known value, by name: ``cartpole_harmful``,
``cartpole_helpful_bonus``, ``cartpole_helpful_penalty``, ``cartpole_random``, ``random``,
``cartpole_harmful_pd``, ``continuous_cartpole_harmful_pd``, ``cartpole_random_function``, ``constant_plus``,
``constant_minus``, ``torque_hopper``, ``torque_halfcheetah``, ``torque_walker2d``."""
