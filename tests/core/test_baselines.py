"""The baselines' defining equations, each against a known answer (closed form, telescoping, finite differences)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch
from torch import nn

from core.baselines.bipars import BiparsConfig, BiparsShaping
from core.baselines.dpba import (
    DPBAConfig,
    DPBAShaping,
    expected_potential,
    fit_potential,
    sarsa_targets,
)
from core.baselines.lirpg import lookahead_extrinsic_loss, mixed_rewards
from core.baselines.pbrs import DynamicPBRS, arrival_potentials
from core.baselines.potentials import potential_based_shaping
from core.rl.networks import ActorCritic, mlp
from core.shaping.learner import ImplicitShaping, ImplicitShapingConfig
from tests.core.batches import synthetic_batch as _batch
from tests.core.batches import synthetic_context as _context

# -- DPBA ------------------------------------------------------------------------------------------------------

CHAIN_STATES = 4  # non-terminal states 0..3; moving right from state 3 terminates
CHAIN_GAMMA = 0.9
CHAIN_PI_RIGHT = 0.7
CHAIN_HELPER = np.array([[0.3, -0.5], [1.0, 0.2], [-0.4, 0.6], [0.1, -1.0]])
"""r_h(s, a) of the chain, a = 0 left, a = 1 right."""


def _chain_step(state: int, action: int) -> tuple[int, bool]:
    if action == 0:
        return max(state - 1, 0), False
    return (state + 1, state + 1 == CHAIN_STATES)


def _chain_policy() -> np.ndarray:
    return np.array([1.0 - CHAIN_PI_RIGHT, CHAIN_PI_RIGHT])


def _chain_fixed_point() -> np.ndarray:
    """Φ* = (I − γ P_π)⁻¹ (−r_h) over the 8 state-action pairs (terminal potential 0)."""
    size = CHAIN_STATES * 2
    transition = np.zeros((size, size))
    for s in range(CHAIN_STATES):
        for a in range(2):
            s_next, done = _chain_step(s, a)
            if not done:
                transition[2 * s + a, 2 * s_next : 2 * s_next + 2] = _chain_policy()
    phi = np.linalg.solve(np.eye(size) - CHAIN_GAMMA * transition, -CHAIN_HELPER.reshape(-1))
    return phi.reshape(CHAIN_STATES, 2)


def test_dpba_potential_converges_to_the_td_fixed_point_on_a_chain():
    torch.manual_seed(0)
    pairs = [(s, a) for s in range(CHAIN_STATES) for a in range(2)]
    eye = torch.eye(2 * CHAIN_STATES, dtype=torch.float64)
    inputs = torch.stack([eye[2 * s + a] for s, a in pairs])
    candidates, weights, terminated = [], [], []
    for s, a in pairs:
        s_next, done = _chain_step(s, a)
        s_next = min(s_next, CHAIN_STATES - 1)  # any valid features: a terminal target ignores them
        candidates.append(torch.stack([eye[2 * s_next], eye[2 * s_next + 1]]))
        weights.append(torch.as_tensor(_chain_policy()))
        terminated.append(float(done))
    potential = nn.Linear(2 * CHAIN_STATES, 1).double()
    fit_potential(
        potential=potential,
        optimizer=torch.optim.SGD(potential.parameters(), lr=2.0),
        inputs=inputs,
        next_candidates=torch.stack(candidates),
        next_weights=torch.stack(weights),
        negated_helper=-torch.as_tensor([CHAIN_HELPER[s, a] for s, a in pairs]),
        terminated=torch.as_tensor(terminated, dtype=torch.float64),
        gamma=CHAIN_GAMMA,
        steps=300,
    )
    learned = potential(inputs).squeeze(-1).detach().numpy().reshape(CHAIN_STATES, 2)
    np.testing.assert_allclose(learned, _chain_fixed_point(), atol=1e-4)


def test_dpba_shaping_matches_the_helper_in_expectation_at_the_fixed_point():
    """Harutyunyan et al.'s result: with Φ at its fixed point, E_π[F | s, a] = r_h(s, a)."""
    phi = torch.as_tensor(_chain_fixed_point())
    # Exact expectation over (s', a'), through the same functions the transform uses.
    for s in range(CHAIN_STATES):
        for a in range(2):
            s_next, done = _chain_step(s, a)
            s_next = min(s_next, CHAIN_STATES - 1)
            next_potential = expected_potential(phi[s_next], torch.as_tensor(_chain_policy()))
            shaping = potential_based_shaping(
                potentials=phi[s, a].reshape(1),
                next_potentials=next_potential.reshape(1),
                terminated=torch.tensor([float(done)], dtype=torch.float64),
                gamma=CHAIN_GAMMA,
            )
            assert shaping.item() == pytest.approx(CHAIN_HELPER[s, a], abs=1e-12)
    # Sampled SARSA: F with the next action really taken averages to r_h within sampling error.
    rng = np.random.default_rng(0)
    samples: dict[tuple[int, int], list[float]] = {}
    for _ in range(400):
        s, a = 0, int(rng.random() < CHAIN_PI_RIGHT)
        for _ in range(60):
            s_next, done = _chain_step(s, a)
            a_next = int(rng.random() < CHAIN_PI_RIGHT)
            f = (0.0 if done else CHAIN_GAMMA * phi[s_next, a_next].item()) - phi[s, a].item()
            samples.setdefault((s, a), []).append(f)
            if done:
                break
            s, a = s_next, a_next
    for (s, a), values in samples.items():
        standard_error = np.std(values) / math.sqrt(len(values))
        assert abs(np.mean(values) - CHAIN_HELPER[s, a]) < 4 * standard_error + 1e-9, (s, a)


