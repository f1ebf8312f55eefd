"""The helper-reward language: accepted expressions equal hand-written numpy, errors point at the right text,
presets validate on their environments."""

from __future__ import annotations

import pickle
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
import torch

from core.envs.catalog import list_env_ids
from core.envs.registry import describe_env
from core.envs.variables import EnvDescription
from core.rewards import (
    HELPER_FUNCTIONS,
    HELPER_PRESETS,
    OUTPUT_BOUND,
    HelperInputs,
    HelperOutput,
    HelperRewardError,
    compile_helper_reward,
    sample_helper_inputs,
    validate_helper_reward,
)
from core.rewards.presets import TORQUE_WEIGHTS

BATCH = 257  # odd, so nothing lines up with a power of two by accident


class Columns:
    """The batch as a reference sees it: ``v.obs``, ``v.theta``, ``v.next_theta``, ... (numpy, float64)."""

    def __init__(self, inputs: HelperInputs, env: EnvDescription) -> None:
        self.obs = inputs.obs
        self.action = inputs.action
        self.next_obs = inputs.next_obs
        self.t = inputs.t
        self.done = inputs.done
        for scalar in env.scalars:
            setattr(self, scalar.name, inputs.obs[:, scalar.index])
            setattr(self, f"next_{scalar.name}", inputs.next_obs[:, scalar.index])

    def __getattr__(self, name: str) -> Any:  # only reached for names the env lacks: a test bug
        raise AttributeError(name)


def random_inputs(env: EnvDescription, seed: int = 0, batch: int = BATCH) -> HelperInputs:
    """Random float64 transitions with both signs, exact zeros and values near the thresholds we use."""
    rng = np.random.default_rng(seed)
    obs = rng.normal(scale=1.5, size=(batch, env.obs_dim))
    next_obs = rng.normal(scale=1.5, size=(batch, env.obs_dim))
    obs[::17] = 0.0  # exact zeros: log, division and sign edge cases
    if env.action_kind == "discrete":
        assert env.num_actions is not None
        action = rng.integers(0, env.num_actions, size=(batch, 1)).astype(np.float64)
    else:
        action = rng.uniform(-1.0, 1.0, size=(batch, env.action_dim))
    t = rng.integers(0, 500, size=batch).astype(np.float64)
    done = (rng.random(batch) < 0.1).astype(np.float64)
    return HelperInputs(obs=obs, action=action, next_obs=next_obs, t=t, done=done)


def made_safe(raw: np.ndarray | float, batch: int) -> tuple[np.ndarray, int, int]:
    """The documented output contract, by hand: non-finite -> 0 (counted), then clip (counted)."""
    values = np.broadcast_to(np.asarray(raw, dtype=np.float64), (batch,)).copy()
    nonfinite = ~np.isfinite(values)
    values[nonfinite] = 0.0
    clipped = np.abs(values) > OUTPUT_BOUND
    return np.clip(values, -OUTPUT_BOUND, OUTPUT_BOUND), int(nonfinite.sum()), int(clipped.sum())


Reference = Callable[[Columns], Any]

