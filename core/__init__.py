"""RewardLab's core library: environments, PPO, helper rewards and bi-level reward learning. No web code.

The public API below is the whole door the app uses. Its names are imported on first use (PEP 562), so that
``import core`` is cheap and what needs no torch (the CLI's parser, the configs, the catalog) imports none;
importing the envs (``core.make_env``, ``core.describe_env``, ...) also registers RewardLab's own Gymnasium ids.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from core._lazy import lazy_exports

if TYPE_CHECKING:  # the same names, for type checkers and editors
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
    from core.envs.catalog import list_env_ids
    from core.envs.registry import (
        describe_env,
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
        EpisodesEnded,
        Event,
        Metrics,
        RunFinished,
        helper_metric_key,
        is_metric_key,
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
    from core.reproduce.experiments import EXPERIMENTS, Experiment, reproduction_configs
    from core.reproduce.report import ReportFiles, write_report
    from core.reproduce.runner import RunProgress, run_reproduction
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
    from core.training import train
    from core.weight_map import DEFAULT_GRID_SIZE as HELPER_WEIGHT_MAP_DEFAULT_SIZE
    from core.weight_map import MAX_GRID_SIZE as HELPER_WEIGHT_MAP_MAX_SIZE
    from core.weight_map import MIN_GRID_SIZE as HELPER_WEIGHT_MAP_MIN_SIZE
    from core.weight_map import (
        HelperWeightMap,
        HelperWeightMapError,
        default_variables,
        helper_weight_map,
    )

_PUBLIC: dict[str, tuple[str, str]] = {
    "DEVICE_PATTERN": ("core.config", "DEVICE_PATTERN"),
    "HelperSpec": ("core.config", "HelperSpec"),
    "Hyperparameter": ("core.config", "Hyperparameter"),
    "PPOConfig": ("core.config", "PPOConfig"),
    "TrainConfig": ("core.config", "TrainConfig"),
    "check_device_spec": ("core.config", "check_device_spec"),
    "config_to_dict": ("core.config", "config_to_dict"),
    "describe_hyperparameters": ("core.config", "describe_hyperparameters"),
    "ppo_iterations": ("core.config", "ppo_iterations"),
    "describe_device": ("core.device", "describe_device"),
    "resolve_device": ("core.device", "resolve_device"),
    "describe_env": ("core.envs.registry", "describe_env"),
    "list_env_ids": ("core.envs.catalog", "list_env_ids"),
    "make_env": ("core.envs.registry", "make_env"),
    "registered_env_ids": ("core.envs.registry", "registered_env_ids"),
    "suggest_env_ids": ("core.envs.registry", "suggest_env_ids"),
    "unknown_env_message": ("core.envs.registry", "unknown_env_message"),
    "EnvDescription": ("core.envs.variables", "EnvDescription"),
    "HELPER_NONFINITE_KEY": ("core.events", "HELPER_NONFINITE_KEY"),
    "METRIC_KEYS": ("core.events", "METRIC_KEYS"),
    "PER_HELPER_METRIC_KEYS": ("core.events", "PER_HELPER_METRIC_KEYS"),
    "CheckpointSaved": ("core.events", "CheckpointSaved"),
    "Episode": ("core.events", "Episode"),
    "EpisodesEnded": ("core.events", "EpisodesEnded"),
    "Event": ("core.events", "Event"),
    "Metrics": ("core.events", "Metrics"),
    "RunFinished": ("core.events", "RunFinished"),
    "helper_metric_key": ("core.events", "helper_metric_key"),
    "is_metric_key": ("core.events", "is_metric_key"),
    "HELPER_WEIGHT_MAP_DEFAULT_SIZE": ("core.weight_map", "DEFAULT_GRID_SIZE"),
    "HELPER_WEIGHT_MAP_MAX_SIZE": ("core.weight_map", "MAX_GRID_SIZE"),
    "HELPER_WEIGHT_MAP_MIN_SIZE": ("core.weight_map", "MIN_GRID_SIZE"),
    "HelperWeightMap": ("core.weight_map", "HelperWeightMap"),
    "HelperWeightMapError": ("core.weight_map", "HelperWeightMapError"),
    "default_variables": ("core.weight_map", "default_variables"),
    "helper_weight_map": ("core.weight_map", "helper_weight_map"),
    "METHODS": ("core.methods", "METHODS"),
    "MethodSpec": ("core.methods", "MethodSpec"),
    "config_from_dict": ("core.methods", "config_from_dict"),
    "get_method": ("core.methods", "get_method"),
    "make_train_config": ("core.methods", "make_train_config"),
    "RUN_CONFIG_FILE": ("core.provenance", "RUN_CONFIG_FILE"),
    "git_commit": ("core.provenance", "git_commit"),
    "package_versions": ("core.provenance", "package_versions"),
    "read_run_config": ("core.provenance", "read_run_config"),
    "run_provenance": ("core.provenance", "run_provenance"),
    "write_run_config": ("core.provenance", "write_run_config"),
    "EXPERIMENTS": ("core.reproduce.experiments", "EXPERIMENTS"),
    "Experiment": ("core.reproduce.experiments", "Experiment"),
    "ReportFiles": ("core.reproduce.report", "ReportFiles"),
    "RunProgress": ("core.reproduce.runner", "RunProgress"),
    "reproduction_configs": ("core.reproduce.experiments", "reproduction_configs"),
    "run_reproduction": ("core.reproduce.runner", "run_reproduction"),
    "write_report": ("core.reproduce.report", "write_report"),
    "HelperRewardError": ("core.rewards.errors", "HelperRewardError"),
    "HELPER_FUNCTIONS": ("core.rewards.expression", "HELPER_FUNCTIONS"),
    "HelperInputs": ("core.rewards.expression", "HelperInputs"),
    "HelperOutput": ("core.rewards.expression", "HelperOutput"),
    "HelperReward": ("core.rewards.expression", "HelperReward"),
    "compile_helper_reward": ("core.rewards.expression", "compile_helper_reward"),
    "HELPER_PRESETS": ("core.rewards.presets", "HELPER_PRESETS"),
    "HelperPreset": ("core.rewards.presets", "HelperPreset"),
    "sample_helper_inputs": ("core.rewards.validation", "sample_helper_inputs"),
    "validate_helper_reward": ("core.rewards.validation", "validate_helper_reward"),
    "Policy": ("core.rl.checkpoint", "Policy"),
    "checkpoint_resumable": ("core.rl.checkpoint", "checkpoint_resumable"),
    "load_policy": ("core.rl.checkpoint", "load_policy"),
    "HELPER_WARNING_FRACTION": ("core.rl.trainer", "HELPER_WARNING_FRACTION"),
    "Evaluation": ("core.rollouts", "Evaluation"),
    "PolicyRollout": ("core.rollouts", "PolicyRollout"),
    "SceneKind": ("core.rollouts", "SceneKind"),
    "ViewerSupport": ("core.rollouts", "ViewerSupport"),
    "evaluate_policy": ("core.rollouts", "evaluate_policy"),
    "rollout_policy": ("core.rollouts", "rollout_policy"),
    "viewer_support": ("core.rollouts", "viewer_support"),
    "HelperRewardWrapper": ("core.shaped_reward", "HelperRewardWrapper"),
    "LearnedReward": ("core.shaped_reward", "LearnedReward"),
    "ShapedRewardVectorWrapper": ("core.shaped_reward", "ShapedRewardVectorWrapper"),
    "ShapedRewardWrapper": ("core.shaped_reward", "ShapedRewardWrapper"),
    "export_bundle": ("core.shaped_reward", "export_bundle"),
    "load_shaped_reward": ("core.shaped_reward", "load_shaped_reward"),
    "VERDICT_FLIP_AT_MOST": ("core.shaping.verdict", "FLIP_AT_MOST"),
    "VERDICT_KEEP_AT_LEAST": ("core.shaping.verdict", "KEEP_AT_LEAST"),
    "VERDICT_WINDOW_FRACTION": ("core.shaping.verdict", "WINDOW_FRACTION"),
    "HelperVerdict": ("core.shaping.verdict", "HelperVerdict"),
    "SeedAgreement": ("core.shaping.verdict", "SeedAgreement"),
    "helper_verdict": ("core.shaping.verdict", "helper_verdict"),
    "seed_agreement": ("core.shaping.verdict", "seed_agreement"),
    "TensorBoardWriter": ("core.tensorboard", "TensorBoardWriter"),
    "train": ("core.training", "train"),
}
"""Public name -> (module, name in that module)."""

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
    "EpisodesEnded",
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


__getattr__, __dir__ = lazy_exports(__name__, globals(), _PUBLIC)