def test_sarsa_targets_bootstrap_unless_terminated():
    targets = sarsa_targets(
        negated_helper=torch.tensor([0.5, 0.5]),
        next_potentials=torch.tensor([2.0, 2.0]),
        terminated=torch.tensor([0.0, 1.0]),
        gamma=0.9,
    )
    torch.testing.assert_close(targets, torch.tensor([0.5 + 1.8, 0.5]))


def test_dpba_next_action_is_the_taken_one_inside_an_episode_and_the_policy_at_its_boundary():
    generator = torch.Generator().manual_seed(0)
    context = _context()
    agent = ActorCritic(obs_dim=4, action_dim=2, discrete=True)
    truncated = torch.tensor([[0.0], [1.0], [0.0]])
    batch = _batch(steps=3, envs=1, agent=agent, generator=generator, truncated=truncated)
    transform = DPBAShaping(context, DPBAConfig())
    transform.agent = agent
    _, weights = transform._next_candidates(batch)
    torch.testing.assert_close(weights[0], batch.action_features[1, 0])  # a_1 really taken
    probs = torch.softmax(agent.actor(batch.next_obs.flatten(0, 1)), -1).detach()
    torch.testing.assert_close(weights[1], probs[1])  # truncated: expectation under π at s'
    torch.testing.assert_close(weights[2], probs[2])  # rollout end: expectation under π at s'


def test_dpba_starts_with_no_advice():
    generator = torch.Generator().manual_seed(0)
    agent = ActorCritic(obs_dim=4, action_dim=2, discrete=True)
    batch = _batch(steps=5, envs=2, agent=agent, generator=generator)
    transform = DPBAShaping(_context(num_envs=2), DPBAConfig())
    torch.testing.assert_close(transform.training_rewards(batch), batch.primary_rewards)


# -- dynamic PBRS ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("end", ["terminated", "truncated"])
def test_pbrs_shaping_telescopes_along_an_episode_split_across_rollouts(end):
    """Σ_t γ^t F_t = γ^T Φ(s_T, T) − Φ(s_0, 0), exactly, for an episode of T = 7 over two rollouts."""
    gamma, length = 0.9, 7
    helper = torch.linspace(-1.0, 2.0, length, dtype=torch.float64) ** 2 - 0.5
    transform = DynamicPBRS(_context(gamma=gamma))
    transform.previous_helper = transform.previous_helper.double()
    agent = ActorCritic(obs_dim=4, action_dim=2, discrete=True).double()
    shaping = []
    for rows in (range(0, 4), range(4, 7)):
        count = len(rows)
        last = torch.zeros(count, 1, dtype=torch.float64)
        if rows[-1] == length - 1:
            last[-1, 0] = 1.0
        batch = _batch(
            steps=count,
            envs=1,
            agent=agent,
            generator=torch.Generator().manual_seed(rows[0]),
            helper=helper[list(rows)].reshape(count, 1, 1),
            terminated=last if end == "terminated" else None,
            truncated=last if end == "truncated" else None,
            episode_step=np.asarray(list(rows)).reshape(count, 1),
            dtype=torch.float64,
        )
        shaping.append(transform.training_rewards(batch) - batch.primary_rewards)
        transform.after_policy_update(batch=batch, agent=agent, reward_scale=1.0)
    shaping_t = torch.cat(shaping).flatten()
    discounted = (gamma ** torch.arange(length, dtype=torch.float64) * shaping_t).sum()
    final_potential = 0.0 if end == "terminated" else helper[-1].item()
    assert discounted.item() == pytest.approx(gamma**length * final_potential - 0.0, abs=1e-12)


