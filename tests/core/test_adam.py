"""core.rl.adam.Adam against torch.optim.Adam: the same parameters bit for bit, and state_dicts that load
either way."""

from __future__ import annotations

import pytest
import torch

from core.rl.adam import Adam


def _model(seed: int) -> torch.nn.Module:
    torch.manual_seed(seed)
    return torch.nn.Sequential(torch.nn.Linear(5, 16), torch.nn.Tanh(), torch.nn.Linear(16, 3))


def _groups(model: torch.nn.Module) -> list[dict]:
    first, second = list(model[0].parameters()), list(model[2].parameters())
    return [
        {"params": first},
        {"params": second, "lr": 3e-3, "betas": (0.5, 0.99), "eps": 1e-5},
    ]


def _train(model, optimizer, steps: int, seed: int, *, skip_from: int = 0) -> None:
    generator = torch.Generator().manual_seed(seed)
    for step in range(steps):
        x = torch.randn(32, 5, generator=generator)
        target = torch.randn(32, 3, generator=generator)
        optimizer.zero_grad(set_to_none=True)
        loss = ((model(x) - target) ** 2).mean()
        loss.backward()
        if step >= skip_from and step % 4 == 3:
            model[0].bias.grad = None  # a parameter without a gradient this step is left alone
        optimizer.param_groups[0]["lr"] = 1e-2 * (1 - step / steps)  # an annealed rate, as PPO's
        optimizer.step()


@pytest.mark.parametrize("flat", [False, True])
@pytest.mark.parametrize("foreach", [True, False])
@pytest.mark.parametrize("skip_from", [0, 12])
def test_adam_gives_torchs_parameters_bit_for_bit(foreach, flat, skip_from):
    # skip_from: from which step a parameter goes without a gradient every 4th step (a flat group takes the
    # one-buffer step until then, the per-parameter step after).
    ours_model, torch_model = _model(0), _model(0)
    ours = Adam(_groups(ours_model), lr=1e-3, eps=1e-7, flat=flat)
    theirs = torch.optim.Adam(_groups(torch_model), lr=1e-3, eps=1e-7, foreach=foreach)
    _train(ours_model, ours, 25, seed=1, skip_from=skip_from)
    _train(torch_model, theirs, 25, seed=1, skip_from=skip_from)
    for mine, reference in zip(ours_model.parameters(), torch_model.parameters(), strict=True):
        assert torch.equal(mine, reference)
    # And it did move them: the check is not of two untouched models.
    assert not torch.equal(next(ours_model.parameters()), next(_model(0).parameters()))


@pytest.mark.parametrize("flat", [False, True])
def test_state_dicts_have_torchs_layout_and_load_either_way(flat):
    ours_model, torch_model = _model(0), _model(0)
    ours = Adam(_groups(ours_model), lr=1e-3, flat=flat)
    theirs = torch.optim.Adam(_groups(torch_model), lr=1e-3, foreach=True)
    _train(ours_model, ours, 6, seed=2)
    _train(torch_model, theirs, 6, seed=2)
    mine, reference = ours.state_dict(), theirs.state_dict()
    assert mine["param_groups"] == reference["param_groups"]
    assert mine["state"].keys() == reference["state"].keys()
    for number, state in reference["state"].items():
        assert state.keys() == mine["state"][number].keys()
        for key, value in state.items():
            assert (
                torch.equal(value, mine["state"][number][key])
                and value.dtype == mine["state"][number][key].dtype
            )

    # Swap: torch's Adam continues from our state and ours from torch's; both stay identical.
    swapped_torch = torch.optim.Adam(_groups(ours_model), lr=1e-3, foreach=True)
    swapped_torch.load_state_dict(mine)
    swapped_ours = Adam(_groups(torch_model), lr=1e-3, flat=flat)
    swapped_ours.load_state_dict(reference)
    _train(ours_model, swapped_torch, 5, seed=3)
    _train(torch_model, swapped_ours, 5, seed=3)
    for a, b in zip(ours_model.parameters(), torch_model.parameters(), strict=True):
        assert torch.equal(a, b)


def test_a_flat_adam_keeps_its_parameters_values_and_steps_them_through_one_buffer():
    model, reference = _model(0), _model(0)
    ours = Adam(model.parameters(), lr=1e-3, flat=True)
    for mine, theirs in zip(model.parameters(), reference.parameters(), strict=True):
        assert torch.equal(mine, theirs)
    buffers = {param.untyped_storage().data_ptr() for param in model.parameters()}
    assert len(buffers) == 1  # every parameter is a view of one buffer
    _train(model, ours, 3, seed=4, skip_from=10**6)
    assert len({param.untyped_storage().data_ptr() for param in model.parameters()}) == 1
    assert all(state["step"].item() == 3 for state in ours.state.values())


def test_a_state_with_options_this_adam_lacks_is_refused():
    model = _model(0)
    theirs = torch.optim.Adam(model.parameters(), weight_decay=0.1)
    with pytest.raises(ValueError, match="weight_decay"):
        Adam(model.parameters()).load_state_dict(theirs.state_dict())
    with pytest.raises(ValueError, match="parameter groups"):
        Adam(model.parameters()).load_state_dict(torch.optim.Adam(_groups(model)).state_dict())
    with pytest.raises(ValueError, match="weight_decay"):
        Adam([{"params": list(model.parameters()), "weight_decay": 0.1}])


def test_building_and_stepping_it_does_not_import_torch_dynamo():
    import subprocess
    import sys

    code = (
        "import sys, torch\n"
        "from core.rl.adam import Adam\n"
        "p = torch.nn.Parameter(torch.ones(3)); o = Adam([p]); p.grad = torch.ones(3); o.step()\n"
        "print('torch._dynamo' in sys.modules)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "False"
