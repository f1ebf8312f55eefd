"""Training on a CUDA GPU: deselected by default (``-m 'not gpu'``); run with ``pytest -m gpu`` on a machine
with one. Every method trains there, and its checkpoint loads and acts on the CPU."""

import numpy as np
import pytest
import torch

import core

pytestmark = pytest.mark.gpu

TINY = {"num_steps": 64, "num_minibatches": 2, "num_epochs": 2}


@pytest.mark.parametrize("method", sorted(core.METHODS))
def test_every_method_trains_on_the_gpu_and_its_checkpoint_acts_on_the_cpu(method, tmp_path):
    assert torch.cuda.is_available(), "the gpu tests need a CUDA GPU"
    config = core.make_train_config(
        env_id="Pendulum-v1",
        method=method,
        total_steps=256,
        helpers=(core.HelperSpec(name="still", expression="-abs(theta_dot)"),),
        hyperparameters=TINY,
        run_dir=str(tmp_path),
        device="auto",
    )
    metrics = [e for e in core.train(config) if isinstance(e, core.Metrics)]
    assert len(metrics) == 4
    assert all(np.isfinite(list(m.values.values())).all() for m in metrics)
    _, provenance = core.read_run_config(tmp_path / core.RUN_CONFIG_FILE)
    assert provenance["device"].startswith("cuda:0 (")
    (checkpoint,) = (tmp_path / "checkpoints").glob("*.pt")
    policy = core.load_policy(checkpoint)
    action, _ = policy.predict(np.zeros(3, dtype=np.float32))
    assert np.shape(action) == (1,)
