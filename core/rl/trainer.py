"""The PPO loop every method shares; a method changes only the reward transform it plugs in.

Reads top to bottom like CleanRL's ``ppo_continuous_action.py``: collect, score, advantages, update, learn the
reward, report.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable, Generator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from core.config import TrainConfig, ppo_iterations
from core.device import resolve_device
from core.envs.registry import describe_env, make_env
from core.envs.variables import EnvDescription
from core.events import (
    HELPER_NONFINITE_KEY,
    CheckpointSaved,
    Episode,
    EpisodesEnded,
    Event,
    Metrics,
    RunFinished,
    helper_metric_key,
)
from core.provenance import run_provenance, write_run_config
from core.rewards.expression import HelperInputs, HelperReward, compile_helper_reward
from core.rl.adam import Adam
from core.rl.checkpoint import load_training_state, save_checkpoint
from core.rl.experience import ExperienceBatch, ExperienceCollector, make_lockstep_envs
from core.rl.networks import ActorCritic, NumpyPolicy
from core.rl.normalization import ObservationNormalizer, ReturnScaler
from core.rl.ppo import PPOBatch, ppo_update
from core.rl.returns import gae_advantages
from core.rl.transform import RewardTransform, ShapingBatch, TransformContext, one_hot_or_identity

TransformFactory = Callable[[TransformContext], RewardTransform]

SUMMARY_WINDOW = 20
"""Episodes averaged for the run summary's final return."""


HELPER_WARNING_FRACTION = 0.01
"""A helper NaN or infinite on more than this fraction of a run's steps is announced as broken."""


def raise_on_nonfinite_helpers(
    helper_stats: dict[str, float], helper_names: Sequence[str], iteration: int, batch_size: int
) -> None:
    """``strict_helpers``: refuse a batch where any helper was NaN or infinite, naming it and how often.

    Raises:
        ValueError: the first helper with non-finite values in this batch.
    """
    for name in helper_names:
        count = int(helper_stats.get(helper_metric_key(HELPER_NONFINITE_KEY, name), 0))
        if count:
            raise ValueError(
                f"helper {name!r} was NaN or infinite on {count} of {batch_size} steps in iteration "
                f"{iteration} ({count / batch_size:.0%}); strict_helpers fails the run (without it these "
                "values become 0 and are counted)"
            )


def num_iterations(config: TrainConfig) -> int:
    """PPO iterations needed to reach ``total_steps`` (rounded up to whole batches)."""
    return ppo_iterations(config.total_steps, config.ppo.batch_size)


class EpisodeReportClock:
    """When collection reports its ended episodes early: at the run's first, then at most every ``interval_s``."""

    def __init__(self, interval_s: float) -> None:
        self.interval_s = interval_s
        self._last: float | None = None

    def __call__(self) -> bool:
        now = time.monotonic()
        if self._last is not None and now - self._last < self.interval_s:
            return False
        self._last = now
        return True


def collect_reporting_episodes(
    collector: ExperienceCollector,
    policy: NumpyPolicy,
    num_steps: int,
    iteration: int,
    report_due: Callable[[], bool] | None,
) -> Generator[EpisodesEnded, None, tuple[ExperienceBatch, list[Episode], int]]:
    """Collect one batch, yielding EpisodesEnded events as ``report_due`` allows; returns the batch, every
    episode that ended and how many of them (the first ones) were already yielded."""
    collection = collector.collect(policy, num_steps, report_due)
    reported = 0
    while True:
        try:
            early = next(collection)
        except StopIteration as done:
            experience, episodes = done.value
            return experience, episodes, reported
        reported += len(early)
        yield EpisodesEnded(
            iteration=iteration, env_steps=collector.env_steps, episodes=tuple(early)
        )


