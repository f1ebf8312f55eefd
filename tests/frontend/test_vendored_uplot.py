"""The vendored uPlot makes no Intl object at import (frontend_static/vendor/uplot/VERSION says why), and still
formats numbers and reads the local time zone once asked."""

from __future__ import annotations

from pathlib import Path

from tests.frontend.node_module import run_node


def test_uplot_makes_its_intl_objects_on_first_use_not_at_import() -> None:
    result = run_node(Path(__file__).with_name("uplot_intl.mjs"), payload=None)
    assert result["atImport"] == {"NumberFormat": 0, "DateTimeFormat": 0}
    # Node has no navigator.language in uPlot's eyes (no DOM), so its formatter is en-US's.
    assert result["formatted"] == "1,234,567.5"
    assert result["sameDate"] is True  # tzDate in the local zone is the date itself
    # Each made once, on the first call, and reused by the second.
    assert result["afterUse"] == {"NumberFormat": 1, "DateTimeFormat": 1}
