import numpy as np
import pytest
import torch

from core import CheckpointSaved, load_policy, make_env, train
from core.rl.checkpoint import save_checkpoint
from core.rl.networks import ActorCritic
from core.rl.normalization import ObservationNormalizer


@pytest.mark.parametrize("env_id", ["CartPole-v1", "Hopper-v5"])
def test_checkpoint_round_trip_acts_identically(make_tiny_config, env_id, tmp_path):
    config = make_tiny_config(env_id=env_id, run_dir=str(tmp_path))
    checkpoints = [e for e in train(config) if isinstance(e, CheckpointSaved)]
    policy = load_policy(checkpoints[-1].path)
    assert policy.env_id == env_id and policy.env_steps == 128
    env = make_env(env_id)
    obs = np.stack([env.reset(seed=s)[0] for s in range(8)]).astype(np.float64)
    reloaded = load_policy(checkpoints[-1].path)
    np.testing.assert_array_equal(policy.act(obs), reloaded.act(obs))
    # Sampling with the same generator state also matches.
    a = policy.act(obs, deterministic=False, rng=np.random.default_rng(4))
    b = reloaded.act(obs, deterministic=False, rng=np.random.default_rng(4))
    np.testing.assert_array_equal(a, b)


def test_checkpoint_keeps_normalisation_statistics_and_weights(make_tiny_config, tmp_path):
    config = make_tiny_config(env_id="Hopper-v5")
    agent = ActorCritic(obs_dim=11, action_dim=3, discrete=False)
    normalizer = ObservationNormalizer(11, enabled=True, clip=10.0)
    normalizer.update(np.random.default_rng(0).normal(3.0, 2.0, size=(100, 11)))
    path = save_checkpoint(
        tmp_path / "c.pt",
        config=config,
        agent=agent,
        normalizer=normalizer,
        transform_state={},
        env_steps=7,
    )
    policy = load_policy(path)
    np.testing.assert_array_equal(policy.normalizer.stats.mean, normalizer.stats.mean)
    np.testing.assert_array_equal(policy.normalizer.stats.var, normalizer.stats.var)
    for (name, p), (_, q) in zip(
        agent.state_dict().items(), policy.agent.state_dict().items(), strict=True
    ):
        assert torch.equal(p, q), name
    # The numpy acting path and the torch network agree on the mean action.
    obs = np.random.default_rng(1).normal(size=(5, 11))
    with torch.no_grad():
        mean = (
            policy.agent.actor(torch.as_tensor(policy.normalizer.normalize(obs))).double().numpy()
        )
    np.testing.assert_allclose(policy.act(obs), mean, rtol=1e-5, atol=1e-6)


def test_loading_a_foreign_file_fails_clearly(tmp_path):
    path = tmp_path / "x.pt"
    torch.save({"hello": 1}, path)
    with pytest.raises(ValueError, match="not a RewardLab checkpoint"):
        load_policy(path)


def test_a_checkpoint_write_removes_what_a_write_cut_short_left(make_tiny_config, tmp_path):
    """A worker killed inside torch.save leaves step_*.pt.tmp; the run's next checkpoint removes it and keeps
    the whole checkpoints (and files that are not checkpoint temporaries)."""
    config = make_tiny_config(env_id="Hopper-v5")
    agent = ActorCritic(obs_dim=11, action_dim=3, discrete=False)
    normalizer = ObservationNormalizer(11, enabled=True, clip=10.0)
    folder = tmp_path / "checkpoints"
    folder.mkdir()
    (folder / "step_000002048.pt.tmp").write_bytes(b"half a checkpoint")
    (folder / "notes.tmp").write_text("not ours")

    def save(steps: int) -> None:
        save_checkpoint(
            folder / f"step_{steps:09d}.pt",
            config=config,
            agent=agent,
            normalizer=normalizer,
            transform_state={},
            env_steps=steps,
        )

    save(1024)
    save(4096)
    assert sorted(p.name for p in folder.iterdir()) == [
        "notes.tmp",
        "step_000001024.pt",
        "step_000004096.pt",
    ]
    assert load_policy(folder / "step_000001024.pt").agent.obs_dim == 11
