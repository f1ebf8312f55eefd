"""``action`` as a designer writes it: one number (the index) on a discrete env, a vector on a continuous
one; and a vector result is refused with the reductions that would fix it."""

from __future__ import annotations

import numpy as np
import pytest

from core.envs.registry import describe_env
from core.rewards.errors import HelperRewardError
from core.rewards.expression import HelperInputs, compile_helper_reward

# A hand-made CartPole batch: every combination of action index and the sign of theta, twice over.
ACTION_INDEX = np.array([0, 1, 0, 1, 1, 0, 1, 0], dtype=np.int64)
THETA = np.array([0.1, 0.1, -0.1, -0.1, 0.05, 0.05, -0.02, -0.02])


def cartpole_batch(*, flat: bool = False) -> HelperInputs:
    obs = np.zeros((len(THETA), 4))
    obs[:, 2] = THETA
    action = ACTION_INDEX if flat else ACTION_INDEX[:, None].astype(np.float64)
    zeros = np.zeros(len(THETA))
    return HelperInputs(obs=obs, action=action, next_obs=obs, t=zeros, done=zeros)


def values(source: str, env_id: str, inputs: HelperInputs) -> np.ndarray:
    return compile_helper_reward(source, describe_env(env_id))(inputs).values


def refusal(source: str, env_id: str) -> HelperRewardError:
    with pytest.raises(HelperRewardError) as caught:
        compile_helper_reward(source, describe_env(env_id))
    return caught.value


def test_a_discrete_action_equals_an_index_as_one_number_per_step() -> None:
    expected = np.array([0, 1, 0, 1, 1, 0, 1, 0], dtype=np.float64)  # ACTION_INDEX == 1, by hand
    np.testing.assert_array_equal(values("action == 1", "CartPole-v1", cartpole_batch()), expected)
    np.testing.assert_array_equal(
        values("action == 1", "CartPole-v1", cartpole_batch(flat=True)), expected
    )


def test_pushing_towards_the_lean_is_written_as_the_designer_thinks_it() -> None:
    # theta > 0:     1 1 0 0 1 1 0 0;  action > 0.5: 0 1 0 1 1 0 1 0;  equal where both agree.
    expected = np.array([0, 1, 1, 0, 1, 0, 0, 1], dtype=np.float64)
    np.testing.assert_array_equal(
        values("(theta > 0) == (action > 0.5)", "CartPole-v1", cartpole_batch()), expected
    )


@pytest.mark.parametrize("flat", [False, True])
def test_action_zero_and_action_minus_one_are_the_action_itself(flat: bool) -> None:
    inputs = cartpole_batch(flat=flat)
    action = values("action", "CartPole-v1", inputs)
    np.testing.assert_array_equal(action, ACTION_INDEX.astype(np.float64))
    np.testing.assert_array_equal(values("action[0]", "CartPole-v1", inputs), action)
    np.testing.assert_array_equal(values("action[-1]", "CartPole-v1", inputs), action)
    np.testing.assert_array_equal(values("action - action[0]", "CartPole-v1", inputs), 0.0)


def test_arithmetic_on_a_discrete_action_stays_one_number_per_step() -> None:
    inputs = cartpole_batch()
    np.testing.assert_array_equal(values("action * 2", "CartPole-v1", inputs), 2.0 * ACTION_INDEX)
    # The same text on a continuous env is a vector, and refused as one.
    assert "vector of 3 numbers" in refusal("action * 2", "Hopper-v5").message


def test_a_discrete_action_combines_with_obs_entry_by_entry() -> None:
    inputs = cartpole_batch()
    expected = (inputs.obs - ACTION_INDEX[:, None]).sum(axis=1)
    np.testing.assert_allclose(values("sum(obs - action)", "CartPole-v1", inputs), expected)


@pytest.mark.parametrize(
    ("source", "expected"),
    [
        # Written when action was a vector of one entry: its reductions give that entry back.
        ("-0.01 * sum(action ** 2)", -0.01 * ACTION_INDEX**2),
        ("mean(action)", ACTION_INDEX),
        ("max(action)", ACTION_INDEX),
        ("min(abs(action - 1))", np.abs(ACTION_INDEX - 1)),
        ("norm(action - 1)", np.abs(ACTION_INDEX - 1)),
        ("sum(action > 0)", (ACTION_INDEX > 0)),
        ("mean(action if theta > 0 else -action)", np.where(THETA > 0, 1, -1) * ACTION_INDEX),
    ],
)
def test_reductions_written_for_the_old_vector_of_one_keep_their_values(
    source: str, expected: np.ndarray
) -> None:
    np.testing.assert_allclose(
        values(source, "CartPole-v1", cartpole_batch()), np.asarray(expected, dtype=np.float64)
    )


@pytest.mark.parametrize("source", ["sum(theta)", "mean(action[0])", "sum(sum(action))"])
def test_a_reduction_of_any_other_number_is_still_refused(source: str) -> None:
    error = refusal(source, "CartPole-v1")
    assert "its argument is one number per step" in error.message
    assert (error.offset, error.end_offset) == (0, len(source))


def test_a_discrete_action_has_no_second_entry() -> None:
    error = refusal("action[1] + theta", "CartPole-v1")
    assert error.message == (
        "index 1 is out of range for action on CartPole-v1: a discrete action is one number per "
        "step, the index of the action taken (action or action[0])"
    )
    assert (error.offset, error.end_offset) == (7, 8)


