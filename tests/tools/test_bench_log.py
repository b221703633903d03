"""tools/bench_log.py runs and reports both modes (no assertions on speed)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[2] / "tools" / "bench_log.py"


def test_bench_log_reports_raw_only_and_decoded(capsys: pytest.CaptureFixture[str]) -> None:
    spec = importlib.util.spec_from_file_location("bench_log", BENCH)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["bench_log"] = module
    spec.loader.exec_module(module)
    assert module.main(["--seconds", "1", "--repeat", "1"]) == 0
    out = capsys.readouterr().out
    assert "253 packets" in out
    rows = [line.split() for line in out.splitlines() if line.startswith(("raw-only", "raw+"))]
    assert [r[0] for r in rows] == ["raw-only", "raw+decoded"]
    assert all(float(r[1]) > 0 and float(r[4]) > 0 for r in rows)
