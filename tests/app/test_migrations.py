"""Schema migrations (Alembic), on SQLite and on a real PostgreSQL server started by the fixture.

The old stores in tests/app/data were made by RewardLab before migrations existed (schema_info version 1):
the SQLite file by `rewardlab train --db`, the PostgreSQL one dumped with pg_dump after the same run. Each
holds run 1 (a finished implicit CartPole run with its metrics, episodes, events and tags) and run 2 (queued).
"""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path

import psycopg
import pytest
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from sqlalchemy import Engine, inspect, text
from sqlalchemy.engine import make_url

from app.db.engine import make_engine
from app.db.models import Base
from app.db.schema import SchemaError, alembic_config, head_revision, upgrade_schema
from tests.service_fixtures import FakeRunner, service_settings

DATA = Path(__file__).parent / "data"
STORES = ["sqlite", "postgresql"]


@pytest.fixture(params=STORES)
def make_store(request: pytest.FixtureRequest, tmp_path: Path) -> Callable[..., str]:
    """``make_store(old=False)``: the URL of an empty store, or of the pre-migration store, of each kind."""

    def make(*, old: bool = False) -> str:
        if request.param == "sqlite":
            path = tmp_path / "experiments.db"
            if old:
                shutil.copy(DATA / "experiments_v1.sqlite", path)
            return f"sqlite:///{path}"
        server = request.getfixturevalue("postgres_server")
        url = server.create_database()
        if old:
            parts = make_url(url)
            with psycopg.connect(
                host=parts.host,
                port=parts.port,
                user=parts.username,
                dbname=parts.database,
                autocommit=True,
            ) as connection:
                connection.execute((DATA / "experiments_v1.postgresql.sql").read_text())
        return url

    return make


def _schema_drift(engine: Engine) -> list[object]:
    """What autogenerate would change to make the store match the models (nothing, if they agree)."""
    with engine.connect() as connection:
        context = MigrationContext.configure(connection, opts={"compare_type": True})
        diffs = compare_metadata(context, Base.metadata)
    if engine.dialect.name == "sqlite":
        # SQLite does not report foreign-key names back, so a named FK always looks replaced by itself.
        removed = {
            str(d[1].column_keys) for d in diffs if isinstance(d, tuple) and d[0] == "remove_fk"
        }
        added = {str(d[1].column_keys) for d in diffs if isinstance(d, tuple) and d[0] == "add_fk"}
        same = removed & added
        diffs = [
            d
            for d in diffs
            if not (
                isinstance(d, tuple)
                and d[0] in ("remove_fk", "add_fk")
                and str(d[1].column_keys) in same
            )
        ]
    return diffs


def test_a_new_store_gets_every_migration_and_matches_the_models(make_store):
    engine = make_engine(make_store(), pool_size=2)
    assert upgrade_schema(engine) == head_revision()
    assert upgrade_schema(engine) == head_revision()  # idempotent
    assert _schema_drift(engine) == []
    assert "schema_info" not in inspect(engine).get_table_names()
    engine.dispose()


def test_a_store_from_before_migrations_upgrades_in_place_keeping_its_runs(make_store):
    url = make_store(old=True)
    engine = make_engine(url, pool_size=2)
    with engine.connect() as connection:
        before = {
            table: connection.execute(text(f"SELECT COUNT(*) FROM {table}")).scalar()
            for table in ("runs", "metric_points", "episode_points", "run_events", "run_tags")
        }
    assert before["runs"] == 2 and before["metric_points"] > 0

    assert upgrade_schema(engine) == head_revision()
    assert _schema_drift(engine) == []
    with engine.connect() as connection:
        after = {
            table: connection.execute(text(f"SELECT COUNT(*) FROM {table}")).scalar()
            for table in before
        }
        assert after == before
    engine.dispose()

    # The service starts on it and serves the old runs as they were; new runs and sweeps work beside them.
    from fastapi.testclient import TestClient

    from app.main import create_app

    settings = service_settings(Path(make_url(url).database or ".").parent, database_url=url)
    with TestClient(create_app(settings, runner=FakeRunner())) as client:
        runs = {r["id"]: r for r in client.get("/api/runs").json()["data"]}
        assert set(runs) == {1, 2}
        assert runs[1]["status"] == "finished" and runs[1]["env_steps"] == 512
        assert runs[1]["tags"] == ["legacy", "demo"]
        assert runs[1]["notes"] == "made before migrations"
        assert runs[1]["sweep_id"] is None
        assert runs[2]["status"] == "queued" and runs[2]["config"] == {"learning_rate": 0.001}
        series = client.get("/api/runs/1/metrics").json()["series"]
        assert len(series["episode/return"]["steps"]) == before["episode_points"]
        assert len(series["rollout/episode_return"]["steps"]) == 4  # 512 steps / 128 per iteration
        created = client.post(
            "/api/sweeps",
            json={
                "name": "after-upgrade",
                "env": "CartPole-v1",
                "method": "ppo",
                "total_steps": 256,
                "grid": {"seed": [1, 2]},
            },
        )
        assert created.status_code == 201, created.text
        assert created.json()["run_ids"] == [3, 4]  # ids continue after the old runs


def test_a_store_from_a_newer_version_is_refused_and_left_alone(make_store):
    engine = make_engine(make_store(), pool_size=2)
    upgrade_schema(engine)
    with engine.begin() as connection:
        connection.execute(text("UPDATE alembic_version SET version_num = '9999'"))
    with pytest.raises(SchemaError, match="newer version"):
        upgrade_schema(engine)
    with engine.connect() as connection:
        assert (
            connection.execute(text("SELECT version_num FROM alembic_version")).scalar() == "9999"
        )
    engine.dispose()


def test_a_database_of_something_else_is_refused(tmp_path):
    engine = make_engine(f"sqlite:///{tmp_path / 'other.db'}", pool_size=1)
    with engine.begin() as connection:
        connection.execute(text("CREATE TABLE invoices (id INTEGER PRIMARY KEY)"))
    with pytest.raises(SchemaError, match="invoices"):
        upgrade_schema(engine)
    engine.dispose()


def test_downgrade_to_the_pre_migration_schema_and_back_keeps_the_runs(make_store):
    from alembic import command

    engine = make_engine(make_store(old=True), pool_size=2)
    upgrade_schema(engine)
    with engine.begin() as connection:
        command.downgrade(alembic_config(connection), "0001")
    with engine.connect() as connection:
        assert "sweeps" not in inspect(connection).get_table_names()
        assert connection.execute(text("SELECT version FROM schema_info")).scalar() == 1
        assert connection.execute(text("SELECT COUNT(*) FROM runs")).scalar() == 2
    upgrade_schema(engine)
    assert _schema_drift(engine) == []
    engine.dispose()