def test_pbrs_potential_is_the_helper_paid_on_arrival():
    helper = torch.tensor([[1.0], [2.0], [3.0]])
    potentials, next_potentials = arrival_potentials(
        helper=helper,
        episode_step=torch.tensor([[5], [0], [1]]),
        previous_helper=torch.tensor([7.0]),
    )
    torch.testing.assert_close(potentials, torch.tensor([[7.0], [0.0], [2.0]]))
    torch.testing.assert_close(next_potentials, helper)


# -- BiPaRS ----------------------------------------------------------------------------------------------------


def test_bipars_meta_gradient_equals_the_implicit_one_with_the_identity_solver():
    generator = torch.Generator().manual_seed(0)
    agent = ActorCritic(obs_dim=4, action_dim=2, discrete=True, value_heads=2)
    batch = _batch(steps=32, envs=2, agent=agent, generator=generator)
    next_batch = _batch(steps=32, envs=2, agent=agent, generator=generator)
    context = _context(num_envs=2)
    bipars_config = BiparsConfig()

    def outer_gradients(make):
        torch.manual_seed(1)
        transform = make()
        # The loop's order: see the batch, (PPO updates), learn from it, then see the next batch, where the
        # outer step of the first update measures g_p.
        transform.before_policy_update(batch=batch, agent=agent)
        transform.after_policy_update(batch=batch, agent=agent, reward_scale=0.5)
        transform.before_policy_update(batch=next_batch, agent=agent)
        return [p.grad.clone() for p in transform.phi], transform

    shared = {f.name: getattr(bipars_config, f.name) for f in dataclasses.fields(BiparsConfig)}
    identity = ImplicitShapingConfig(solver="identity", **shared)
    bipars_grads, bipars = outer_gradients(lambda: BiparsShaping(context, bipars_config))
    implicit_grads, _ = outer_gradients(lambda: ImplicitShaping(context, identity))
    fisher_grads, _ = outer_gradients(
        lambda: ImplicitShaping(context, dataclasses.replace(identity, solver="fisher"))
    )
    assert bipars.config == identity
    assert bipars_grads and any(g.abs().sum() > 0 for g in bipars_grads)
    for ours, theirs in zip(bipars_grads, implicit_grads, strict=True):
        assert torch.equal(ours, theirs)
    assert any(not torch.allclose(a, b) for a, b in zip(bipars_grads, fisher_grads, strict=True)), (
        "the fisher solver should give a different direction (the test would be vacuous)"
    )


# -- LIRPG -----------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("variant", ["mixed", "intrinsic_only"])
@pytest.mark.parametrize("discrete", [False, True])
def test_lirpg_lookahead_gradient_matches_finite_differences(variant, discrete):
    torch.manual_seed(0)
    generator = torch.Generator().manual_seed(0)
    agent = ActorCritic(obs_dim=3, action_dim=2, discrete=discrete, hidden_sizes=(5,)).double()
    batch = _batch(steps=6, envs=2, agent=agent, generator=generator, dtype=torch.float64)
    intrinsic_net = mlp(3 + 2, (4,), 1, activation="tanh", out_gain=1.0).double()
    extrinsic = torch.randn(6, 2, generator=generator, dtype=torch.float64)
    extrinsic = (extrinsic - extrinsic.mean()) / extrinsic.std()
    inputs = torch.cat([batch.obs, batch.action_features], -1)

    def loss() -> torch.Tensor:
        intrinsic = torch.tanh(intrinsic_net(inputs).squeeze(-1))
        value, _ = lookahead_extrinsic_loss(
            agent=agent,
            batch=batch,
            training_rewards=mixed_rewards(
                primary_rewards=batch.primary_rewards,
                intrinsic_rewards=intrinsic,
                variant=variant,
                intrinsic_coef=0.7,
            ),
            extrinsic_advantages=extrinsic,
            reward_scale=0.8,
            reward_clip=100.0,
            gamma=0.9,
            gae_lambda=0.95,
            clip_coef=0.2,
            ent_coef=0.01,
            step_size=0.5,
        )
        return value

    eta = list(intrinsic_net.parameters())
    analytic = torch.cat([g.reshape(-1) for g in torch.autograd.grad(loss(), eta)])
    numeric, eps = [], 1e-6
    for param in eta:
        flat = param.data.view(
            -1
        )  # perturb in place; loss() itself needs autograd (the look-ahead)
        for i in range(flat.numel()):
            original = flat[i].item()
            flat[i] = original + eps
            plus = loss().item()
            flat[i] = original - eps
            minus = loss().item()
            flat[i] = original
            numeric.append((plus - minus) / (2 * eps))
    numeric_t = torch.as_tensor(numeric, dtype=torch.float64)
    assert analytic.abs().max() > 1e-4  # the look-ahead really carries a gradient to η
    torch.testing.assert_close(analytic, numeric_t, rtol=1e-5, atol=1e-8)
