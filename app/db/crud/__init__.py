"""Keyword-only reads and writes of the run store, shared by the API, the workers and the CLI, one module per
aggregate (import the module or its functions; this package re-exports nothing):

- :mod:`~app.db.crud.runs`: insert (:class:`~app.db.crud.runs.NewRun`), read, list, label, status
  transitions, delete; a run's checkpoints.
- :mod:`~app.db.crud.queue`: the queue and the workers: claiming, worker pids, heartbeats, cancel requests,
  resuming.
- :mod:`~app.db.crud.recording`: core's events as they arrive: metric points, episodes, checkpoints, the end.
- :mod:`~app.db.crud.metrics`: metric keys and series, helper weights.
- :mod:`~app.db.crud.events`: the event log that live streams replay.
- :mod:`~app.db.crud.rollouts`, :mod:`~app.db.crud.sweeps`.
- :mod:`~app.db.crud.driver`: the statements sent to the DBAPI driver directly, for the hot paths.

Every status change goes through :func:`~app.db.crud.runs.transition_run`, a conditional UPDATE; every write
that a live reader must see appends to the event log. The statements are plain SQLAlchemy Core/ORM and run
unchanged on SQLite and PostgreSQL.
"""
