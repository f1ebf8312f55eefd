"""Calling the dashboard's pure ES modules (frontend_static/*.js) from pytest: node imports the module as the
browser does (``call_module.mjs``) and answers in JSON."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path
from typing import Any

import pytest

NODE = shutil.which("node") or "/usr/bin/node"
CALLER = Path(__file__).with_name("call_module.mjs")


def _decode(value: Any) -> Any:
    if isinstance(value, str) and value in ("NaN", "Infinity", "-Infinity"):
        return float(value.replace("Infinity", "inf"))
    if isinstance(value, list):
        return [_decode(v) for v in value]
    if isinstance(value, dict):
        return {k: _decode(v) for k, v in value.items()}
    return value


def run_node(script: Path, *args: str, payload: Any) -> Any:
    """``node script *args`` with ``payload`` as JSON on stdin; its stdout read as JSON (fails on an error)."""
    if not Path(NODE).exists():
        pytest.fail("node is needed to test the dashboard's JavaScript (apt-get install nodejs)")
    done = subprocess.run(
        [NODE, str(script), *args],
        input=json.dumps(payload),
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


def call_module(module: str, *calls: tuple[str, list[Any] | None]) -> list[Any]:
    """Results of ``<module>.<name>(*args)`` for each call, or the export ``<module>.<name>`` itself where args
    is None (NaN and infinities decoded; a function: "<function>")."""
    return _decode(run_node(CALLER, module, payload=[[name, args] for name, args in calls]))


def as_map(mapping: dict[str, Any]) -> dict[str, Any]:
    """A JavaScript Map of ``mapping``, as an argument of :func:`call_module`."""
    return {"$map": [[key, value] for key, value in mapping.items()]}
