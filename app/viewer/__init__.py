"""The 3D viewer: rollouts of a run's checkpoints drawn in viser, with each step's reward terms beside them.

``data`` stores a rollout (core's :class:`core.PolicyRollout`) as files; ``scene`` draws its bodies;
``session`` is one viser server playing one rollout; ``pool`` keeps one per opened rollout, so rollouts play
side by side. viser is imported nowhere else in the app.
"""
