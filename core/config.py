"""Typed, frozen hyperparameters: one dataclass per method, composed into one TrainConfig.

Every field carries a docstring; the CLI (``rewardlab train --help``), the API (``GET /api/methods``) and the
dashboard read them through :func:`describe_hyperparameters`, so a hyperparameter is documented in one place.
"""

from __future__ import annotations

import ast
import dataclasses
import functools
import inspect
import re
import textwrap
import typing
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal, Protocol, get_args

ACTIVATIONS = ("tanh", "relu")

MethodId = Literal["ppo", "naive", "implicit", "dpba", "pbrs", "bipars", "lirpg"]
"""The training methods ``core.METHODS`` registers, one entry each (a test keeps the two in step)."""

METHOD_IDS: tuple[MethodId, ...] = get_args(MethodId)


class MethodConfig(Protocol):
    """A method's own frozen hyperparameter dataclass (``ImplicitShapingConfig``, ``DPBAConfig``, ...).

    Only its being a dataclass is relied on here; which class goes with which method is the registry's
    ``MethodSpec.config_cls``, checked when a run starts.
    """

    __dataclass_fields__: ClassVar[dict[str, dataclasses.Field[Any]]]


@dataclass(frozen=True, kw_only=True)
class PPOConfig:
    """Proximal Policy Optimization, clipped objective (Schulman et al., 2017).

    Defaults are Stable-Baselines3's and CleanRL's benchmarked MuJoCo values (``ppo_continuous_action.py``):
    2048 steps x 1 env, 10 epochs, 32 minibatches, 64x64 tanh, lr 3e-4 annealed, GAE(0.99, 0.95), clip 0.2.
    """

    learning_rate: float = 3e-4
    """Adam step size for the policy and value networks."""
    anneal_lr: bool = True
    """Decay the learning rate linearly to 0 over the run (CleanRL)."""
    num_envs: int = 1
    """Environments stepped in parallel."""
    vector_mode: Literal["sync", "async"] = "sync"
    """sync: step the envs one after another in this process; async: one subprocess per env (gymnasium's
    AsyncVectorEnv), worth it only for expensive envs."""
    num_steps: int = 2048
    """Steps per environment per rollout."""
    num_epochs: int = 10
    """Passes over each rollout batch."""
    num_minibatches: int = 32
    """Minibatches per epoch; must divide num_envs * num_steps."""
    gamma: float = 0.99
    """Task discount gamma of the primary return."""
    gae_lambda: float = 0.95
    """GAE lambda (1 = Monte-Carlo returns, 0 = TD(0))."""
    clip_coef: float = 0.2
    """Surrogate clipping epsilon."""
    clip_value_loss: bool = True
    """Clip the value update around the old values with clip_coef (CleanRL; SB3's clip_range_vf)."""
    ent_coef: float = 0.0
    """Entropy bonus coefficient."""
    vf_coef: float = 0.5
    """Value loss coefficient."""
    max_grad_norm: float = 0.5
    """Global gradient-norm clip."""
    normalize_advantages: bool = True
    """Standardise advantages per minibatch."""
    target_kl: float | None = None
    """Stop the update early when the approximate KL exceeds this; None disables."""
    normalize_observations: bool = True
    """Running mean/std observation normalisation, clipped to +-obs_clip (gymnasium NormalizeObservation)."""
    obs_clip: float = 10.0
    """Clip of the normalised observations."""
    normalize_rewards: bool = True
    """Divide training rewards by the running std of their discounted return (gymnasium NormalizeReward); the
    primary return is always reported unscaled."""
    reward_clip: float = 10.0
    """Clip of the scaled training rewards."""
    hidden_sizes: tuple[int, ...] = (64, 64)
    """Hidden layer widths of the policy and the value network (separate networks)."""
    activation: Literal["tanh", "relu"] = "tanh"
    """Hidden activation."""
    log_std_init: float = 0.0
    """Initial log standard deviation of the Gaussian policy (continuous actions)."""

    @property
    def batch_size(self) -> int:
        return self.num_envs * self.num_steps

    @property
    def minibatch_size(self) -> int:
        return self.batch_size // self.num_minibatches

    def __post_init__(self) -> None:
        _check_positive(
            self, "learning_rate", "num_envs", "num_steps", "num_epochs", "num_minibatches"
        )
        if self.batch_size % self.num_minibatches:
            raise ValueError(
                f"num_envs * num_steps = {self.batch_size} is not divisible by "
                f"num_minibatches = {self.num_minibatches}"
            )
        for name in ("gamma", "gae_lambda"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {value}")
        if not self.hidden_sizes or any(h < 1 for h in self.hidden_sizes):
            raise ValueError(f"hidden_sizes must be positive widths, got {self.hidden_sizes}")
        if self.vector_mode not in ("sync", "async"):
            raise ValueError(f"vector_mode must be 'sync' or 'async', got {self.vector_mode!r}")
        if self.activation not in ACTIVATIONS:
            raise ValueError(f"activation must be one of {ACTIVATIONS}, got {self.activation!r}")


DEVICE_PATTERN = re.compile(r"^(auto|cpu|cuda(:[0-9]{1,3})?)$")
"""The devices a run may ask for (``core.resolve_device`` turns one into a torch device)."""


def ppo_iterations(total_steps: int, batch_size: int) -> int:
    """PPO iterations (rollouts of ``batch_size`` steps) a run of ``total_steps`` takes: rounded up, at least 1."""
    return max(1, -(-total_steps // batch_size))


def check_device_spec(spec: str) -> None:
    """Raises ValueError unless ``spec`` is one of :data:`DEVICE_PATTERN`'s devices (the one message for it)."""
    if not DEVICE_PATTERN.match(spec):
        raise ValueError(f"device must be auto, cpu, cuda or cuda:N, got {spec!r}")


@dataclass(frozen=True, kw_only=True)
class HelperSpec:
    """One user helper reward r_h_i: a name and its expression."""

    name: str
    expression: str


@dataclass(frozen=True, kw_only=True)
class TrainConfig:
    """Everything one training run needs. Change it with ``dataclasses.replace``; never mutate."""

    env_id: str = "CartPole-v1"
    """Gymnasium env id."""
    method: MethodId = "ppo"
    """Training method id (see ``core.METHODS``)."""
    total_steps: int = 100_000
    """Environment steps to train for (summed over envs)."""
    seed: int = 1
    """Seed of the envs, the networks and the samplers."""
    delay: int = 0
    """Delayed rewards (paper Sec. 4.3): release the summed primary reward every `delay` steps; 0 or 1 = off."""
    helpers: tuple[HelperSpec, ...] = ()
    """Helper rewards r_h, evaluated on raw (unnormalised) transitions."""
    strict_helpers: bool = False
    """Fail the run at the first step where a helper is NaN or infinite, saying which and how often; by
    default such values become 0 and are counted (``shaping/helper_nonfinite/<name>``)."""
    ppo: PPOConfig = field(default_factory=PPOConfig)
    """The inner PPO learner's hyperparameters."""
    method_config: MethodConfig | None = None
    """The method's own hyperparameter dataclass (None for methods without any)."""
    run_dir: str | None = None
    """Folder for checkpoints; None saves none."""
    checkpoint_every_steps: int = 0
    """Save a checkpoint every this many env steps (0 = only at the end); needs run_dir."""
    device: str = "auto"
    """Torch device for the networks: ``auto`` (a CUDA GPU when torch sees one, else the CPU), ``cpu``,
    ``cuda`` or ``cuda:N``."""
    torch_threads: int = 1
    """torch.set_num_threads for the run; 1 is fastest for these small networks on few cores."""

    def __post_init__(self) -> None:
        _check_positive(self, "total_steps", "torch_threads")
        if self.method not in METHOD_IDS:
            raise ValueError(f"unknown method {self.method!r}; available: {', '.join(METHOD_IDS)}")
        if self.delay < 0:
            raise ValueError(f"delay must be >= 0, got {self.delay}")
        if self.checkpoint_every_steps < 0:
            raise ValueError(
                f"checkpoint_every_steps must be >= 0, got {self.checkpoint_every_steps}"
            )
        check_device_spec(self.device)
        names = [h.name for h in self.helpers]
        duplicates = sorted({n for n in names if names.count(n) > 1})
        if duplicates:
            raise ValueError(f"helper names must be unique, repeated: {', '.join(duplicates)}")


def config_to_dict(config: TrainConfig) -> dict[str, Any]:
    """Every field of ``config``, the method's dataclass included, as JSON-ready values (tuples as lists).

    ``core.config_from_dict`` reads it back; checkpoints, ``config.yaml`` and the run store hold this form.
    """
    data = dataclasses.asdict(config)
    if config.method_config is not None:
        data["method_config"] = dataclasses.asdict(config.method_config)
    ready: dict[str, Any] = json_ready(data)
    return ready


def json_ready(value: Any) -> Any:
    """``value`` with every tuple a list, in nested dicts and lists: the form JSON and YAML read back."""
    if isinstance(value, dict):
        return {k: json_ready(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_ready(v) for v in value]
    return value


def _check_positive(config: object, *names: str) -> None:
    for name in names:
        value = getattr(config, name)
        if value <= 0:
            raise ValueError(f"{type(config).__name__}.{name} must be > 0, got {value}")


@dataclass(frozen=True, kw_only=True)
class Hyperparameter:
    """One documented hyperparameter, as the CLI, the API and the UI list it."""

    name: str
    default: Any
    type: str
    doc: str
    group: str
    """The dataclass it belongs to (``ppo`` or a method id)."""
    choices: tuple[Any, ...] | None = None
    """The allowed values of a Literal-typed field; None otherwise."""


@functools.cache
def field_docs(cls: type) -> dict[str, str]:
    """The docstrings written under each dataclass field (the convention tyro also reads)."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        tree = ast.parse(textwrap.dedent(inspect.getsource(klass)))
        body = tree.body[0].body if tree.body and isinstance(tree.body[0], ast.ClassDef) else []
        for node, following in zip(body, [*body[1:], None], strict=True):
            if (
                isinstance(node, ast.AnnAssign)
                and isinstance(node.target, ast.Name)
                and isinstance(following, ast.Expr)
                and isinstance(following.value, ast.Constant)
                and isinstance(following.value.value, str)
            ):
                docs[node.target.id] = " ".join(following.value.value.split())
    return docs


def describe_hyperparameters(cls: type, *, group: str) -> list[Hyperparameter]:
    """The fields of a config dataclass with defaults, type names and docstrings."""
    return list(_described_hyperparameters(cls, group))


@functools.cache
def _described_hyperparameters(cls: type, group: str) -> tuple[Hyperparameter, ...]:
    # Cached: the registry, the CLI's parser and the API's catalog each ask, and resolving the postponed
    # annotations (get_type_hints compiles each one) is most of the CLI's start-up otherwise.
    docs = field_docs(cls)
    instance = cls()
    hints = typing.get_type_hints(cls)
    params = []
    for f in dataclasses.fields(cls):
        hint = hints[f.name]
        literal = typing.get_origin(hint) is Literal
        params.append(
            Hyperparameter(
                name=f.name,
                default=getattr(instance, f.name),
                type=_type_name(hint),
                doc=docs.get(f.name, ""),
                group=group,
                choices=typing.get_args(hint) if literal else None,
            )
        )
    return tuple(params)


def _type_name(hint: Any) -> str:
    """``float``, ``bool``, ``tuple[int, ...]``, ``float | None``, ``Literal['a', 'b']``: aliases expanded."""
    if isinstance(hint, type) and not typing.get_args(hint):
        return hint.__name__
    return str(hint).replace("typing.", "")
