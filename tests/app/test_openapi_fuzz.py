"""Schemathesis (`st run --checks all`) against a real service on a loopback socket, in both token modes.

The only exclusions are in schemathesis.toml beside this file, each with its reason. A failure prints the
fuzzer's own report: every failing case with a curl command that reproduces it.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from tests.service_fixtures import FakeRunner

CONFIG = Path(__file__).with_name("schemathesis.toml")
SCHEMATHESIS = Path(sys.executable).with_name("st")
TOKEN = "fuzz-token"


@pytest.mark.parametrize("token", [None, TOKEN], ids=["no-token", "token"])
def test_schemathesis_finds_no_failure(make_settings, make_live_server, tmp_path, token) -> None:
    settings = make_settings(token=token, viewer=False, artifact_root=str(tmp_path / "artifacts"))
    command = [str(SCHEMATHESIS), "--config-file", str(CONFIG), "run"]
    with make_live_server(settings, FakeRunner()) as server:
        command += [f"{server.url}/openapi.json", "--checks", "all", "--seed", "1"]
        command += ["--max-examples", "25", "--max-time", "25", "--request-timeout", "10"]
        if token is not None:
            command += ["--header", f"Authorization: Bearer {token}"]
        done = subprocess.run(
            command, capture_output=True, text=True, timeout=180, cwd=tmp_path, check=False
        )
    assert done.returncode == 0, done.stdout[-20000:] + done.stderr[-2000:]
    assert "passed" in done.stdout
