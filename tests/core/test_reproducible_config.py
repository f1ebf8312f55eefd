"""A run's whole config survives the trip to JSON/YAML and back; devices resolve or are refused with why."""

import dataclasses

import pytest
import torch
import yaml

import core

TINY = {"num_steps": 32, "num_minibatches": 2, "num_epochs": 1}


@pytest.mark.parametrize("method", sorted(core.METHODS))
def test_config_to_dict_and_back_is_the_same_config_for_every_method(method):
    config = core.make_train_config(
        env_id="Pendulum-v1",
        method=method,
        total_steps=96,
        seed=7,
        delay=3,
        helpers=(core.HelperSpec(name="still", expression="-abs(theta_dot)"),),
        hyperparameters={**TINY, "hidden_sizes": (16, 8)},
        device="cpu",
    )
    # Through YAML, as config.yaml stores it: tuples come back as lists and must become tuples again.
    data = yaml.safe_load(yaml.safe_dump(core.config_to_dict(config)))
    assert core.config_from_dict(data) == config
    assert data["ppo"]["hidden_sizes"] == [16, 8]
    # Every hyperparameter is spelled out, not only the ones that were changed.
    assert set(data["ppo"]) == {f.name for f in dataclasses.fields(core.PPOConfig)}
    spec = core.get_method(method)
    if spec.config_cls is None:
        assert data["method_config"] is None
    else:
        assert set(data["method_config"]) == {f.name for f in dataclasses.fields(spec.config_cls)}


def test_an_older_file_without_newer_fields_takes_their_defaults():
    data = core.config_to_dict(
        core.make_train_config(env_id="CartPole-v1", method="ppo", total_steps=64)
    )
    del data["device"], data["ppo"]["log_std_init"]
    config = core.config_from_dict(data)
    assert config.device == core.TrainConfig().device
    assert config.ppo.log_std_init == core.PPOConfig().log_std_init


@pytest.mark.parametrize("device", ["gpu", "cuda:", "cuda:x", "CPU", "cuda:0:1", ""])
def test_a_malformed_device_is_refused_by_the_config(device):
    with pytest.raises(ValueError, match="device must be auto, cpu, cuda or cuda:N"):
        core.make_train_config(env_id="CartPole-v1", method="ppo", total_steps=64, device=device)


def test_auto_is_the_cpu_where_torch_sees_no_gpu_and_cuda_is_then_refused_with_why(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert core.resolve_device("auto") == torch.device("cpu")
    assert core.resolve_device("cpu") == torch.device("cpu")
    for device in ("cuda", "cuda:1"):
        with pytest.raises(
            ValueError, match=f"device '{device}' asked for, but torch .* sees no CUDA GPU"
        ):
            core.resolve_device(device)


def test_auto_is_the_first_gpu_where_torch_sees_one_and_a_missing_index_is_refused(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 2)
    assert core.resolve_device("auto") == torch.device("cuda", 0)
    assert core.resolve_device("cuda") == torch.device("cuda", 0)
    assert core.resolve_device("cuda:1") == torch.device("cuda", 1)
    with pytest.raises(ValueError, match="this process sees 2 CUDA GPU"):
        core.resolve_device("cuda:2")


def test_training_writes_config_yaml_with_the_whole_config_and_what_trained_it(tmp_path):
    config = core.make_train_config(
        env_id="CartPole-v1",
        method="implicit",
        total_steps=64,
        hyperparameters=TINY,
        run_dir=str(tmp_path),
    )
    for _ in core.train(config):
        pass
    data, provenance = core.read_run_config(tmp_path / core.RUN_CONFIG_FILE)
    assert core.config_from_dict(data) == config
    assert provenance["device"] == core.describe_device(core.resolve_device("auto"))
    assert provenance["versions"]["torch"] == torch.__version__
    assert set(provenance["versions"]) == {
        "python",
        "rewardlab",
        "torch",
        "gymnasium",
        "mujoco",
        "numpy",
    }
    assert provenance["git_commit"] == core.git_commit()


def test_a_file_that_is_not_a_run_config_is_refused_by_name(tmp_path):
    path = tmp_path / "config.yaml"
    path.write_text("- just\n- a list\n")
    with pytest.raises(ValueError, match=r"not a run's config\.yaml"):
        core.read_run_config(path)
    path.write_text("config: [unclosed\n")
    with pytest.raises(ValueError, match="is not valid YAML"):
        core.read_run_config(path)


def test_strict_helpers_fails_the_run_naming_the_helper_and_how_often():
    config = core.make_train_config(
        env_id="CartPole-v1",
        method="naive",
        total_steps=64,
        helpers=(core.HelperSpec(name="risky", expression="0.1 * sqrt(x)"),),
        hyperparameters=TINY,
        strict_helpers=True,
    )
    with pytest.raises(
        ValueError, match=r"helper 'risky' was NaN or infinite on \d+ of 32 steps in iteration 1"
    ):
        list(core.train(config))
    # Without it the run trains, the NaNs counted.
    relaxed = dataclasses.replace(config, strict_helpers=False)
    metrics = [e for e in core.train(relaxed) if isinstance(e, core.Metrics)]
    assert sum(m.values["shaping/helper_nonfinite/risky"] for m in metrics) > 0
    assert core.config_from_dict(core.config_to_dict(config)).strict_helpers is True