CARTPOLE_CASES: list[tuple[str, Reference]] = [
    ("x + theta", lambda v: v.x + v.theta),
    ("x - theta", lambda v: v.x - v.theta),
    ("x * theta", lambda v: v.x * v.theta),
    ("x / theta", lambda v: v.x / v.theta),
    ("theta ** 2", lambda v: v.theta**2),
    ("theta ** -1", lambda v: v.theta**-1.0),
    ("x ** 0.5", lambda v: v.x**0.5),
    ("x ** (1 / 3)", lambda v: v.x ** (1 / 3)),
    ("theta ** 16", lambda v: v.theta**16),
    ("-theta", lambda v: -v.theta),
    ("+theta", lambda v: v.theta),
    ("- -theta", lambda v: v.theta),
    ("abs(theta)", lambda v: np.abs(v.theta)),
    ("sqrt(x)", lambda v: np.sqrt(v.x)),
    ("exp(x)", lambda v: np.exp(v.x)),
    ("log(x)", lambda v: np.log(v.x)),
    ("sin(x)", lambda v: np.sin(v.x)),
    ("cos(x)", lambda v: np.cos(v.x)),
    ("tan(x)", lambda v: np.tan(v.x)),
    ("tanh(x)", lambda v: np.tanh(v.x)),
    ("sign(x)", lambda v: np.sign(v.x)),
    ("clip(x, -0.5, 0.5)", lambda v: np.clip(v.x, -0.5, 0.5)),
    ("clip(x, theta, theta + 1)", lambda v: np.minimum(np.maximum(v.x, v.theta), v.theta + 1)),
    ("where(x > 0, theta, x_dot)", lambda v: np.where(v.x > 0, v.theta, v.x_dot)),
    ("where(x, 1, 2)", lambda v: np.where(v.x != 0, 1.0, 2.0)),
    ("min(x, theta)", lambda v: np.minimum(v.x, v.theta)),
    ("max(x, theta)", lambda v: np.maximum(v.x, v.theta)),
    ("max(x, 0)", lambda v: np.maximum(v.x, 0.0)),
    ("max(obs)", lambda v: v.obs.max(axis=1)),
    ("min(obs)", lambda v: v.obs.min(axis=1)),
    ("mean(obs)", lambda v: v.obs.mean(axis=1)),
    ("sum(obs)", lambda v: v.obs.sum(axis=1)),
    ("norm(obs)", lambda v: np.linalg.norm(v.obs, axis=1)),
    ("x < theta", lambda v: (v.x < v.theta) * 1.0),
    ("x <= 0", lambda v: (v.x <= 0) * 1.0),
    ("x > 0", lambda v: (v.x > 0) * 1.0),
    ("x >= theta", lambda v: (v.x >= v.theta) * 1.0),
    ("x == 0", lambda v: (v.x == 0) * 1.0),
    ("x != 0", lambda v: (v.x != 0) * 1.0),
    ("-1 < x < 1", lambda v: ((v.x > -1) & (v.x < 1)) * 1.0),
    (
        "x < theta < x_dot >= 0",
        lambda v: ((v.x < v.theta) & (v.theta < v.x_dot) & (v.x_dot >= 0)) * 1.0,
    ),
    ("x > 0 and theta > 0", lambda v: ((v.x > 0) & (v.theta > 0)) * 1.0),
    ("x > 0 or theta > 0 or t > 250", lambda v: ((v.x > 0) | (v.theta > 0) | (v.t > 250)) * 1.0),
    ("not x > 0", lambda v: (~(v.x > 0)) * 1.0),
    ("x and theta", lambda v: ((v.x != 0) & (v.theta != 0)) * 1.0),
    ("theta if x > 0 else -theta", lambda v: np.where(v.x > 0, v.theta, -v.theta)),
    ("1 if x else 0", lambda v: (v.x != 0) * 1.0),
    ("obs[2] - theta", lambda v: np.zeros_like(v.theta)),
    ("obs[-1] + obs[-4]", lambda v: v.theta_dot + v.x),
    ("next_theta - theta", lambda v: v.next_theta - v.theta),
    ("next_obs[0] * 2", lambda v: v.next_obs[:, 0] * 2),
    ("action[0]", lambda v: v.action[:, 0]),
    ("action[0] * 2 - 1", lambda v: v.action[:, 0] * 2 - 1),
    ("t / 100", lambda v: v.t / 100),
    ("done * 5", lambda v: v.done * 5),
    ("mean(abs(next_obs - obs))", lambda v: np.abs(v.next_obs - v.obs).mean(axis=1)),
    ("sum(obs * 2 + 1)", lambda v: (v.obs * 2 + 1).sum(axis=1)),
    ("max(obs - theta)", lambda v: (v.obs - v.theta[:, None]).max(axis=1)),
    ("sum(where(obs > 0, obs, 0))", lambda v: np.where(v.obs > 0, v.obs, 0).sum(axis=1)),
    ("1e6 * x", lambda v: 1e6 * v.x),
    ("1 / (x - x)", lambda v: 1 / (v.x - v.x)),
    ("0.5", lambda v: 0.5),
    ("2 ** 3 * x + (1 / 2) * theta", lambda v: 8 * v.x + 0.5 * v.theta),
    ("True + False * x", lambda v: 1.0 + 0 * v.x),
    ("x if 1 else theta", lambda v: v.x),
    ("-0.1 * (abs(theta) < 0.05)", lambda v: -0.1 * (np.abs(v.theta) < 0.05)),
    (
        "# the harmful helper, multi-line\n-0.1 * (\n    abs(theta) < 0.05  # rad\n)",
        lambda v: -0.1 * (np.abs(v.theta) < 0.05),
    ),
]

