"""The hand-written PPO gradient against autograd on the reference losses of core.rl.ppo, in float64."""

from __future__ import annotations

import pytest
import torch

from core.config import PPOConfig
from core.rl.adam import Adam
from core.rl.networks import ActorCritic
from core.rl.ppo import PPOBatch, clipped_surrogate_loss, ppo_update, value_loss
from core.rl.ppo_gradient import GradientTargets, Minibatch, ppo_loss_gradient

N, OBS_DIM = 48, 5


def _agent(*, discrete: bool, activation: str, heads: int, hidden: tuple[int, ...]) -> ActorCritic:
    torch.manual_seed(3)
    agent = ActorCritic(
        obs_dim=OBS_DIM,
        action_dim=4 if discrete else 2,
        discrete=discrete,
        hidden_sizes=hidden,
        activation=activation,  # type: ignore[arg-type]
        log_std_init=-0.3,
        value_heads=heads,
    ).double()
    # Larger output layers than the init's 0.01 gain, so the policy's gradients are not all tiny.
    with torch.no_grad():
        agent.actor[-1].weight.mul_(50.0)
    return agent


def _minibatch(agent: ActorCritic, heads: int) -> Minibatch:
    generator = torch.Generator().manual_seed(5)
    obs = torch.randn(N, OBS_DIM, generator=generator, dtype=torch.float64)
    with torch.no_grad():
        if agent.discrete:
            actions = torch.randint(0, agent.action_dim, (N,), generator=generator)
        else:
            actions = torch.randn(N, agent.action_dim, generator=generator, dtype=torch.float64)
        log_prob, _ = agent.log_prob_entropy(obs, actions)
        values = agent.values(obs)
    # Old log-probabilities and values spread around the current ones: ratios and value steps fall inside and
    # outside the clip range, on both sides.
    old_log_probs = log_prob + 0.4 * torch.randn(N, generator=generator, dtype=torch.float64)
    old_values = values + 0.4 * torch.randn(N, heads, generator=generator, dtype=torch.float64)
    returns = values + torch.randn(N, heads, generator=generator, dtype=torch.float64)
    if heads == 1:
        old_values, returns = old_values[:, 0], returns[:, 0]
    advantages = torch.randn(N, generator=generator, dtype=torch.float64)
    return Minibatch(obs, actions, old_log_probs, advantages, old_values, returns)


