"""What the local backend's fork server imports once (``warm_workers``): each worker forked from it starts with
these imported, instead of a fresh interpreter spending seconds on them before its run's first step.

Imports only: the fork server runs no torch computation, so no thread pool exists to be forked half-way.
"""

PRELOAD = (
    "torch",
    "gymnasium",
    "gymnasium.envs.mujoco",  # and the MuJoCo bindings
    "core.envs.registry",  # registers RewardLab's own env ids
    "app.worker.job",  # the worker's body: SQLAlchemy and the recorder
    # core imports its parts on first use (core/__init__.py): the training loop and each method's transform.
    "core.training",
    "core.shaping.learner",
    "core.baselines.bipars",
    "core.baselines.dpba",
    "core.baselines.lirpg",
    "core.baselines.pbrs",
)
