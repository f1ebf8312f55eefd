"""index.html asks for a run page's first data before the dashboard's script runs (api.js takes the answers):
its metric keys are the run page's base charts' keys, as chartSpecs.js defines them."""

from __future__ import annotations

import json
import re

from app.main import find_frontend_dir
from tests.frontend.node_module import call_module


def early_keys() -> list[str]:
    index = (find_frontend_dir() / "index.html").read_text()
    listed = re.search(r"const keys = \[(.*?)\];", index, re.S)
    assert listed is not None, "index.html lists no keys to ask for early"
    return json.loads(f"[{listed.group(1).rstrip().rstrip(',')}]")


def test_the_early_metrics_request_asks_for_the_keys_of_every_runs_charts() -> None:
    (specs,) = call_module("chartSpecs.js", ("runChartSpecs", [[]]))
    keys = call_module("chartSpecs.js", *[("specKeys", [spec]) for spec in specs])
    assert early_keys() == [key for spec_keys in keys for key in spec_keys]