HOPPER_CASES: list[tuple[str, Reference]] = [
    ("mean(abs(action))", lambda v: np.abs(v.action).mean(axis=1)),
    ("1.0 * (0.25 - mean(abs(action)))", lambda v: 0.25 - np.abs(v.action).mean(axis=1)),
    ("norm(action)", lambda v: np.linalg.norm(v.action, axis=1)),
    ("max(abs(action))", lambda v: np.abs(v.action).max(axis=1)),
    ("min(action)", lambda v: v.action.min(axis=1)),
    ("sum(action ** 2)", lambda v: (v.action**2).sum(axis=1)),
    (
        "torso_x_vel - 0.001 * sum(action * action)",
        lambda v: v.torso_x_vel - 0.001 * (v.action**2).sum(axis=1),
    ),
    ("where(torso_z > 1.2, 1, 0) * torso_x_vel", lambda v: (v.torso_z > 1.2) * v.torso_x_vel),
    ("sum(clip(action, -0.5, 0.5))", lambda v: np.clip(v.action, -0.5, 0.5).sum(axis=1)),
    ("mean(max(action, 0.5))", lambda v: np.maximum(v.action, 0.5).mean(axis=1)),
    ("mean(min(action, -action))", lambda v: np.minimum(v.action, -v.action).mean(axis=1)),
    ("mean(torso_x_vel * action)", lambda v: (v.torso_x_vel[:, None] * v.action).mean(axis=1)),
    ("sum(action > 0)", lambda v: (v.action > 0).sum(axis=1) * 1.0),
    ("sum(not action)", lambda v: (v.action == 0).sum(axis=1) * 1.0),
    (
        "sum(action if torso_z > 0 else -action)",
        lambda v: np.where(v.torso_z[:, None] > 0, v.action, -v.action).sum(axis=1),
    ),
    ("next_torso_x_vel - torso_x_vel", lambda v: v.next_torso_x_vel - v.torso_x_vel),
    ("obs[10] + obs[-11]", lambda v: v.foot_angle_vel + v.torso_z),
    (
        "sqrt(torso_z) + log(abs(foot_angle_vel))",
        lambda v: np.sqrt(v.torso_z) + np.log(np.abs(v.foot_angle_vel)),
    ),
    ("exp(-abs(torso_angle))", lambda v: np.exp(-np.abs(v.torso_angle))),
    (
        "norm(next_obs - obs) / (1 + t)",
        lambda v: np.linalg.norm(v.next_obs - v.obs, axis=1) / (1 + v.t),
    ),
    (
        "max(sin(obs)) - min(cos(next_obs))",
        lambda v: np.sin(v.obs).max(axis=1) - np.cos(v.next_obs).min(axis=1),
    ),
    (
        "sum(sign(action) * tanh(action))",
        lambda v: (np.sign(v.action) * np.tanh(v.action)).sum(axis=1),
    ),
    ("mean(tan(action) ** 2)", lambda v: (np.tan(v.action) ** 2).mean(axis=1)),
    ("done * -1 + (t == 0)", lambda v: -v.done + (v.t == 0)),
]

CASES = [("CartPole-v1", source, ref) for source, ref in CARTPOLE_CASES] + [
    ("Hopper-v5", source, ref) for source, ref in HOPPER_CASES
]
CASE_IDS = [f"{env_id}:{source}" for env_id, source, _ in CASES]


@pytest.mark.parametrize(("env_id", "source", "reference"), CASES, ids=CASE_IDS)
def test_accepted_expression_equals_numpy_reference(
    env_id: str, source: str, reference: Reference
) -> None:
    env = describe_env(env_id)
    inputs = random_inputs(env)
    helper = compile_helper_reward(source, env)
    output = helper(inputs)

    with np.errstate(all="ignore"):
        expected, expected_nonfinite, expected_clipped = made_safe(
            reference(Columns(inputs, env)), BATCH
        )
    assert isinstance(output.values, np.ndarray)
    assert output.values.shape == (BATCH,)
    assert output.values.dtype == np.float64
    np.testing.assert_allclose(output.values, expected, rtol=1e-12, atol=1e-12)
    assert (output.num_nonfinite, output.num_clipped) == (expected_nonfinite, expected_clipped)