def _reference_loss(
    agent: ActorCritic, mb: Minibatch, *, clip_value_loss: bool, ent_coef: float, vf_coef: float
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The PPO loss as ppo_update minimises it, from core.rl.ppo's functions; also log pi and every V."""
    log_prob, entropy = agent.log_prob_entropy(mb.obs, mb.actions)
    policy_loss, _, _ = clipped_surrogate_loss(
        log_prob=log_prob, old_log_prob=mb.old_log_probs, advantages=mb.advantages, clip_coef=0.2
    )
    values = agent.values(mb.obs) if mb.old_values.dim() == 2 else agent.value(mb.obs)
    per_head = value_loss(
        values=values,
        old_values=mb.old_values,
        returns=mb.returns,
        clip_coef=0.2 if clip_value_loss else None,
        per_column=mb.old_values.dim() == 2,
    )
    loss = policy_loss - ent_coef * entropy.mean() + vf_coef * per_head.sum()
    return loss, log_prob, agent.values(mb.obs)


@pytest.mark.parametrize("discrete", [False, True], ids=["gaussian", "categorical"])
@pytest.mark.parametrize("activation", ["tanh", "relu"])
@pytest.mark.parametrize("heads", [1, 2])
@pytest.mark.parametrize("clip_value_loss", [True, False], ids=["vclip", "no-vclip"])
@pytest.mark.parametrize("ent_coef", [0.0, 0.05])
def test_the_gradient_is_autograds_of_the_reference_loss(
    discrete: bool, activation: str, heads: int, clip_value_loss: bool, ent_coef: float
) -> None:
    agent = _agent(discrete=discrete, activation=activation, heads=heads, hidden=(16, 8))
    mb = _minibatch(agent, heads)
    loss, log_prob, values = _reference_loss(
        agent, mb, clip_value_loss=clip_value_loss, ent_coef=ent_coef, vf_coef=0.7
    )
    params = [p for p in agent.parameters() if p.requires_grad]
    expected = torch.autograd.grad(loss, params)

    grads = {p: torch.full_like(p, float("nan")) for p in params}
    with torch.no_grad():
        forward = ppo_loss_gradient(
            agent,
            mb,
            clip_coef=0.2,
            clip_value_loss=clip_value_loss,
            ent_coef=ent_coef,
            vf_coef=0.7,
            grads=GradientTargets.of(agent, grads),
        )
    for param, want in zip(params, expected, strict=True):
        torch.testing.assert_close(grads[param], want, rtol=1e-10, atol=1e-12)
    # The forward pass it returns (the update's statistics are computed from it) is the agent's own.
    torch.testing.assert_close(forward.log_prob, log_prob.detach(), rtol=1e-12, atol=1e-14)
    torch.testing.assert_close(forward.values, values.detach(), rtol=1e-12, atol=1e-14)


def test_the_minibatch_really_spans_the_clipped_and_unclipped_cases() -> None:
    # Without both sides present the test above would not exercise the gradient's masks.
    agent = _agent(discrete=False, activation="tanh", heads=1, hidden=(16, 8))
    mb = _minibatch(agent, 1)
    with torch.no_grad():
        log_prob, _ = agent.log_prob_entropy(mb.obs, mb.actions)
        _, _, clip_fraction = clipped_surrogate_loss(
            log_prob=log_prob,
            old_log_prob=mb.old_log_probs,
            advantages=mb.advantages,
            clip_coef=0.2,
        )
        step = (agent.value(mb.obs) - mb.old_values).abs()
    assert 0.2 < clip_fraction.item() < 0.8
    assert 0.2 < (step > 0.2).double().mean().item() < 0.8


@pytest.mark.parametrize("hidden", [(8,), (16, 8, 8)], ids=["one-layer", "three-layers"])
def test_any_depth_of_mlp(hidden: tuple[int, ...]) -> None:
    agent = _agent(discrete=False, activation="tanh", heads=1, hidden=hidden)
    mb = _minibatch(agent, 1)
    loss, _, _ = _reference_loss(agent, mb, clip_value_loss=True, ent_coef=0.0, vf_coef=0.5)
    params = [p for p in agent.parameters() if p.requires_grad]
    expected = torch.autograd.grad(loss, params)
    grads = {p: torch.empty_like(p) for p in params}
    with torch.no_grad():
        ppo_loss_gradient(
            agent,
            mb,
            clip_coef=0.2,
            clip_value_loss=True,
            ent_coef=0.0,
            vf_coef=0.5,
            grads=GradientTargets.of(agent, grads),
        )
    for param, want in zip(params, expected, strict=True):
        torch.testing.assert_close(grads[param], want, rtol=1e-10, atol=1e-12)


def test_one_ppo_step_is_autograd_with_torchs_clip_and_adam() -> None:
    # One epoch of one minibatch: ppo_update's step against the textbook one (autograd, torch's
    # clip_grad_norm_ and torch.optim.Adam), from the same parameters.
    config = PPOConfig(num_steps=N, num_minibatches=1, num_epochs=1, normalize_advantages=True)
    ours, reference = (
        _agent(discrete=False, activation="tanh", heads=1, hidden=(16, 8)) for _ in range(2)
    )
    mb = _minibatch(ours, 1)
    batch = PPOBatch(
        obs=mb.obs,
        actions=mb.actions,
        log_probs=mb.old_log_probs,
        values=mb.old_values,
        advantages=mb.advantages,
        returns=mb.returns,
    )
    stats = ppo_update(
        agent=ours,
        optimizer=Adam(ours.parameters(), lr=1e-2, eps=1e-5, flat=True),
        batch=batch,
        config=config,
        generator=torch.Generator().manual_seed(0),
    )

    optimizer = torch.optim.Adam(reference.parameters(), lr=1e-2, eps=1e-5)
    normalized = (mb.advantages - mb.advantages.mean()) / (mb.advantages.std() + 1e-8)
    loss, _, _ = _reference_loss(
        reference,
        Minibatch(mb.obs, mb.actions, mb.old_log_probs, normalized, mb.old_values, mb.returns),
        clip_value_loss=True,
        ent_coef=0.0,
        vf_coef=config.vf_coef,
    )
    with torch.no_grad():
        log_prob, entropy = reference.log_prob_entropy(mb.obs, mb.actions)
        policy_loss, approx_kl, _ = clipped_surrogate_loss(
            log_prob=log_prob, old_log_prob=mb.old_log_probs, advantages=normalized, clip_coef=0.2
        )
    # The statistics are the minibatch's loss terms before its step (summed in float32).
    assert stats["train/policy_loss"] == pytest.approx(policy_loss.item(), rel=1e-6)
    assert stats["train/approx_kl"] == pytest.approx(approx_kl.item(), rel=1e-6)
    assert stats["train/entropy"] == pytest.approx(entropy.mean().item(), rel=1e-6)
    loss.backward()
    norm = torch.nn.utils.clip_grad_norm_(reference.parameters(), config.max_grad_norm)
    assert norm.item() > config.max_grad_norm  # the clip is exercised
    optimizer.step()
    for mine, theirs in zip(ours.parameters(), reference.parameters(), strict=True):
        torch.testing.assert_close(mine, theirs, rtol=1e-10, atol=1e-12)
        assert mine.grad is None  # the update leaves no gradient views behind
