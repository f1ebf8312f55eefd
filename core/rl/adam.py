"""Adam (Kingma & Ba, 2015) exactly as ``torch.optim.Adam`` computes it with ``foreach=True`` (no weight decay,
no AMSGrad), without ``torch.optim.Optimizer`` underneath.

Why not torch's own: building the first ``torch.optim`` optimiser imports ``torch._dynamo`` (about 2 s of a
training process's start on 2 cores, more than torch's own import of the modules training uses), and its step
wrappers (hooks, the dynamo guard, profiling labels) cost about 0.3 ms per step, a few per cent of a PPO
update. The arithmetic here is torch's, op for op, so parameters come out bit for bit the same
(``tests/core/test_adam.py`` checks it against both of torch's Adam paths), and :meth:`Adam.state_dict` has
torch's layout, so checkpoints written by either load into either.

``flat=True`` re-seats each group's trainable parameters as consecutive views of one buffer (their values
unchanged), and its state likewise. A step where every one of them has a gradient is then one op per Adam
term on that buffer rather than one per parameter (on CPU, torch's ``_foreach`` ops loop over the tensors
one by one): a PPO minibatch step's Adam goes from about 260 to 85 µs. The ops are torch's on the same
elements, so the parameters still come out bit for bit the same. A step where some lack a gradient takes the
per-parameter path, on the same views.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, cast

import torch

HYPERPARAMETERS = ("lr", "betas", "eps")
"""What a parameter group may set for itself."""

TORCH_GROUP_DEFAULTS: dict[str, Any] = {
    "weight_decay": 0,
    "amsgrad": False,
    "maximize": False,
    "foreach": True,
    "capturable": False,
    "differentiable": False,
    "fused": None,
    "decoupled_weight_decay": False,
}
"""The rest of a ``torch.optim.Adam`` group in its state_dict: the fixed choices this Adam makes."""


@dataclass
class _FlatGroup:
    """A group's trainable parameters and their Adam state, each one buffer (the tensors are views of it)."""

    params: list[torch.Tensor]
    values: torch.Tensor
    exp_avg: torch.Tensor
    exp_avg_sq: torch.Tensor
    steps: torch.Tensor
    """One step count per parameter; each parameter's ``state["step"]`` is a 0-d view of it."""
    steps_in_sync: bool = True
    """Whether every step count is the same, which the one-buffer step needs (false once a step left some
    parameter out; a loaded state sets it again)."""


def views_like(buffer: torch.Tensor, params: Sequence[torch.Tensor]) -> list[torch.Tensor]:
    """A view of ``buffer`` shaped like each of ``params``, one after the other."""
    views, offset = [], 0
    for param in params:
        views.append(buffer[offset : offset + param.numel()].view_as(param))
        offset += param.numel()
    return views


