"""Reproduce the paper's three experiments: definitions -> TrainConfigs, a resumable runner, a report writer.

    runs = reproduction_runs(EXPERIMENTS["cartpole-harmful"], seeds=5, steps=100_000)   # what to train
    for progress in run_reproduction(experiment, seeds=5, steps=100_000, out_dir=out):   # train, resumably
        ...
    files = write_report(experiment, seeds=5, steps=100_000, out_dir=out)               # CSV, PNGs, table

``reproduction_configs`` gives the same runs as ``(label, TrainConfig)`` pairs, for a caller that stores runs
itself (the service's run store). They live in ``core.reproduce.experiments``, ``.runner`` and ``.report``
(reached through ``core``); this package imports none of them, so reading the experiments needs no torch.
"""
