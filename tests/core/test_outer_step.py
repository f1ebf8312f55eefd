"""The implicit learner's outer step: it differentiates the update PPO really makes, on a synthetic batch.

Checked in float64: the inner objective's θ-gradient is PPO's own (same scaled rewards, GAE, per-minibatch
standardisation, clipped ratio, entropy bonus); PPO's invariance to the reward's scale holds for the meta-gradient
too (and fails without the in-graph scaling); g_p is measured on the next batch; metrics say what they hold.
"""

from __future__ import annotations

import dataclasses

import pytest
import torch

from core import is_metric_key, make_train_config
from core.rl.networks import ActorCritic
from core.rl.ppo import clipped_surrogate_loss
from core.rl.returns import gae_advantages
from core.shaping import estimators, implicit
from core.shaping.learner import ImplicitShaping, ImplicitShapingConfig, InnerProblem
from tests.core.batches import synthetic_batch, synthetic_context

DTYPE = torch.float64
STEPS, ENVS = 32, 2


def _setup(
    *, ent_coef: float = 0.0, helper: torch.Tensor | None = None, behaviour_offset=0.05, **config
):
    generator = torch.Generator().manual_seed(3)
    torch.manual_seed(3)
    agent = ActorCritic(obs_dim=4, action_dim=2, discrete=True, value_heads=2).double()
    context = dataclasses.replace(
        synthetic_context(num_envs=ENVS, num_steps=STEPS), ent_coef=ent_coef
    )
    batch = synthetic_batch(
        steps=STEPS,
        envs=ENVS,
        agent=agent,
        generator=generator,
        helper=helper,
        dtype=DTYPE,
        behaviour_offset=behaviour_offset,
    )
    transform = ImplicitShaping(context, ImplicitShapingConfig(**config))
    transform.reward_model.double()
    with torch.no_grad():  # a non-trivial z(s, a), as after some outer steps
        for param in transform.reward_model.parameters():
            param.add_(0.1 * torch.randn(param.shape, generator=generator, dtype=DTYPE))
    transform.reward_model.store_helper_weight_centre(batch.obs, batch.actions)  # as the loop does
    return agent, context, batch, transform