def test_acrobot_takes_its_three_action_indices_as_numbers() -> None:
    env = describe_env("Acrobot-v1")
    index = np.array([0, 1, 2, 2, 1])
    inputs = HelperInputs(
        obs=np.zeros((5, env.obs_dim)),
        action=index[:, None],
        next_obs=np.zeros((5, env.obs_dim)),
        t=np.zeros(5),
        done=np.zeros(5),
    )
    np.testing.assert_array_equal(values("action == 2", "Acrobot-v1", inputs), [0, 0, 1, 1, 0])


def test_a_one_entry_continuous_action_stays_a_vector() -> None:
    env = describe_env("Pendulum-v1")
    torque = np.array([[-1.5], [0.0], [2.0]])
    inputs = HelperInputs(
        obs=np.zeros((3, 3)),
        action=torque,
        next_obs=np.zeros((3, 3)),
        t=np.zeros(3),
        done=np.zeros(3),
    )
    assert env.action_width == 1
    np.testing.assert_array_equal(values("action[0] > 0", "Pendulum-v1", inputs), [0, 0, 1])
    np.testing.assert_array_equal(values("mean(action ** 2)", "Pendulum-v1", inputs), [2.25, 0, 4])
    error = refusal("action > 0", "Pendulum-v1")
    assert error.message == (
        "the expression gives a vector of 1 number per step; reduce it to one number with "
        "sum(...), mean(...), norm(...), max(...) or min(...), or write action[0]: action is a "
        "vector of 1 number on Pendulum-v1"
    )
    assert (error.offset, error.end_offset) == (0, 10)


def test_action_width_follows_the_kind_of_action_space() -> None:
    assert describe_env("CartPole-v1").action_width is None
    assert describe_env("Acrobot-v1").action_width is None
    assert describe_env("Hopper-v5").action_width == 3
    assert describe_env("ContinuousCartPole-v0").action_width == 1


# -- a vector result names the reductions ------------------------------------------------------------------

REDUCTIONS = "sum(...), mean(...), norm(...), max(...) or min(...)"


@pytest.mark.parametrize(
    ("source", "numbers", "suggestion", "span"),
    [
        ("abs(action)", "3 numbers", "e.g. sum(abs(action))", (0, 11)),
        ("  obs * 2", "11 numbers", "e.g. sum(obs * 2)", (2, 9)),
        ("(action ** 2)", "3 numbers", "e.g. sum(action ** 2)", (1, 12)),
        (
            "abs(action) > 0.9",
            "3 numbers",
            "e.g. max(abs(action) > 0.9) (1 when any entry is true)",
            (0, 17),
        ),
        (
            "abs(\n  action)  # per joint",
            "3 numbers",
            "e.g. sum(...) around the whole expression",
            (0, 14),
        ),
    ],
)
def test_a_vector_result_is_refused_with_the_reductions_and_a_suggestion(
    source: str, numbers: str, suggestion: str, span: tuple[int, int]
) -> None:
    error = refusal(source, "Hopper-v5")
    assert error.message == (
        f"the expression gives a vector of {numbers} per step; reduce it to one number with "
        f"{REDUCTIONS}, {suggestion}"
    )
    assert (error.offset, error.end_offset) == span


def test_the_suggested_reduction_compiles() -> None:
    error = refusal("abs(action)", "Hopper-v5")
    suggested = error.message.rsplit("e.g. ", 1)[1]
    assert suggested == "sum(abs(action))"
    compile_helper_reward(suggested, describe_env("Hopper-v5"))


# -- the words the variables panel shows -------------------------------------------------------------------


def builtin(env_id: str, name: str) -> tuple[int | None, str]:
    (variable,) = [v for v in describe_env(env_id).builtin_variables() if v.name == name]
    return variable.width, variable.description


def test_the_description_says_a_discrete_action_is_its_index() -> None:
    assert builtin("CartPole-v1", "action") == (
        None,
        "the index of the action taken (0 or 1), one number per step; action[0] is the same number",
    )
    assert builtin("Acrobot-v1", "action")[1].startswith(
        "the index of the action taken (0, 1 or 2)"
    )


def test_the_description_says_a_continuous_action_is_a_vector() -> None:
    assert builtin("Hopper-v5", "action") == (
        3,
        "the action taken, a vector of 3 numbers per step (action[0] to action[2], each in [-1, 1]); "
        "reduce it to one number with sum, mean, norm, max or min",
    )
    assert builtin("Pendulum-v1", "action") == (
        1,
        "the action taken, a vector of 1 number per step: action[0] is that number (in [-2, 2])",
    )


@pytest.mark.parametrize("env_id", ["CartPole-v1", "Acrobot-v1", "Hopper-v5", "Pendulum-v1"])
def test_the_panel_and_the_compiler_agree_on_what_each_builtin_is(env_id: str) -> None:
    from core.rewards.expression import _RESERVED_VARIABLES

    described = describe_env(env_id).builtin_variables()
    assert sorted(v.name for v in described) == sorted(_RESERVED_VARIABLES)
    for variable in described:
        if variable.width is None:
            assert "one number per step" in variable.description
            compile_helper_reward(variable.name, describe_env(env_id))  # accepted as it is
        else:
            numbers = f"{variable.width} number{'' if variable.width == 1 else 's'}"
            assert f"a vector of {numbers} per step" in variable.description
            assert f"a vector of {numbers} per step" in refusal(variable.name, env_id).message
