import dataclasses

import pytest

from core import METHODS, PPOConfig, TrainConfig, config_from_dict, make_train_config
from core.config import field_docs


def test_minibatches_must_divide_the_batch():
    with pytest.raises(ValueError, match="num_minibatches = 3"):
        PPOConfig(num_steps=64, num_minibatches=3)


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("learning_rate", 0.0, "learning_rate must be > 0"),
        ("gamma", 1.5, "gamma must be in"),
        ("activation", "gelu", "activation"),
    ],
)
def test_invalid_ppo_values_name_the_field(field, value, message):
    with pytest.raises(ValueError, match=message):
        PPOConfig(**{field: value})


def test_duplicate_helper_names_are_refused():
    from core import HelperSpec

    with pytest.raises(ValueError, match="repeated: a"):
        TrainConfig(
            helpers=(HelperSpec(name="a", expression="1"), HelperSpec(name="a", expression="2"))
        )


def test_unknown_hyperparameters_are_refused_with_the_valid_ones():
    with pytest.raises(
        ValueError, match=r"unknown hyperparameter.*lerning_rate.*valid: .*learning_rate"
    ):
        make_train_config(
            env_id="CartPole-v1", method="ppo", total_steps=10, hyperparameters={"lerning_rate": 1}
        )


def test_flat_hyperparameters_route_to_ppo():
    config = make_train_config(
        env_id="CartPole-v1", method="ppo", total_steps=10, hyperparameters={"learning_rate": 1e-3}
    )
    assert config.ppo.learning_rate == 1e-3


@pytest.mark.parametrize("method", sorted(METHODS))
def test_every_hyperparameter_has_a_docstring(method):
    for param in METHODS[method].hyperparameters():
        assert param.doc, f"{param.group}.{param.name} has no docstring"


def test_field_docs_reads_the_docstring_under_each_field():
    docs = field_docs(PPOConfig)
    assert docs["learning_rate"] == "Adam step size for the policy and value networks."
    assert set(docs) == {f.name for f in dataclasses.fields(PPOConfig)}


def test_defaults_match_sb3_and_cleanrl():
    ppo = PPOConfig()
    assert (
        ppo.num_steps,
        ppo.num_epochs,
        ppo.num_minibatches,
        ppo.hidden_sizes,
        ppo.learning_rate,
        ppo.num_envs,
    ) == (
        2048,
        10,
        32,
        (64, 64),
        3e-4,
        1,
    )
    assert ppo.minibatch_size == 64


def test_a_stored_config_without_its_required_fields_is_refused_naming_them():
    with pytest.raises(ValueError, match="no env_id, total_steps"):
        config_from_dict({"method": "ppo", "seed": 3})