def train_with_transform(
    config: TrainConfig,
    make_transform: TransformFactory,
    resume_from: str | Path | None = None,
    *,
    episode_report_interval_s: float | None = None,
) -> Generator[Event, None, None]:
    """Train PPO on the rewards ``make_transform`` decides, yielding an event after every iteration.

    ``resume_from`` (a checkpoint of this run) continues the run after the checkpoint's iteration with
    every learner state restored; the envs start fresh episodes (their simulator state is not saved), and
    the first Metrics event is the checkpoint's next iteration.

    ``episode_report_interval_s``: None yields each episode with its iteration's Metrics event; a number
    also yields the episodes that end during collection as EpisodesEnded events, the run's first at once
    and then at most every that many seconds (the Metrics event then carries only the rest). Training is
    the same either way.
    """
    ppo = config.ppo
    resumed = None if resume_from is None else load_training_state(resume_from, config)
    torch.set_num_threads(config.torch_threads)
    torch.manual_seed(config.seed)
    device = resolve_device(config.device)
    if config.run_dir is not None:
        write_run_config(config.run_dir, config, run_provenance(device))
    rng = np.random.default_rng(config.seed)
    helper_rng = np.random.default_rng([config.seed, 1])
    shuffle_generator = torch.Generator().manual_seed(config.seed)

    env_description = describe_env(config.env_id)
    helpers = [compile_helper_reward(h.expression, env_description) for h in config.helpers]
    helper_names = tuple(h.name for h in config.helpers)
    envs = make_lockstep_envs(
        [lambda: make_env(config.env_id, delay=config.delay)] * ppo.num_envs,
        # A resumed run's envs get seeds of their own (the iteration's), so its episodes stay reproducible.
        seed=config.seed if resumed is None else config.seed + 1_000 * int(resumed["iteration"]),
        mode=ppo.vector_mode,
    )
    try:
        transform = make_transform(transform_context(config, env_description, device))
        discrete = env_description.action_kind == "discrete"
        action_dim = env_description.num_actions if discrete else env_description.action_dim
        assert action_dim is not None
        agent = ActorCritic(
            obs_dim=env_description.obs_dim,
            action_dim=action_dim,
            discrete=discrete,
            hidden_sizes=ppo.hidden_sizes,
            activation=ppo.activation,
            log_std_init=ppo.log_std_init,
            value_heads=2 if transform.primary_value_head else 1,
        ).to(device)
        # torch's Adam without torch.optim's start-up cost; flat: the agent's parameters become views of one
        # buffer, so each minibatch's step is a few ops on it (built here, before anything holds their storage).
        optimizer = Adam(agent.parameters(), lr=ppo.learning_rate, eps=1e-5, flat=True)
        normalizer = ObservationNormalizer(
            env_description.obs_dim, enabled=ppo.normalize_observations, clip=ppo.obs_clip
        )
        collector = ExperienceCollector(envs, normalizer, rng)
        scaler = ReturnScaler(ppo.num_envs, enabled=ppo.normalize_rewards, gamma=ppo.gamma)
        shaped_running = np.zeros(ppo.num_envs)
        recent_returns: deque[float] = deque(maxlen=SUMMARY_WINDOW)
        iterations = num_iterations(config)
        first_iteration, elapsed_before = 1, 0.0
        if resumed is not None:
            agent.load_state_dict(resumed["agent"])
            optimizer.load_state_dict(resumed["optimizer"])
            normalizer.stats.load_state_dict(resumed["obs_normalizer"])
            scaler.load_state_dict(resumed["reward_scaler"])
            transform.load_training_state(resumed["transform"])
            restore_generators(
                resumed["generators"],
                actions=rng,
                helpers=helper_rng,
                shuffle=shuffle_generator,
            )
            recent_returns.extend(float(r) for r in resumed["recent_returns"])
            collector.env_steps = int(resumed["env_steps"])
            first_iteration = int(resumed["iteration"]) + 1
            elapsed_before = float(resumed["elapsed_seconds"])
        next_checkpoint = next_checkpoint_step(config, collector.env_steps)
        start = time.perf_counter() - elapsed_before
        steps_at_start, clock_at_start = collector.env_steps, time.perf_counter()
        report_due = (
            None
            if episode_report_interval_s is None
            else EpisodeReportClock(episode_report_interval_s)
        )

        for iteration in range(first_iteration, iterations + 1):
            # 1. Collect experience with the current policy (a numpy copy, for speed).
            lr = ppo.learning_rate * (1.0 - (iteration - 1) / iterations if ppo.anneal_lr else 1.0)
            for group in optimizer.param_groups:
                group["lr"] = lr
            experience, episodes, reported = yield from collect_reporting_episodes(
                collector, agent.numpy_policy(), ppo.num_steps, iteration, report_due
            )
            batch, helper_stats = shaping_batch(
                experience, agent, helpers, helper_names, helper_rng, env_description, device
            )
            if config.strict_helpers:
                raise_on_nonfinite_helpers(helper_stats, helper_names, iteration, ppo.batch_size)

            # 2. Let the method see the fresh batch (the implicit learner's outer step), score it with the
            #    method's reward, then scale it as NormalizeReward would.
            early_stats = transform.before_policy_update(batch=batch, agent=agent)
            with torch.no_grad():
                train_rewards = transform.training_rewards(batch)
            train_rewards_np = train_rewards.double().cpu().numpy()
            scale = scaler.observe(
                transform.normalisation_rewards(batch, train_rewards).double().cpu().numpy(),
                experience.episode_ended,
            )
            scaled = (train_rewards * scale).clamp(-ppo.reward_clip, ppo.reward_clip)
            shaped_returns = _episode_sums(
                train_rewards_np, experience.episode_ended, shaped_running
            )

            # 3. Advantages by GAE with the method's discount, then the PPO update.
            with torch.no_grad():
                advantages = gae_advantages(
                    rewards=scaled.float(),
                    values=batch.values,
                    next_values=batch.next_values,
                    terminated=batch.terminated,
                    episode_ended=batch.episode_ended,
                    gamma=transform.discount(),
                    gae_lambda=ppo.gae_lambda,
                )
            primary_returns = transform.primary_returns(batch)
            flat = PPOBatch(
                obs=batch.obs.flatten(0, 1),
                actions=batch.actions.flatten(0, 1),
                log_probs=batch.log_probs.flatten(),
                values=batch.values.flatten(),
                advantages=advantages.flatten(),
                returns=(advantages + batch.values).flatten(),
                primary_values=None
                if batch.primary_values is None
                else batch.primary_values.flatten(),
                primary_returns=None if primary_returns is None else primary_returns.flatten(),
            )
            train_stats = ppo_update(
                agent=agent,
                optimizer=optimizer,
                batch=flat,
                config=ppo,
                generator=shuffle_generator,
            )

            # 4. Let the method learn its reward from the same batch (outer step, potentials, ...).
            shaping_stats = transform.after_policy_update(
                batch=batch, agent=agent, reward_scale=scale
            )

            # 5. Report.
            recent_returns.extend(e.episode_return for e in episodes)
            elapsed = time.perf_counter() - start
            values: dict[str, float] = {
                **train_stats,
                **helper_stats,
                **early_stats,
                **shaping_stats,
                "train/learning_rate": lr,
                "train/reward_scale": scale,
                "rollout/primary_reward_mean": float(experience.rewards.mean()),
                "rollout/training_reward_mean": float(train_rewards_np.mean()),
                "rollout/episodes": float(len(episodes)),
                "time/steps_per_second": (collector.env_steps - steps_at_start)
                / (time.perf_counter() - clock_at_start),
                "time/elapsed_seconds": elapsed,
            }
            if episodes:
                values["rollout/episode_return"] = float(
                    np.mean([e.episode_return for e in episodes])
                )
                values["rollout/episode_length"] = float(np.mean([e.length for e in episodes]))
            if shaped_returns:
                values["rollout/shaped_return"] = float(np.mean(shaped_returns))
            yield Metrics(
                iteration=iteration,
                env_steps=collector.env_steps,
                values={k: v for k, v in values.items() if math.isfinite(v)},
                episodes=tuple(episodes[reported:]),
            )
            last = iteration == iterations
            if config.run_dir is not None and (collector.env_steps >= next_checkpoint or last):
                path = save_checkpoint(
                    Path(config.run_dir) / "checkpoints" / f"step_{collector.env_steps:09d}.pt",
                    config=config,
                    agent=agent,
                    normalizer=normalizer,
                    transform_state=transform.state_dict(),
                    env_steps=collector.env_steps,
                    training_state={
                        "iteration": iteration,
                        "env_steps": collector.env_steps,
                        "elapsed_seconds": time.perf_counter() - start,
                        "agent": agent.state_dict(),
                        "optimizer": optimizer.state_dict(),
                        "obs_normalizer": normalizer.stats.state_dict(),
                        "reward_scaler": scaler.state_dict(),
                        "transform": transform.training_state(),
                        "generators": generator_states(
                            actions=rng, helpers=helper_rng, shuffle=shuffle_generator
                        ),
                        "recent_returns": list(recent_returns),
                    },
                )
                next_checkpoint = next_checkpoint_step(config, collector.env_steps)
                yield CheckpointSaved(env_steps=collector.env_steps, path=str(path))

        elapsed = time.perf_counter() - start
        summary = {
            "time/elapsed_seconds": elapsed,
            "time/steps_per_second": collector.env_steps / max(elapsed, 1e-9),
        }
        if recent_returns:
            summary["rollout/episode_return"] = float(np.mean(recent_returns))
        yield RunFinished(env_steps=collector.env_steps, summary=summary)
    finally:
        envs.close()