def test_every_function_of_the_language_is_covered_by_a_reference_case() -> None:
    sources = " ".join(source for _, source, _ in CASES)
    missing = [name for name in HELPER_FUNCTIONS if name != "rand" and f"{name}(" not in sources]
    assert missing == []


# -- output contract ---------------------------------------------------------------------------------------


def test_constant_expression_is_broadcast_to_the_batch() -> None:
    env = describe_env("CartPole-v1")
    output = compile_helper_reward("0.25", env)(random_inputs(env, batch=5))
    np.testing.assert_array_equal(output.values, np.full(5, 0.25))


def test_output_never_aliases_the_inputs() -> None:
    env = describe_env("CartPole-v1")
    inputs = random_inputs(env)
    before = inputs.obs.copy()
    output = compile_helper_reward("theta", env)(inputs)
    output.values[:] = 123.0
    np.testing.assert_array_equal(inputs.obs, before)


def test_nonfinite_values_become_zero_and_are_counted() -> None:
    env = describe_env("CartPole-v1")
    inputs = random_inputs(env)
    output = compile_helper_reward("log(x)", env)(inputs)
    negative_or_zero = inputs.obs[:, 0] <= 0  # log(0) = -inf, log(<0) = NaN
    assert output.num_nonfinite == int(negative_or_zero.sum()) > 0
    assert np.all(output.values[negative_or_zero] == 0.0)
    assert np.all(np.isfinite(output.values))


def test_large_values_are_clipped_to_the_bound_and_counted() -> None:
    env = describe_env("CartPole-v1")
    inputs = random_inputs(env)
    output = compile_helper_reward("exp(100 * x)", env)(inputs)
    assert np.max(np.abs(output.values)) == OUTPUT_BOUND
    assert output.num_clipped + output.num_nonfinite == int(
        np.sum(100 * inputs.obs[:, 0] > np.log(OUTPUT_BOUND))
    )


def test_division_by_a_constant_zero_folds_to_nonfinite_not_an_exception() -> None:
    env = describe_env("CartPole-v1")
    output = compile_helper_reward("1 / 0 + 0 ** -1 + sqrt(-1)", env)(random_inputs(env, batch=3))
    assert output.num_nonfinite == 3
    np.testing.assert_array_equal(output.values, np.zeros(3))


def test_empty_batch_gives_an_empty_output() -> None:
    env = describe_env("Hopper-v5")
    output = compile_helper_reward("mean(abs(action)) + rand()", env)(
        random_inputs(env, batch=0), rng=np.random.default_rng(0)
    )
    assert output == HelperOutput(values=output.values, num_nonfinite=0, num_clipped=0)
    assert output.values.shape == (0,)


def test_float32_numpy_inputs_are_evaluated_in_float64() -> None:
    env = describe_env("CartPole-v1")
    inputs = random_inputs(env)
    as_float32 = HelperInputs(*(np.asarray(field, dtype=np.float32) for field in inputs))
    output = compile_helper_reward("theta / 3", env)(as_float32)
    assert output.values.dtype == np.float64
    np.testing.assert_array_equal(output.values, as_float32.obs[:, 2].astype(np.float64) / 3)


def test_discrete_action_may_be_given_as_a_flat_index_array() -> None:
    env = describe_env("CartPole-v1")
    inputs = random_inputs(env)
    flat = inputs._replace(action=inputs.action[:, 0].astype(np.int64))
    helper = compile_helper_reward("action[0] * 2 - 1", env)
    np.testing.assert_array_equal(helper(flat).values, helper(inputs).values)


@pytest.mark.parametrize(
    ("field", "bad"),
    [
        ("obs", np.zeros((4, 5))),
        ("action", np.zeros((4, 2))),
        ("t", np.zeros((4, 1))),
        ("done", np.zeros(3)),
    ],
)
def test_malformed_inputs_raise_a_plain_value_error(field: str, bad: np.ndarray) -> None:
    env = describe_env("CartPole-v1")
    inputs = random_inputs(env, batch=4)._replace(**{field: bad})
    with pytest.raises(ValueError, match=field) as caught:
        compile_helper_reward("theta", env)(inputs)
    assert not isinstance(caught.value, HelperRewardError)  # a caller's bug, not the designer's


