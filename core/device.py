"""Where a run computes: ``auto``, ``cpu``, ``cuda`` or ``cuda:N`` (``TrainConfig.device``) as a torch device."""

from __future__ import annotations

import torch

from core.config import check_device_spec


def resolve_device(spec: str) -> torch.device:
    """The torch device for ``spec``: ``auto`` is the first CUDA GPU torch sees, else the CPU.

    A Ray task that reserved no GPU sees none (Ray empties its ``CUDA_VISIBLE_DEVICES``), so ``auto`` trains it
    on the CPU; one that reserved a GPU sees exactly that one.

    Raises:
        ValueError: a malformed spec, or a CUDA device this process cannot use (named, with why).
    """
    check_device_spec(spec)
    if spec == "cpu":
        return torch.device("cpu")
    available = torch.cuda.is_available()
    if spec == "auto":
        return torch.device("cuda", 0) if available else torch.device("cpu")
    if not available:
        build = "a CPU-only build" if torch.version.cuda is None else f"CUDA {torch.version.cuda}"
        raise ValueError(
            f"device {spec!r} asked for, but torch ({torch.__version__}, {build}) sees no CUDA GPU here; "
            "use device 'auto' or 'cpu'"
        )
    index = int(spec.partition(":")[2] or 0)
    count = torch.cuda.device_count()
    if index >= count:
        raise ValueError(f"device {spec!r} asked for, but this process sees {count} CUDA GPU(s)")
    return torch.device("cuda", index)


def describe_device(device: torch.device) -> str:
    """``cpu`` or ``cuda:0 (NVIDIA H100 80GB HBM3)``: what a run's provenance records."""
    if device.type != "cuda":
        return str(device)
    index = device.index or 0
    return f"cuda:{index} ({torch.cuda.get_device_name(index)})"