def next_checkpoint_step(config: TrainConfig, env_steps: int) -> float:
    """The first multiple of ``checkpoint_every_steps`` above ``env_steps`` (inf when only the last is saved)."""
    every = config.checkpoint_every_steps
    return (env_steps // every + 1) * every if every else math.inf


def generator_states(
    *, actions: np.random.Generator, helpers: np.random.Generator, shuffle: torch.Generator
) -> dict[str, object]:
    """The random state a resumed run continues from: action sampling, helper noise, minibatch order,
    and torch's global generator (network initialisation, dropout-free sampling in the methods)."""
    return {
        "actions": actions.bit_generator.state,
        "helpers": helpers.bit_generator.state,
        "shuffle": shuffle.get_state(),
        "torch": torch.get_rng_state(),
    }


def restore_generators(
    states: dict[str, Any],
    *,
    actions: np.random.Generator,
    helpers: np.random.Generator,
    shuffle: torch.Generator,
) -> None:
    actions.bit_generator.state = states["actions"]
    helpers.bit_generator.state = states["helpers"]
    shuffle.set_state(states["shuffle"])
    torch.set_rng_state(states["torch"])


def transform_context(
    config: TrainConfig, env_description: EnvDescription, device: torch.device
) -> TransformContext:
    """What a method's reward transform is told about the run."""
    ppo = config.ppo
    return TransformContext(
        env=env_description,
        helper_names=tuple(h.name for h in config.helpers),
        gamma=ppo.gamma,
        gae_lambda=ppo.gae_lambda,
        num_envs=ppo.num_envs,
        reward_clip=ppo.reward_clip,
        ent_coef=ppo.ent_coef,
        total_steps=config.total_steps,
        seed=config.seed,
        device=device,
        ppo=ppo,
    )


def shaping_batch(
    experience: ExperienceBatch,
    agent: ActorCritic,
    helpers: Sequence[HelperReward],
    helper_names: tuple[str, ...],
    helper_rng: np.random.Generator,
    env_description: EnvDescription,
    device: torch.device,
) -> tuple[ShapingBatch, dict[str, float]]:
    """Tensors of a collected batch, its helper rewards r_h ``[T, N, K]``, and the old log-probs and values."""
    steps, n = experience.rewards.shape
    flat = steps * n
    stats: dict[str, float] = {}
    helper_values = np.zeros((steps, n, len(helpers)))
    if helpers:
        inputs = HelperInputs(
            obs=experience.obs_raw.reshape(flat, -1),
            action=experience.env_actions.reshape(flat, -1),
            next_obs=experience.next_obs_raw.reshape(flat, -1),
            t=experience.episode_step.reshape(flat).astype(np.float64),
            done=experience.episode_ended.reshape(flat).astype(np.float64),
        )
        for k, (name, helper) in enumerate(zip(helper_names, helpers, strict=True)):
            output = helper(inputs, rng=helper_rng)
            helper_values[:, :, k] = np.asarray(output.values).reshape(steps, n)
            stats[helper_metric_key("shaping/helper_reward_mean", name)] = float(
                output.values.mean()
            )
            stats[helper_metric_key(HELPER_NONFINITE_KEY, name)] = float(output.num_nonfinite)
            stats[helper_metric_key("shaping/helper_clipped", name)] = float(output.num_clipped)

    def tensor(array: np.ndarray, dtype: torch.dtype = torch.float32) -> torch.Tensor:
        return torch.as_tensor(array, device=device).to(dtype)

    obs = tensor(experience.obs)
    next_obs = tensor(experience.next_obs)
    actions = tensor(experience.actions, torch.int64 if agent.discrete else torch.float32)
    with torch.no_grad():
        log_probs, _ = agent.log_prob_entropy(obs.flatten(0, 1), actions.flatten(0, 1))
        all_values = agent.values(obs.flatten(0, 1)).reshape(steps, n, -1)
        all_next_values = agent.values(next_obs.flatten(0, 1)).reshape(steps, n, -1)
    values, next_values = all_values[..., 0], all_next_values[..., 0]
    primary = all_values.shape[-1] > 1
    batch = ShapingBatch(
        experience=experience,
        obs=obs,
        next_obs=next_obs,
        actions=actions,
        action_features=tensor(one_hot_or_identity(experience.env_actions, env_description)),
        primary_rewards=tensor(experience.rewards),
        helper_rewards=tensor(helper_values),
        terminated=tensor(experience.terminated),
        episode_ended=tensor(experience.episode_ended),
        log_probs=log_probs.reshape(steps, n),
        values=values,
        next_values=next_values,
        primary_values=all_values[..., 1] if primary else None,
        primary_next_values=all_next_values[..., 1] if primary else None,
    )
    return batch, stats


def _episode_sums(
    rewards: np.ndarray, episode_ended: np.ndarray, running: np.ndarray
) -> list[float]:
    """Sum ``[T, N]`` rewards per episode; ``running`` carries unfinished sums across rollouts (updated)."""
    finished: list[float] = []
    for t in range(rewards.shape[0]):
        running += rewards[t]
        if episode_ended[t].any():
            finished.extend(running[episode_ended[t]].tolist())
            running[episode_ended[t]] = 0.0
    return finished