class Adam:
    """``Adam(params, lr=1e-3, betas=(0.9, 0.999), eps=1e-8)``: ``params`` are tensors or groups of them
    (``{"params": [...], "lr": ...}``), as for torch's; ``param_groups[i]["lr"]`` may be changed between steps.
    """

    def __init__(
        self,
        params: Iterable[torch.Tensor] | Iterable[Mapping[str, Any]],
        *,
        lr: float = 1e-3,
        betas: tuple[float, float] = (0.9, 0.999),
        eps: float = 1e-8,
        flat: bool = False,
    ) -> None:
        given = list(params)
        if not given:
            raise ValueError("Adam got an empty parameter list")
        groups: list[Mapping[str, Any]] = (
            [{"params": given}]
            if isinstance(given[0], torch.Tensor)
            else [cast(Mapping[str, Any], group) for group in given]
        )
        self.param_groups: list[dict[str, Any]] = []
        for group in groups:
            unknown = set(group) - {"params", *HYPERPARAMETERS}
            if unknown:
                raise ValueError(
                    f"Adam parameter groups take {HYPERPARAMETERS}, not {sorted(unknown)}"
                )
            self.param_groups.append(
                {"lr": lr, "betas": betas, "eps": eps, **group, "params": list(group["params"])}
            )
        self.state: dict[torch.Tensor, dict[str, torch.Tensor]] = {}
        self._flat: list[_FlatGroup | None] = [
            self._make_flat(group["params"]) if flat else None for group in self.param_groups
        ]

    def _make_flat(self, params: list[torch.Tensor]) -> _FlatGroup | None:
        trainable = [param for param in params if param.requires_grad]
        if not trainable:
            return None
        if len({(param.dtype, param.device) for param in trainable}) > 1:
            raise ValueError("flat=True needs a group's parameters to share one dtype and device")
        if len({id(param) for param in trainable}) < len(trainable) or any(
            id(param) in {id(seen) for seen in self.state} for param in trainable
        ):
            raise ValueError("flat=True needs each parameter in one group only")
        values = torch.cat([param.detach().reshape(-1) for param in trainable])
        with torch.no_grad():
            for param, view in zip(trainable, views_like(values, trainable), strict=True):
                param.data = view
        group = _FlatGroup(
            params=trainable,
            values=values,
            exp_avg=torch.zeros_like(values),
            exp_avg_sq=torch.zeros_like(values),
            steps=torch.zeros(len(trainable), dtype=torch.float32),
        )
        exp_avgs = views_like(group.exp_avg, trainable)
        exp_avg_sqs = views_like(group.exp_avg_sq, trainable)
        for i, param in enumerate(trainable):
            self.state[param] = {
                "step": group.steps[i],
                "exp_avg": exp_avgs[i],
                "exp_avg_sq": exp_avg_sqs[i],
            }
        return group

    def zero_grad(self, set_to_none: bool = True) -> None:
        for group in self.param_groups:
            for param in group["params"]:
                if set_to_none:
                    param.grad = None
                elif param.grad is not None:
                    param.grad.detach_()
                    param.grad.zero_()

    def _state(self, param: torch.Tensor) -> dict[str, torch.Tensor]:
        state = self.state.get(param)
        if state is None:
            state = self.state[param] = {
                "step": torch.tensor(0.0, dtype=torch.float32),
                "exp_avg": torch.zeros_like(param, memory_format=torch.preserve_format),
                "exp_avg_sq": torch.zeros_like(param, memory_format=torch.preserve_format),
            }
        return state

    @torch.no_grad()
    def step(self) -> None:
        """One Adam step on every parameter that has a gradient (torch's ``_multi_tensor_adam``, op for op)."""
        for group, flat in zip(self.param_groups, self._flat, strict=True):
            params = [p for p in group["params"] if p.grad is not None]
            if not params:
                continue
            if flat is not None:
                if (
                    flat.steps_in_sync
                    and len(params) == len(flat.params)
                    and all(p.grad is not None for p in flat.params)
                ):
                    self._flat_step(group, flat)
                    continue
                flat.steps_in_sync = False
            grads = [p.grad for p in params]
            states = [self._state(p) for p in params]
            steps = [s["step"] for s in states]
            exp_avgs = [s["exp_avg"] for s in states]
            exp_avg_sqs = [s["exp_avg_sq"] for s in states]
            lr, (beta1, beta2), eps = group["lr"], group["betas"], group["eps"]
            torch._foreach_add_(steps, torch.tensor(1.0), alpha=1.0)
            # m_t = beta1 m + (1 - beta1) g;  v_t = beta2 v + (1 - beta2) g^2
            torch._foreach_lerp_(exp_avgs, grads, 1 - beta1)
            torch._foreach_mul_(exp_avg_sqs, beta2)
            torch._foreach_addcmul_(exp_avg_sqs, grads, grads, 1 - beta2)
            # theta -= lr / (1 - beta1^t) * m_t / (sqrt(v_t) / sqrt(1 - beta2^t) + eps)
            step_sizes = [(lr / (1 - beta1 ** s.item())) * -1 for s in steps]
            bias_correction2_sqrt = [(1 - beta2 ** s.item()) ** 0.5 for s in steps]
            denominators = torch._foreach_sqrt(exp_avg_sqs)
            torch._foreach_div_(denominators, bias_correction2_sqrt)
            torch._foreach_add_(denominators, eps)
            torch._foreach_addcdiv_(params, exp_avgs, denominators, step_sizes)

    @staticmethod
    def _flat_step(group: dict[str, Any], flat: _FlatGroup) -> None:
        """:meth:`step`'s arithmetic on the group's buffers: each op once, over every parameter's elements."""
        grads = torch.cat([cast(torch.Tensor, p.grad).reshape(-1) for p in flat.params])
        lr, (beta1, beta2), eps = group["lr"], group["betas"], group["eps"]
        flat.steps.add_(1.0)
        step = flat.steps[0].item()
        flat.exp_avg.lerp_(grads, 1 - beta1)
        flat.exp_avg_sq.mul_(beta2)
        flat.exp_avg_sq.addcmul_(grads, grads, value=1 - beta2)
        denominator = flat.exp_avg_sq.sqrt()
        denominator.div_((1 - beta2**step) ** 0.5)
        denominator.add_(eps)
        flat.values.addcdiv_(flat.exp_avg, denominator, value=(lr / (1 - beta1**step)) * -1)

    def state_dict(self) -> dict[str, Any]:
        """torch.optim.Adam's layout: parameters numbered across groups, state by number (the state's own
        tensors, as torch's: saving a checkpoint serialises them, so copying them first would be work twice)."""
        numbers: dict[torch.Tensor, int] = {}
        groups = []
        for group in self.param_groups:
            first = len(numbers)
            for param in group["params"]:
                numbers.setdefault(param, len(numbers))
            saved = {key: group[key] for key in HYPERPARAMETERS}
            groups.append(
                {
                    **saved,
                    **TORCH_GROUP_DEFAULTS,
                    "params": list(range(first, first + len(group["params"]))),
                }
            )
        state = {numbers[param]: dict(s) for param, s in self.state.items()}
        return {"state": state, "param_groups": groups}

    def load_state_dict(self, state_dict: Mapping[str, Any]) -> None:
        """Load a state_dict of this Adam or of ``torch.optim.Adam`` (same groups, same parameter shapes).

        Raises:
            ValueError: a different number of groups or of parameters in a group, or an option this Adam
                does not implement (weight decay, AMSGrad, maximize).
        """
        saved_groups = state_dict["param_groups"]
        if len(saved_groups) != len(self.param_groups):
            raise ValueError(
                f"the state has {len(saved_groups)} parameter groups, this optimiser {len(self.param_groups)}"
            )
        by_number: dict[int, torch.Tensor] = {}
        for group, saved in zip(self.param_groups, saved_groups, strict=True):
            if len(saved["params"]) != len(group["params"]):
                raise ValueError("a parameter group's size differs from the state's")
            for option in ("weight_decay", "amsgrad", "maximize"):
                if saved.get(option):
                    raise ValueError(f"the state uses Adam's {option}, which this Adam does not")
            for key in HYPERPARAMETERS:
                group[key] = tuple(saved[key]) if key == "betas" else saved[key]
            by_number.update(zip(saved["params"], group["params"], strict=True))
        saved_states = {
            by_number[int(number)]: saved for number, saved in state_dict["state"].items()
        }
        for flat in self._flat:
            if flat is None:
                continue
            # A flat group keeps its buffers: the saved state is copied into their views (zeros where
            # torch's state has no entry yet, which is what a first step starts from).
            for param in flat.params:
                saved_state = saved_states.pop(param, None)
                for key, view in self.state[param].items():
                    view.copy_(saved_state[key] if saved_state is not None else torch.zeros(()))
            flat.steps_in_sync = bool((flat.steps == flat.steps[0]).all())
        for param in [p for p in self.state if p not in self._flat_params()]:
            del self.state[param]
        for param, saved_state in saved_states.items():
            self.state[param] = {
                "step": saved_state["step"].detach().to(torch.float32).cpu().clone(),
                "exp_avg": saved_state["exp_avg"].to(param).clone(),
                "exp_avg_sq": saved_state["exp_avg_sq"].to(param).clone(),
            }

    def _flat_params(self) -> set[torch.Tensor]:
        return {param for flat in self._flat if flat is not None for param in flat.params}
