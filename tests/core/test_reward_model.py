"""The reward model of Eq. (4) and the regulariser of Eq. (5), term by term, in float64."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
import torch

from core.shaping.reward_model import (
    RewardModel,
    bonus_reward_statistics,
    helper_weight_statistics,
    reward_regulariser,
)

torch.set_num_threads(1)
DTYPE = torch.float64
BATCH, OBS_DIM, NUM_ACTIONS, NUM_HELPERS = 16, 4, 2, 3


def _batch(seed: int = 0) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    generator = torch.Generator().manual_seed(seed)
    obs = torch.randn(BATCH, OBS_DIM, generator=generator, dtype=DTYPE)
    action = torch.randint(NUM_ACTIONS, (BATCH,), generator=generator)
    primary = torch.randn(BATCH, generator=generator, dtype=DTYPE)
    helpers = torch.randn(BATCH, NUM_HELPERS, generator=generator, dtype=DTYPE)
    return obs, action, primary, helpers


def _model(**kwargs: object) -> RewardModel:
    defaults: dict[str, object] = {
        "obs_dim": OBS_DIM,
        "num_actions": NUM_ACTIONS,
        "num_helpers": NUM_HELPERS,
    }
    return RewardModel(**{**defaults, **kwargs}).double()  # type: ignore[arg-type]


def _perturb(model: RewardModel, seed: int = 1) -> None:
    """Move every parameter off its init so z ≠ 1, f ≠ 0, γ_φ ≠ γ."""
    generator = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for param in model.parameters():
            param.add_(0.5 * torch.randn(param.shape, generator=generator, dtype=param.dtype))


def test_at_init_helper_weights_are_one_bonus_zero_and_gamma_the_task_gamma() -> None:
    model = _model(learn_bonus=True, learn_gamma=True, task_gamma=0.99)
    obs, action, primary, helpers = _batch()
    assert torch.equal(
        model.helper_weights(obs, action), torch.ones(BATCH, NUM_HELPERS, dtype=DTYPE)
    )
    assert torch.equal(model.bonus(obs, action), torch.zeros(BATCH, dtype=DTYPE))
    # ω is created in float32 like every parameter, then cast: γ_φ = 0.99 to float32 precision.
    assert float(model.learned_gamma().detach()) == pytest.approx(0.99, abs=1e-7)
    assert model.gamma_logit is not None
    assert float(model.gamma_logit.detach()) == pytest.approx(4.59512, abs=1e-5)
    torch.testing.assert_close(
        model.shaped_reward(primary, helpers, obs, action), primary + helpers.sum(dim=1)
    )


def test_shaped_reward_is_primary_plus_weighted_helpers_plus_bonus_term_by_term() -> None:
    model = _model(learn_bonus=True)
    _perturb(model)
    obs, action, primary, helpers = _batch()
    weights = model.helper_weights(obs, action)
    bonus = model.bonus(obs, action)
    assert weights.shape == (BATCH, NUM_HELPERS)
    assert bonus.shape == (BATCH,)
    assert not torch.allclose(weights, torch.ones_like(weights))
    assert not torch.allclose(bonus, torch.zeros_like(bonus))
    expected = primary.clone()
    for helper in range(NUM_HELPERS):
        expected = expected + weights[:, helper] * helpers[:, helper]
    expected = expected + bonus
    torch.testing.assert_close(model.shaped_reward(primary, helpers, obs, action), expected)
    torch.testing.assert_close(model(primary, helpers, obs, action), expected)


def test_zero_weights_and_zero_bonus_leave_the_primary_reward_unchanged() -> None:
    model = _model(learn_bonus=True)
    with torch.no_grad():
        assert model.helper_weight_base is not None
        model.helper_weight_base.zero_()
    obs, action, primary, helpers = _batch()
    torch.testing.assert_close(model.shaped_reward(primary, helpers, obs, action), primary)


def test_z_is_its_base_weight_plus_a_deviation_centred_over_the_batch() -> None:
    model = _model()
    obs, action, _, _ = _batch()
    assert model.helper_weight_base is not None and model.helper_weight_net is not None
    with torch.no_grad():
        model.helper_weight_base.copy_(torch.tensor([0.7, -0.4, 1.0], dtype=DTYPE)[:NUM_HELPERS])
        model.helper_weight_net[-1].weight.normal_(0.0, 0.5)
        model.helper_weight_net[-1].bias.fill_(3.0)  # a uniform deviation: centred away entirely
    weights = model.helper_weights(obs, action)
    # Over the batch, the mean of z is z̄ exactly, whatever the deviation does.
    torch.testing.assert_close(
        weights.mean(0), model.helper_weight_base.detach(), rtol=0, atol=1e-12
    )
    assert float(weights.detach().std(0).min()) > 0.1  # and z does vary over states
    deviation = model.helper_weight_net(model._inputs(obs, action))
    torch.testing.assert_close(
        weights,
        model.helper_weight_base.detach() + deviation - deviation.mean(0),
        rtol=0,
        atol=1e-12,
    )
    # A single state uses the centre stored from the last batch: the same z as in that batch.
    model.store_helper_weight_centre(obs, action)
    one = model.helper_weights(obs[:1], action[:1], centre="stored")
    torch.testing.assert_close(one, weights[:1], rtol=0, atol=1e-12)
    # No uniform change of z reaches δ: the deviation's gradient of mean z over the batch is zero.
    model.zero_grad()
    model.helper_weights(obs, action).mean().backward()
    assert all(float(p.grad.abs().max()) < 1e-12 for p in model.helper_weight_net.parameters())
    torch.testing.assert_close(
        model.helper_weight_base.grad, torch.full((NUM_HELPERS,), 1 / NUM_HELPERS, dtype=DTYPE)
    )


def test_one_weight_per_helper_without_state_dependence() -> None:
    model = _model(state_dependent_weights=False)
    assert model.helper_weight_net is None
    assert [name for name, _ in model.named_parameters()] == ["helper_weight_base"]
    obs, action, _, _ = _batch()
    torch.testing.assert_close(
        model.helper_weights(obs, action), torch.ones(BATCH, NUM_HELPERS, dtype=DTYPE)
    )
    assert model.helper_weight_deviation(obs, action) is None


def test_switched_off_parts_are_constants_without_parameters() -> None:
    model = _model(
        learn_helper_weights=False, learn_bonus=False, learn_gamma=False, task_gamma=0.97
    )
    assert list(model.parameters()) == []
    assert not (model.learns_helper_weights or model.learns_bonus or model.learns_gamma)
    obs, action, primary, helpers = _batch()
    assert torch.equal(
        model.helper_weights(obs, action), torch.ones(BATCH, NUM_HELPERS, dtype=DTYPE)
    )
    assert torch.equal(model.bonus(obs, action), torch.zeros(BATCH, dtype=DTYPE))
    gamma = model.learned_gamma()
    assert gamma.dim() == 0 and not gamma.requires_grad and gamma.dtype == DTYPE
    assert float(gamma) == pytest.approx(0.97)
    torch.testing.assert_close(
        model.shaped_reward(primary, helpers, obs, action), primary + helpers.sum(dim=1)
    )
    assert model.state_dict() == {}


def test_each_switch_owns_only_its_own_parameters() -> None:
    only_gamma = _model(learn_helper_weights=False, learn_gamma=True)
    assert [name for name, _ in only_gamma.named_parameters()] == ["gamma_logit"]
    only_bonus = _model(learn_helper_weights=False, learn_bonus=True)
    assert all(name.startswith("bonus_net.") for name, _ in only_bonus.named_parameters())
    only_weights = _model()
    assert all(
        name == "helper_weight_base" or name.startswith("helper_weight_net.")
        for name, _ in only_weights.named_parameters()
    )


@pytest.mark.parametrize("logit", [-30.0, -5.0, 0.0, 4.595, 12.0, 30.0])
def test_learned_gamma_stays_in_the_open_unit_interval(logit: float) -> None:
    model = _model(learn_gamma=True)
    assert model.gamma_logit is not None
    with torch.no_grad():
        model.gamma_logit.fill_(logit)
    gamma = model.learned_gamma()
    value = float(gamma.detach())
    assert 0.0 < value < 1.0
    (derivative,) = torch.autograd.grad(gamma, model.gamma_logit)
    assert float(derivative) == pytest.approx(value * (1 - value), rel=1e-12)


def test_intrinsic_only_drops_the_primary_reward() -> None:
    model = RewardModel(
        obs_dim=OBS_DIM,
        num_actions=NUM_ACTIONS,
        num_helpers=0,
        mode="intrinsic_only",
        learn_bonus=True,
    ).double()
    _perturb(model)
    obs, action, primary, _ = _batch()
    torch.testing.assert_close(
        model.shaped_reward(primary, None, obs, action), model.bonus(obs, action)
    )
    intrinsic = RewardModel(
        obs_dim=OBS_DIM, num_actions=NUM_ACTIONS, num_helpers=0, mode="intrinsic", learn_bonus=True
    ).double()
    _perturb(intrinsic)
    torch.testing.assert_close(
        intrinsic.shaped_reward(primary, None, obs, action), primary + intrinsic.bonus(obs, action)
    )


def test_intrinsic_modes_require_a_learned_bonus() -> None:
    with pytest.raises(ValueError, match="learn_bonus=True"):
        RewardModel(obs_dim=OBS_DIM, num_actions=NUM_ACTIONS, num_helpers=0, mode="intrinsic_only")


def test_constructor_needs_exactly_one_action_description() -> None:
    with pytest.raises(ValueError, match="exactly one"):
        RewardModel(obs_dim=OBS_DIM, num_helpers=1)
    with pytest.raises(ValueError, match="exactly one"):
        RewardModel(obs_dim=OBS_DIM, num_helpers=1, num_actions=2, action_dim=2)
    with pytest.raises(ValueError, match="task_gamma"):
        RewardModel(obs_dim=OBS_DIM, num_helpers=1, num_actions=2, task_gamma=1.0)


def test_discrete_actions_enter_one_hot_and_continuous_actions_as_floats() -> None:
    model = _model()
    obs, action, _, _ = _batch()
    inputs = model._inputs(obs, action)
    assert inputs.shape == (BATCH, OBS_DIM + NUM_ACTIONS)
    torch.testing.assert_close(
        inputs[:, OBS_DIM:], torch.nn.functional.one_hot(action, NUM_ACTIONS).to(DTYPE)
    )
    continuous = RewardModel(
        obs_dim=OBS_DIM, action_dim=3, num_helpers=1, learn_bonus=True
    ).double()
    _perturb(continuous)
    time_by_envs = torch.randn(5, 2, OBS_DIM, dtype=DTYPE)
    assert continuous.bonus(time_by_envs, torch.randn(5, 2, 3, dtype=DTYPE)).shape == (5, 2)
    assert continuous.helper_weights(time_by_envs, torch.randn(5, 2, 3, dtype=DTYPE)).shape == (
        5,
        2,
        1,
    )
    with pytest.raises(ValueError, match="continuous action"):
        continuous.bonus(time_by_envs, torch.randn(5, 2, dtype=DTYPE))


def test_for_spaces_reads_discrete_and_box_action_spaces() -> None:
    observation_space = gym.spaces.Box(-1.0, 1.0, shape=(OBS_DIM,), dtype=np.float32)
    discrete = RewardModel.for_spaces(
        observation_space, gym.spaces.Discrete(NUM_ACTIONS), num_helpers=2
    )
    assert (discrete.obs_dim, discrete.num_actions, discrete.action_dim) == (
        OBS_DIM,
        NUM_ACTIONS,
        NUM_ACTIONS,
    )
    box = RewardModel.for_spaces(
        observation_space, gym.spaces.Box(-1.0, 1.0, shape=(3,)), num_helpers=2
    )
    assert (box.num_actions, box.action_dim) == (None, 3)


def test_gradients_reach_helper_weights_through_the_shaped_reward() -> None:
    model = _model()
    obs, action, primary, helpers = _batch()
    model.shaped_reward(primary, helpers, obs, action).sum().backward()
    assert model.helper_weight_base is not None and model.helper_weight_net is not None
    # d Σ r_φ / d z̄_i = Σ_t r_h,i(t), and the zero-initialised head of δ receives the centred signal.
    torch.testing.assert_close(model.helper_weight_base.grad, helpers.sum(dim=0))
    head = model.helper_weight_net[-1]
    assert float(head.weight.grad.abs().max()) > 0
    torch.testing.assert_close(
        head.bias.grad, torch.zeros(NUM_HELPERS, dtype=DTYPE), rtol=0, atol=1e-12
    )


def test_the_state_dependence_penalty_prices_the_spread_of_z() -> None:
    model = _model()
    obs, action, _, _ = _batch()
    assert float(model.regulariser(obs, action, state_dependence_penalty=1.0).detach()) == 0.0
    with torch.no_grad():
        model.helper_weight_net[-1].weight.normal_(0.0, 0.5)
    weights = model.helper_weights(obs, action).detach()
    spread = (weights - weights.mean(0)).square().sum(-1).mean()
    value = model.regulariser(obs, action, state_dependence_penalty=0.3).detach()
    assert float(value) == pytest.approx(-0.3 * float(spread), rel=1e-10)


def test_regulariser_sign_and_value_on_a_hand_example() -> None:
    """R = −λ_γ (γ_φ − γ)² − λ_f mean (f/c)² with γ_φ = 0.9, γ = 0.99, f = (0, 1, −2), c = 2."""
    gamma = torch.tensor(0.9, dtype=DTYPE)
    bonus = torch.tensor([0.0, 1.0, -2.0], dtype=DTYPE)
    expected = -1e-3 * 0.09**2 - 1e-2 * (0.0 + 0.25 + 1.0) / 3
    value = reward_regulariser(
        learned_gamma=gamma,
        task_gamma=0.99,
        bonus_reward=bonus,
        bonus_scale=2.0,
        gamma_penalty=1e-3,
        bonus_penalty=1e-2,
    )
    assert float(value) == pytest.approx(expected, rel=1e-12)
    # Maximised: pulls γ_φ toward the task γ and f toward 0 (the printed Eq. (5) pushed both away).
    gamma.requires_grad_(True)
    bonus.requires_grad_(True)
    reward_regulariser(
        learned_gamma=gamma, task_gamma=0.99, bonus_reward=bonus, bonus_scale=2.0
    ).backward()
    assert gamma.grad is not None and bonus.grad is not None
    assert float(gamma.grad) == pytest.approx(2e-3 * 0.09)
    assert float(bonus.grad[0]) == 0.0
    assert float(bonus.grad[1]) < 0.0 < float(bonus.grad[2])
    assert float(bonus.grad[1]) == pytest.approx(-2e-3 * 1.0 / 4 / 3)
    assert float(reward_regulariser(learned_gamma=None, task_gamma=0.99, bonus_reward=None)) == 0.0


def test_model_regulariser_covers_only_the_learned_parts() -> None:
    obs, action, _, _ = _batch()
    only_gamma = _model(learn_gamma=True, task_gamma=0.9)
    # γ_φ starts at the task γ: no penalty until it moves.
    assert float(only_gamma.regulariser(obs, action, gamma_penalty=0.1).detach()) == pytest.approx(
        0.0, abs=1e-15
    )
    with torch.no_grad():
        only_gamma.gamma_logit.fill_(0.0)  # γ_φ = 0.5
    value = only_gamma.regulariser(obs, action, gamma_penalty=0.1).detach()
    assert float(value) == pytest.approx(-0.1 * 0.4**2, rel=1e-6)
    only_bonus = _model(learn_bonus=True)
    with torch.no_grad():
        only_bonus.bonus_net[-1].bias.fill_(0.5)  # g = 0.5 everywhere
    only_bonus.set_bonus_bound(2.0)  # f = 2 tanh(0.25)
    expected = -0.1 * (math.tanh(0.25)) ** 2
    assert float(only_bonus.regulariser(obs, action, bonus_penalty=0.1).detach()) == pytest.approx(
        expected, rel=1e-6
    )


def test_bonus_is_bounded_by_c_and_equals_the_network_near_zero() -> None:
    obs, action, _, _ = _batch()
    model = _model(learn_bonus=True)
    with torch.no_grad():
        model.bonus_net[-1].bias.fill_(50.0)
    assert torch.allclose(model.bonus(obs, action), torch.full((BATCH,), 50.0, dtype=DTYPE))
    model.set_bonus_bound(3.0)
    torch.testing.assert_close(
        model.bonus(obs, action), torch.full((BATCH,), 3.0 * math.tanh(50.0 / 3.0), dtype=DTYPE)
    )
    assert float(model.bonus(obs, action).detach().max()) <= 3.0
    with torch.no_grad():
        model.bonus_net[-1].bias.fill_(1e-4)
    torch.testing.assert_close(
        model.bonus(obs, action), torch.full((BATCH,), 1e-4, dtype=DTYPE), rtol=1e-6, atol=0.0
    )
    assert "bonus_bound" in model.state_dict()
    with pytest.raises(ValueError, match="must be > 0"):
        model.set_bonus_bound(0.0)


def test_helper_weight_and_bonus_statistics() -> None:
    weights = torch.stack([torch.arange(-2.0, 9.0), torch.ones(11)], dim=1)  # -2..8 and all ones
    stats = helper_weight_statistics(weights, ["upright", "lean"])
    assert stats["shaping/helper_weight_mean/upright"] == pytest.approx(3.0)
    assert stats["shaping/helper_weight_p10/upright"] == pytest.approx(-1.0)
    assert stats["shaping/helper_weight_p90/upright"] == pytest.approx(7.0)
    assert stats["shaping/helper_weight_flipped_fraction/upright"] == pytest.approx(2 / 11)
    assert stats["shaping/helper_weight_flipped_fraction/lean"] == 0.0
    assert stats["shaping/helper_weight_std/upright"] == pytest.approx(math.sqrt(10.0))
    assert stats["shaping/helper_weight_std/lean"] == 0.0
    assert len(stats) == 10
    assert "shaping/helper_weight_mean/0" in helper_weight_statistics(weights.reshape(11, 1, 2))
    bonus = bonus_reward_statistics(torch.tensor([[1.0, 3.0], [1.0, 3.0]]))
    assert bonus == {"shaping/bonus_reward_mean": 2.0, "shaping/bonus_reward_std": 1.0}