def test_tensor_inputs_are_refused_as_a_caller_error() -> None:
    env = describe_env("CartPole-v1")
    inputs = random_inputs(env, batch=4)
    with pytest.raises(ValueError, match="HelperInputs must be numpy arrays, got Tensor"):
        compile_helper_reward("theta", env)(inputs._replace(obs=torch.as_tensor(inputs.obs)))


# -- rand() ------------------------------------------------------------------------------------------------


def test_rand_is_uniform_in_minus_one_one_per_row_and_seeded() -> None:
    env = describe_env("CartPole-v1")
    helper = compile_helper_reward("rand()", env)
    assert helper.uses_random
    inputs = random_inputs(env, batch=20_000)
    first = helper(inputs, rng=np.random.default_rng(7)).values
    again = helper(inputs, rng=np.random.default_rng(7)).values
    np.testing.assert_array_equal(first, again)
    assert first.min() >= -1.0 and first.max() <= 1.0
    assert (
        abs(first.mean()) < 0.03 and abs(first.var() - 1 / 3) < 0.02
    )  # U[-1, 1]: mean 0, variance 1/3
    other = helper(inputs, rng=np.random.default_rng(8)).values
    assert not np.array_equal(first, other)


def test_each_rand_call_draws_separately() -> None:
    env = describe_env("CartPole-v1")
    output = compile_helper_reward("rand() - rand()", env)(
        random_inputs(env), rng=np.random.default_rng(0)
    )
    assert np.count_nonzero(output.values) == BATCH


def test_rand_without_a_generator_is_a_caller_error() -> None:
    env = describe_env("CartPole-v1")
    helper = compile_helper_reward("0.1 * rand()", env)
    with pytest.raises(ValueError, match="rng"):
        helper(random_inputs(env))
    assert not compile_helper_reward("theta", env).uses_random


# -- errors ------------------------------------------------------------------------------------------------

ERROR_CASES: list[tuple[str, str, str, str | None]] = [
    # (env_id, source, a fragment of the message, the text the error must underline)
    ("CartPole-v1", "thetaa + 1", "did you mean 'theta'", "thetaa"),
    ("CartPole-v1", "Theta", "did you mean 'theta'?", "Theta"),
    ("CartPole-v1", "x + pole_angle", "unknown name 'pole_angle'", "pole_angle"),
    ("CartPole-v1", "sqr(theta)", "unknown function 'sqr'; did you mean 'sqrt'", "sqr"),
    ("CartPole-v1", "clip(theta, 1)", "clip() takes 3 arguments", "clip(theta, 1)"),
    ("CartPole-v1", "abs(x, theta)", "abs() takes 1 argument", "abs(x, theta)"),
    ("CartPole-v1", "rand(1)", "rand() takes 0 arguments", "rand(1)"),
    ("CartPole-v1", "min(x, theta, 1)", "min() takes 1 or 2 arguments", "min(x, theta, 1)"),
    ("CartPole-v1", "np.abs(theta)", "attribute access is not allowed", ".abs"),
    ("CartPole-v1", "x + theta.real", "attribute access is not allowed", ".real"),
    ("CartPole-v1", "obs[4]", "index 4 is out of range for obs on CartPole-v1", "4"),
    ("CartPole-v1", "obs[-5] * 2", "out of range", "-5"),
    ("CartPole-v1", "action[1]", "out of range for action", "1"),
    ("CartPole-v1", "x ** theta", "exponent must be a constant", "theta"),
    ("CartPole-v1", "x ** 17", "exponent 17 is too large", "17"),
    ("CartPole-v1", "x ** -(4 * 5)", "exponent -20 is too large", "-(4 * 5)"),
    ("CartPole-v1", "max(theta)", "reduces a vector", "max(theta)"),
    ("CartPole-v1", "2 * obs", "vector of 4 numbers per step", "2 * obs"),
    ("Hopper-v5", "sum(obs - action)", "different lengths (11 and 3)", "obs - action"),
    ("CartPole-v1", "theta(1)", "'theta' is a variable, not a function", "theta"),
    ("CartPole-v1", "abs + 1", "'abs' is a function", "abs"),
    ("CartPole-v1", "theta[0]", "'theta' is one number per step", "theta[0]"),
    ("CartPole-v1", "x // 2", "operator '//' is not allowed", "x // 2"),
    ("CartPole-v1", "x ^ 2", "for powers use **", "x ^ 2"),
    ("CartPole-v1", "theta +", "syntax error", ""),
    ("CartPole-v1", "abs(theta", "'(' was never closed", "("),
    ("CartPole-v1", "x) + (theta", "unmatched ')'", ")"),
    ("CartPole-v1", "abs(theta]", "closing ']' does not match the opening '('", "]"),
    ("CartPole-v1", "x +\n", "syntax error", ""),
    ("CartPole-v1", "x = 1", "syntax error", None),
    ("CartPole-v1", "", "empty", ""),
    ("CartPole-v1", "  # just a comment", "empty", "  # just a comment"),
    # Multi-line sources, CRLF line ends and non-ASCII comments map to character offsets of the whole text.
    ("CartPole-v1", "x +\n  (theta *\n   yy)", "unknown name 'yy'", "yy"),
    ("CartPole-v1", "x\n + theta\n * yy  # no brackets needed", "unknown name 'yy'", "yy"),
    ("CartPole-v1", "x +\n\n  * 2", "syntax error", "*"),
    ("CartPole-v1", "x +\r\n  thetaa", "did you mean 'theta'", "thetaa"),
    ("CartPole-v1", "# θ is the pole angle, ω its speed\nthetaa", "did you mean 'theta'", "thetaa"),
    ("CartPole-v1", "(x  # größe\n + obs[9])", "out of range", "9"),
    ("CartPole-v1", "(x  # größe\n + * 2)", "syntax error", "*"),
    ("CartPole-v1", "x + θ", "not allowed outside a comment", "θ"),
]


