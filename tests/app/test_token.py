"""The token gate, and refusing to listen beyond loopback without one.

SQLite only: the token gate sits in front of the store.
"""

import pytest

from app.cli import main
from app.config import Settings, is_loopback_host
from app.main import create_app

TOKEN = "s3cret-token"


@pytest.fixture
def guarded(make_settings, make_client, fake_runner):
    return make_client(make_settings(token=TOKEN), runner=fake_runner)


def test_health_needs_no_token(guarded):
    assert guarded.get("/api/health").json() == {"status": "ok"}


@pytest.mark.parametrize(
    ("method", "path"),
    [
        ("get", "/api/envs"),
        ("get", "/api/envs/CartPole-v1/samples"),
        ("get", "/api/helper-rewards/functions"),
        ("get", "/api/methods"),
        ("get", "/api/presets"),
        ("get", "/api/runs"),
        ("post", "/api/runs"),
        ("get", "/api/runs/1"),
        ("get", "/api/runs/1/metrics"),
        ("get", "/api/runs/1/metrics.csv"),
        ("get", "/api/runs/1/helper-weights"),
        ("post", "/api/runs/1/cancel"),
        ("patch", "/api/runs/1"),
        ("delete", "/api/runs/1"),
        ("post", "/api/helper-rewards/validate"),
        ("post", "/api/helper-rewards/evaluate"),
        ("get", "/api/events"),
        ("get", "/api/runs/1/events"),
    ],
)
def test_every_other_api_request_needs_the_token(guarded, method, path):
    response = guarded.request(method, path)
    assert response.status_code == 401, path
    assert response.headers["www-authenticate"] == "Bearer"
    wrong = guarded.request(method, path, headers={"Authorization": "Bearer wrong"})
    assert wrong.status_code == 401, path


def test_the_right_token_opens_the_api(guarded):
    headers = {"Authorization": f"Bearer {TOKEN}"}
    assert guarded.get("/api/runs", headers=headers).json() == {"data": [], "count": 0}
    body = {
        "env": "CartPole-v1",
        "method": "ppo",
        "total_steps": 64,
        "config": {"num_steps": 64, "num_minibatches": 2},
    }
    assert guarded.post("/api/runs", json=body, headers=headers).status_code == 201
    assert guarded.get("/api/runs/1", headers=headers).status_code == 200


def test_the_token_may_come_as_a_query_parameter_for_eventsource(guarded):
    assert guarded.get("/api/runs", params={"token": TOKEN}).status_code == 200
    assert guarded.get("/api/runs", params={"token": "wrong"}).status_code == 401


def test_without_a_token_the_api_is_open(client):
    assert client.get("/api/runs").status_code == 200


@pytest.mark.parametrize("host", ["127.0.0.1", "127.0.0.2", "::1", "[::1]", "localhost"])
def test_loopback_hosts_need_no_token(host):
    assert is_loopback_host(host)
    Settings(host=host, token=None).check_exposure()


@pytest.mark.parametrize("host", ["0.0.0.0", "::", "192.168.1.20", "example.org"])
def test_other_hosts_are_refused_without_a_token(host):
    assert not is_loopback_host(host)
    with pytest.raises(ValueError, match="REWARDLAB_TOKEN"):
        Settings(host=host, token=None).check_exposure()
    Settings(host=host, token=TOKEN).check_exposure()


def test_serve_refuses_a_public_host_without_a_token(monkeypatch, capsys):
    monkeypatch.delenv("REWARDLAB_TOKEN", raising=False)
    with pytest.raises(SystemExit) as exit_info:
        main(["serve", "--host", "0.0.0.0"])
    assert exit_info.value.code == 2
    assert "REWARDLAB_TOKEN" in capsys.readouterr().err
    monkeypatch.setenv("REWARDLAB_HOST", "0.0.0.0")
    with pytest.raises(SystemExit):
        main(["serve"])


def test_the_app_refuses_to_start_on_a_public_host_without_a_token(make_settings, fake_runner):
    from fastapi.testclient import TestClient

    app = create_app(make_settings(host="0.0.0.0"), runner=fake_runner)
    with pytest.raises(ValueError, match="refusing to listen"), TestClient(app):
        pass


def test_settings_come_from_environment_variables(monkeypatch, tmp_path):
    monkeypatch.setenv("REWARDLAB_PORT", "9123")
    monkeypatch.setenv("REWARDLAB_MAX_WORKERS", "3")
    monkeypatch.setenv("REWARDLAB_DB", str(tmp_path / "x.db"))
    monkeypatch.setenv("REWARDLAB_TOKEN", TOKEN)
    settings = Settings()
    assert (settings.port, settings.max_workers, settings.token) == (9123, 3, TOKEN)
    assert settings.database_url == f"sqlite:///{tmp_path / 'x.db'}"
    monkeypatch.setenv("REWARDLAB_DATABASE_URL", "postgresql+psycopg://u@h/db")
    assert Settings().database_url == "postgresql+psycopg://u@h/db"


def test_the_artifact_root_comes_from_its_variable_or_its_former_name(monkeypatch, tmp_path):
    monkeypatch.delenv("REWARDLAB_ARTIFACT_ROOT", raising=False)
    monkeypatch.setenv("REWARDLAB_RUNS_DIR", str(tmp_path / "old-name"))
    assert Settings().artifact_root == tmp_path / "old-name"
    monkeypatch.setenv("REWARDLAB_ARTIFACT_ROOT", str(tmp_path / "shared"))
    assert Settings().artifact_root == tmp_path / "shared"
    assert Settings(artifact_root=tmp_path / "given").artifact_root == tmp_path / "given"
    monkeypatch.setenv("REWARDLAB_DB", "postgresql+psycopg://u@h/db")  # --db takes a URL too
    monkeypatch.delenv("REWARDLAB_DATABASE_URL", raising=False)
    assert Settings().database_url == "postgresql+psycopg://u@h/db"
