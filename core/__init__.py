"""RewardLab's core library: environments, PPO, helper rewards and bi-level reward learning. No web code.

The public API below is the whole door the app uses.
"""

from core.config import (
    DEVICE_PATTERN,
    HelperSpec,
    Hyperparameter,
    PPOConfig,
    TrainConfig,
    check_device_spec,
    config_to_dict,
    describe_hyperparameters,
    ppo_iterations,
)
from core.device import describe_device, resolve_device
from core.envs.registry import (
    describe_env,
    list_env_ids,
    make_env,
    registered_env_ids,
    suggest_env_ids,
    unknown_env_message,
)
from core.envs.variables import EnvDescription
from core.events import (
    HELPER_NONFINITE_KEY,
    METRIC_KEYS,
    PER_HELPER_METRIC_KEYS,
    CheckpointSaved,
    Episode,
    Event,
    Metrics,
    RunFinished,
    helper_metric_key,
    is_metric_key,
)
from core.helper_weight_map import (
    DEFAULT_GRID_SIZE as HELPER_WEIGHT_MAP_DEFAULT_SIZE,
)
from core.helper_weight_map import (
    MAX_GRID_SIZE as HELPER_WEIGHT_MAP_MAX_SIZE,
)
from core.helper_weight_map import (
    MIN_GRID_SIZE as HELPER_WEIGHT_MAP_MIN_SIZE,
)
from core.helper_weight_map import (
    HelperWeightMap,
    HelperWeightMapError,
    default_variables,
    helper_weight_map,
)
from core.methods import METHODS, MethodSpec, config_from_dict, get_method, make_train_config
from core.provenance import (
    RUN_CONFIG_FILE,
    git_commit,
    package_versions,
    read_run_config,
    run_provenance,
    write_run_config,
)
from core.reproduce import (
    EXPERIMENTS,
    Experiment,
    ReportFiles,
    RunProgress,
    reproduction_configs,
    run_reproduction,
    write_report,
)
from core.rewards.errors import HelperRewardError
from core.rewards.expression import (
    HELPER_FUNCTIONS,
    HelperInputs,
    HelperOutput,
    HelperReward,
    compile_helper_reward,
)
from core.rewards.presets import HELPER_PRESETS, HelperPreset
from core.rewards.validation import sample_helper_inputs, validate_helper_reward
from core.rl.checkpoint import Policy, checkpoint_resumable, load_policy
from core.rl.trainer import HELPER_WARNING_FRACTION
from core.rollouts import (
    Evaluation,
    PolicyRollout,
    SceneKind,
    ViewerSupport,
    evaluate_policy,
    rollout_policy,
    viewer_support,
)
from core.shaped_reward import (
    HelperRewardWrapper,
    LearnedReward,
    ShapedRewardVectorWrapper,
    ShapedRewardWrapper,
    export_bundle,
    load_shaped_reward,
)
from core.shaping.verdict import FLIP_AT_MOST as VERDICT_FLIP_AT_MOST
from core.shaping.verdict import KEEP_AT_LEAST as VERDICT_KEEP_AT_LEAST
from core.shaping.verdict import WINDOW_FRACTION as VERDICT_WINDOW_FRACTION
from core.shaping.verdict import HelperVerdict, SeedAgreement, helper_verdict, seed_agreement
from core.tensorboard import TensorBoardWriter
from core.train import train

__all__ = [
    "DEVICE_PATTERN",
    "EXPERIMENTS",
    "HELPER_FUNCTIONS",
    "HELPER_NONFINITE_KEY",
    "HELPER_PRESETS",
    "HELPER_WARNING_FRACTION",
    "HELPER_WEIGHT_MAP_DEFAULT_SIZE",
    "HELPER_WEIGHT_MAP_MAX_SIZE",
    "HELPER_WEIGHT_MAP_MIN_SIZE",
    "METHODS",
    "METRIC_KEYS",
    "PER_HELPER_METRIC_KEYS",
    "RUN_CONFIG_FILE",
    "VERDICT_FLIP_AT_MOST",
    "VERDICT_KEEP_AT_LEAST",
    "VERDICT_WINDOW_FRACTION",
    "CheckpointSaved",
    "EnvDescription",
    "Episode",
    "Evaluation",
    "Event",
    "Experiment",
    "HelperInputs",
    "HelperOutput",
    "HelperPreset",
    "HelperReward",
    "HelperRewardError",
    "HelperRewardWrapper",
    "HelperSpec",
    "HelperVerdict",
    "HelperWeightMap",
    "HelperWeightMapError",
    "Hyperparameter",
    "LearnedReward",
    "MethodSpec",
    "Metrics",
    "PPOConfig",
    "Policy",
    "PolicyRollout",
    "ReportFiles",
    "RunFinished",
    "RunProgress",
    "SceneKind",
    "SeedAgreement",
    "ShapedRewardVectorWrapper",
    "ShapedRewardWrapper",
    "TensorBoardWriter",
    "TrainConfig",
    "ViewerSupport",
    "check_device_spec",
    "checkpoint_resumable",
    "compile_helper_reward",
    "config_from_dict",
    "config_to_dict",
    "default_variables",
    "describe_device",
    "describe_env",
    "describe_hyperparameters",
    "evaluate_policy",
    "export_bundle",
    "get_method",
    "git_commit",
    "helper_metric_key",
    "helper_verdict",
    "helper_weight_map",
    "is_metric_key",
    "list_env_ids",
    "load_policy",
    "load_shaped_reward",
    "make_env",
    "make_train_config",
    "package_versions",
    "ppo_iterations",
    "read_run_config",
    "registered_env_ids",
    "reproduction_configs",
    "resolve_device",
    "rollout_policy",
    "run_provenance",
    "run_reproduction",
    "sample_helper_inputs",
    "seed_agreement",
    "suggest_env_ids",
    "train",
    "unknown_env_message",
    "validate_helper_reward",
    "viewer_support",
    "write_report",
    "write_run_config",
]