@pytest.mark.parametrize(("env_id", "source", "fragment", "underlined"), ERROR_CASES)
def test_refusal_names_the_problem_and_points_at_it(
    env_id: str, source: str, fragment: str, underlined: str | None
) -> None:
    with pytest.raises(HelperRewardError) as caught:
        compile_helper_reward(source, describe_env(env_id))
    error = caught.value
    assert fragment in error.message
    assert str(error) == error.message
    assert 0 <= error.offset <= error.end_offset <= len(source)
    if underlined is not None:
        assert source[error.offset : error.end_offset] == underlined


def test_syntax_error_at_the_end_of_the_text_points_at_its_end() -> None:
    source = "theta +"
    with pytest.raises(HelperRewardError) as caught:
        compile_helper_reward(source, describe_env("CartPole-v1"))
    assert caught.value.offset == len(source)


def test_error_survives_pickling_and_has_a_json_form() -> None:
    error = HelperRewardError("unknown name 'q'", 3, 4)
    restored = pickle.loads(pickle.dumps(error))
    assert (restored.message, restored.offset, restored.end_offset) == ("unknown name 'q'", 3, 4)
    assert error.to_dict() == {"message": "unknown name 'q'", "offset": 3, "end_offset": 4}
    assert isinstance(error, ValueError)


def test_compiled_helper_pickles_by_recompiling() -> None:
    env = describe_env("Hopper-v5")
    helper = compile_helper_reward(HELPER_PRESETS["torque_hopper"].expression, env)
    restored = pickle.loads(pickle.dumps(helper))
    inputs = random_inputs(env)
    assert (restored.source, restored.env_id) == (helper.source, "Hopper-v5")
    np.testing.assert_array_equal(restored(inputs).values, helper(inputs).values)


# -- presets and validation ----------------------------------------------------------------------------------

PRESET_ENV_PAIRS = [
    (name, env_id) for name, preset in HELPER_PRESETS.items() for env_id in preset.env_ids
]