@pytest.mark.parametrize("ent_coef", [0.0, 0.01])
def test_the_inner_objective_has_the_gradient_of_ppos_update(ent_coef):
    agent, context, batch, transform = _setup(ent_coef=ent_coef)
    scale = 0.7
    order = torch.randperm(STEPS * ENVS, generator=torch.Generator().manual_seed(0))
    obs, actions = batch.obs.flatten(0, 1), batch.actions.flatten(0, 1)
    theta = agent.policy_parameters()

    # PPO, as the trainer and ppo_update compute it: scaled clipped rewards, GAE, one epoch of minibatches.
    with torch.no_grad():
        rewards = (transform.training_rewards(batch) * scale).clamp(-10, 10)
        advantages = gae_advantages(
            rewards=rewards,
            values=batch.values,
            next_values=batch.next_values,
            terminated=batch.terminated,
            episode_ended=batch.episode_ended,
            gamma=transform.discount(),
            gae_lambda=context.gae_lambda,
        ).flatten()
    objective = torch.zeros((), dtype=DTYPE)
    minibatch = context.ppo.minibatch_size
    for start in range(0, STEPS * ENVS, minibatch):
        index = order[start : start + minibatch]
        log_prob, entropy = agent.log_prob_entropy(obs[index], actions[index])
        adv = advantages[index]
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
        loss, _, _ = clipped_surrogate_loss(
            log_prob=log_prob,
            old_log_prob=batch.log_probs.flatten()[index],
            advantages=adv,
            clip_coef=context.ppo.clip_coef,
        )
        objective = objective + (-loss + ent_coef * entropy.mean()) / (STEPS * ENVS // minibatch)
    expected = implicit.flatten_tensors(torch.autograd.grad(objective, theta))

    log_prob, entropy = agent.log_prob_entropy(obs, actions)
    inner = transform._inner_objective(
        InnerProblem(batch=batch, reward_scale=scale, order=order),
        log_prob=log_prob,
        entropy=entropy,
    )
    got = implicit.flatten_tensors(torch.autograd.grad(inner, theta))
    assert float(inner.detach()) == pytest.approx(float(objective.detach()), rel=1e-10)
    torch.testing.assert_close(got, expected, rtol=1e-9, atol=1e-12)


def _advantage_derivative(*, follow_scale: bool) -> torch.Tensor:
    """d Â / d k for a reward k·r (a pure rescale) through the learner's pipeline."""
    generator = torch.Generator().manual_seed(0)
    rewards = torch.rand(STEPS, ENVS, generator=generator, dtype=DTYPE) + 0.5
    values = torch.randn(STEPS, ENVS, generator=generator, dtype=DTYPE)
    next_values = torch.randn(STEPS, ENVS, generator=generator, dtype=DTYPE)
    ended = torch.zeros(STEPS, ENVS, dtype=DTYPE)
    ended[[7, 20], [0, 1]] = 1.0
    k = torch.tensor(1.3, dtype=DTYPE, requires_grad=True)
    shaped = k * rewards
    scaled = (
        estimators.scale_following_rewards(
            shaped, reward_scale=0.2, episode_ended=ended, gamma=0.99, reward_clip=10.0
        )
        if follow_scale
        else shaped * 0.2
    )
    advantages = estimators.shaped_advantages(
        shaped_rewards=scaled,
        values=values,
        next_values=next_values,
        terminated=ended,
        episode_ended=ended,
        learned_gamma=0.99,
        gae_lambda=0.95,
    ).flatten()
    standardised = estimators.minibatch_standardised(
        advantages, order=torch.randperm(STEPS * ENVS, generator=generator), minibatch_size=16
    )
    return (
        torch.autograd.functional.jacobian(lambda _: standardised, k)
        if False
        else torch.stack(
            [torch.autograd.grad(value, k, retain_graph=True)[0] for value in standardised]
        )
    )


def test_a_rescaled_reward_leaves_ppos_advantages_unchanged_only_with_the_scaling_in_the_graph():
    with_scaling = _advantage_derivative(follow_scale=True)
    without = _advantage_derivative(follow_scale=False)
    assert with_scaling.abs().max() < 1e-8  # the ε of the std guards only
    assert without.abs().max() > 1e-2  # the detached critic values break the invariance


def test_scale_following_rewards_have_ppos_value_and_clip():
    rewards = torch.tensor([[1.0, -2.0], [30.0, 0.5]], dtype=DTYPE)
    ended = torch.zeros(2, 2, dtype=DTYPE)
    out = estimators.scale_following_rewards(
        rewards, reward_scale=0.5, episode_ended=ended, gamma=0.99, reward_clip=10.0
    )
    torch.testing.assert_close(out, (rewards * 0.5).clamp(-10, 10))


def _bias_meta_gradient(transform: ImplicitShaping, agent: ActorCritic, batch) -> float:
    """d/dz̄ of u · ∇_θ L for a fixed random u: the mixed term along a uniform change of z."""
    obs, actions = batch.obs.flatten(0, 1), batch.actions.flatten(0, 1)
    log_prob, entropy = agent.log_prob_entropy(obs, actions)
    inner = transform._inner_objective(
        InnerProblem(batch=batch, reward_scale=0.3, order=torch.arange(STEPS * ENVS)),
        log_prob=log_prob,
        entropy=entropy,
    )
    theta = agent.policy_parameters()
    gradients = implicit.gradient_with_graph(inner, theta)
    base = transform.reward_model.helper_weight_base
    direction = torch.randn(
        sum(p.numel() for p in theta), generator=torch.Generator().manual_seed(9), dtype=DTYPE
    )
    (mixed,) = implicit.hessian_phi_theta_vjp(gradients, [base])(direction)
    return float(mixed.abs().sum())


def test_a_helper_that_only_rescales_r_p_gets_no_push_along_a_uniform_change_of_z():
    # r_h = 0.5 r_p sample by sample, and z the same in every state (the default): then r_φ = (1 + 0.5 z̄) r_p,
    # and a change of z̄ only rescales the whole reward, which PPO's update ignores. (With a state-dependent z
    # it would not be a rescale: docs/method.md §7.)
    generator = torch.Generator().manual_seed(5)
    primary = torch.rand(STEPS, ENVS, generator=generator, dtype=DTYPE) + 0.5
    results = {}
    for name, helper, surrogate in (
        ("rescale", 0.5 * primary, "ppo"),
        ("rescale_raw", 0.5 * primary, "raw"),
        ("informative", torch.randn(STEPS, ENVS, generator=generator, dtype=DTYPE), "ppo"),
    ):
        agent, _, batch, transform = _setup(helper=helper.unsqueeze(-1), outer_surrogate=surrogate)
        batch = dataclasses.replace(batch, primary_rewards=primary)
        assert (
            transform.reward_model.helper_weight_net is None
        )  # the default: one weight per helper
        results[name] = _bias_meta_gradient(transform, agent, batch)
    assert results["rescale"] < 1e-10
    assert results["rescale_raw"] > 1e-4
    assert results["informative"] > 1e-4


def _protocol_batches(agent):
    generator = torch.Generator().manual_seed(11)
    return [
        synthetic_batch(
            steps=STEPS,
            envs=ENVS,
            agent=agent,
            generator=generator,
            dtype=DTYPE,
            behaviour_offset=0.0,
        )
        for _ in range(3)
    ]


def test_g_p_is_measured_on_the_next_batch_collected_by_the_updated_policy():
    agent, _, _, transform = _setup()
    first, second, _ = _protocol_batches(agent)
    before = [p.detach().clone() for p in transform.phi]
    transform.before_policy_update(batch=first, agent=agent)
    stats = transform.after_policy_update(batch=first, agent=agent, reward_scale=0.5)
    assert "shaping/implicit_grad_norm" not in stats
    assert all(torch.equal(a, b) for a, b in zip(before, transform.phi, strict=True))
    assert transform.pending is not None and transform.pending.batch is first
    stats = transform.before_policy_update(batch=second, agent=agent)
    assert stats["shaping/implicit_grad_norm"] > 0
    assert any(not torch.equal(a, b) for a, b in zip(before, transform.phi, strict=True))
    assert transform.pending is None


def test_same_batch_mode_steps_right_after_the_update():
    agent, _, _, transform = _setup(outer_gradient_batch="same")
    first, _, _ = _protocol_batches(agent)
    transform.before_policy_update(batch=first, agent=agent)
    stats = transform.after_policy_update(batch=first, agent=agent, reward_scale=0.5)
    assert stats["shaping/implicit_grad_norm"] > 0
    assert transform.pending is None


@pytest.mark.parametrize("solver", ["fisher", "cg", "neumann", "identity"])
def test_metrics_say_what_they_hold(solver):
    agent, _, _, transform = _setup(solver=solver, outer_max_grad_norm=1e-6)
    first, second, _ = _protocol_batches(agent)
    transform.before_policy_update(batch=first, agent=agent)
    stats = transform.after_policy_update(batch=first, agent=agent, reward_scale=0.5)
    stats |= transform.before_policy_update(batch=second, agent=agent)
    assert all(is_metric_key(key) for key in stats), [k for k in stats if not is_metric_key(k)]
    assert ("shaping/meta_gradient_cosine" in stats) == (solver != "identity")
    assert stats["shaping/implicit_grad_clipped"] == 1.0
    assert stats["shaping/u_norm"] > 0
    # The clipped step: the gradient handed to Adam has the clip's norm, the logged norm is the raw one.
    handed = torch.cat([p.grad.reshape(-1) for p in transform.phi])
    assert float(handed.norm()) == pytest.approx(1e-6, rel=1e-6)
    assert stats["shaping/implicit_grad_norm"] > 1e-6
    assert "shaping/primary_explained_variance" in stats


def test_the_bound_of_f_follows_the_scale_of_r_p():
    generator = torch.Generator().manual_seed(2)
    agent = ActorCritic(obs_dim=4, action_dim=2, discrete=True, value_heads=2).double()
    transform = ImplicitShaping(
        synthetic_context(num_envs=ENVS, num_steps=STEPS),
        ImplicitShapingConfig(learn_bonus=True, bonus_bound=0.5),
    )
    transform.reward_model.double()
    primary = 3.0 * torch.ones(STEPS, ENVS, dtype=DTYPE)
    primary[::2] = -1.0
    batch = synthetic_batch(
        steps=STEPS,
        envs=ENVS,
        agent=agent,
        generator=generator,
        dtype=DTYPE,
        primary_rewards=primary,
    )
    transform.before_policy_update(batch=batch, agent=agent)
    assert float(transform.reward_model.bonus_bound) == pytest.approx(0.5 * 2.0, rel=1e-3)


def test_retired_hyperparameters_are_refused_with_the_reason():
    with pytest.raises(
        ValueError, match="primary_critic_steps' was removed: the primary critic now trains"
    ):
        make_train_config(
            env_id="CartPole-v1",
            method="implicit",
            total_steps=100,
            hyperparameters={"primary_critic_steps": 5},
        )


def _step_on(transform: ImplicitShaping, ascent: float) -> None:
    """One ascent step with the given meta-gradient on z̄ and zero on everything else."""
    gradients = [
        torch.full_like(p, ascent)
        if p is transform.reward_model.helper_weight_base
        else torch.zeros_like(p)
        for p in transform.phi
    ]
    result = implicit.ImplicitGradient(
        phi_gradients=gradients,
        solve=implicit.LinearSolve(
            solution=torch.zeros(1), residual_norm=0.0, iterations=0, negative_curvature=False
        ),
        stats={
            "meta_gradient_norm": abs(ascent),
            "u_norm": 0.0,
            "outer_gradient_norm": 0.0,
            "iterations": 0.0,
            "negative_curvature": 0.0,
        },
    )
    transform._ascend(result, torch.zeros(()))


@pytest.mark.parametrize(("momentum", "moves"), [(0.0, False), (0.9, True)])
def test_without_momentum_the_weight_stops_when_the_evidence_stops(momentum, moves):
    _, _, _, transform = _setup(helper_weight_momentum=momentum, outer_max_grad_norm=0.0)
    base = transform.reward_model.helper_weight_base
    before = base.detach().clone()
    _step_on(transform, -1e-2)  # evidence against the helper: z̄ falls by the step size
    after_evidence = base.detach().clone()
    torch.testing.assert_close(
        after_evidence, before - transform.config.helper_weight_learning_rate, rtol=0, atol=1e-4
    )
    _step_on(transform, 0.0)  # no evidence
    assert torch.equal(base.detach(), after_evidence) is not moves