def test_the_papers_presets_exist_with_provenance() -> None:
    expected = {
        "cartpole_harmful",
        "cartpole_random",
        "random",
        "torque_hopper",
        "torque_halfcheetah",
        "torque_walker2d",
        "cartpole_helpful_bonus",
        "cartpole_helpful_penalty",
    }
    assert expected <= set(HELPER_PRESETS)
    for name, preset in HELPER_PRESETS.items():
        assert preset.name == name
        assert preset.description and preset.provenance and preset.env_ids
        assert set(preset.env_ids) <= set(list_env_ids())
    assert HELPER_PRESETS["cartpole_harmful"].env_ids == ("CartPole-v1", "ContinuousCartPole-v0")
    for task, env_id in [
        ("hopper", "Hopper-v5"),
        ("halfcheetah", "HalfCheetah-v5"),
        ("walker2d", "Walker2d-v5"),
    ]:
        assert HELPER_PRESETS[f"torque_{task}"].expression.startswith(repr(TORQUE_WEIGHTS[env_id]))


@pytest.mark.parametrize(("name", "env_id"), PRESET_ENV_PAIRS)
def test_every_preset_validates_on_each_of_its_environments(name: str, env_id: str) -> None:
    helper = validate_helper_reward(env_id, HELPER_PRESETS[name].expression)
    assert helper.env_id == env_id
    batch = sample_helper_inputs(env_id)
    output = helper(batch, rng=np.random.default_rng(0))
    assert output.num_nonfinite == 0 and output.num_clipped == 0


def test_every_listed_environment_has_a_preset() -> None:
    covered = {env_id for name, env_id in PRESET_ENV_PAIRS if name != "random"}
    assert set(list_env_ids()) <= covered


def test_cartpole_presets_fire_on_the_documented_thresholds() -> None:
    env = describe_env("CartPole-v1")
    obs = np.zeros((4, 4))
    obs[:, 2] = [0.0, 0.049, 0.07, -0.2]  # upright, just inside 0.05, between, leaning far
    inputs = HelperInputs(
        obs=obs, action=np.zeros((4, 1)), next_obs=obs, t=np.zeros(4), done=np.zeros(4)
    )

    def values(name: str) -> list[float]:
        return compile_helper_reward(HELPER_PRESETS[name].expression, env)(inputs).values.tolist()

    assert values("cartpole_harmful") == [-0.1, -0.1, 0.0, 0.0]
    assert values("cartpole_helpful_bonus") == [0.1, 0.1, 0.0, 0.0]
    assert values("cartpole_helpful_penalty") == [0.0, 0.0, 0.0, -0.1]


def test_torque_preset_is_weight_times_quarter_minus_mean_abs_torque() -> None:
    env = describe_env("Walker2d-v5")
    inputs = random_inputs(env)
    output = compile_helper_reward(HELPER_PRESETS["torque_walker2d"].expression, env)(inputs)
    expected = TORQUE_WEIGHTS["Walker2d-v5"] * (0.25 - np.abs(inputs.action).mean(axis=1))
    np.testing.assert_allclose(output.values, expected, rtol=1e-12)


def test_validate_refuses_an_index_out_of_range_for_the_environment() -> None:
    source = "obs[4] * 2"
    with pytest.raises(HelperRewardError, match="out of range") as caught:
        validate_helper_reward("CartPole-v1", source)
    assert source[caught.value.offset : caught.value.end_offset] == "4"
    # The same index exists on Hopper-v5 (11 observations).
    validate_helper_reward("Hopper-v5", source)


def test_validate_refuses_an_expression_with_no_finite_value_on_the_sample() -> None:
    source = "sqrt(-1 - abs(theta))"
    with pytest.raises(HelperRewardError, match="no finite value") as caught:
        validate_helper_reward("CartPole-v1", source)
    assert (caught.value.offset, caught.value.end_offset) == (0, len(source))


def test_validate_refuses_an_unknown_environment() -> None:
    with pytest.raises(HelperRewardError, match="NoSuchEnv-v0"):
        validate_helper_reward("NoSuchEnv-v0", "rand()")


def test_sample_batch_is_a_real_rollout_with_episode_ends() -> None:
    batch = sample_helper_inputs("CartPole-v1")
    assert batch.obs.shape == batch.next_obs.shape == (128, 4)
    assert batch.action.shape == (128, 1) and set(np.unique(batch.action)) <= {0.0, 1.0}
    assert batch.done.sum() >= 1
    ended = np.flatnonzero(batch.done)[0]
    assert batch.t[ended + 1] == 0  # the next episode starts at t = 0
    np.testing.assert_array_equal(batch.obs[1 : ended + 1], batch.next_obs[:ended])
    assert not batch.obs.flags.writeable
