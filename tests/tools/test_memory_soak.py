"""tools/memory_soak.py: the growth figure and a short real soak (two processes, lockstep)."""

from __future__ import annotations

from pathlib import Path

import pytest
from memory_soak import MemorySample, SoakResult, main


def test_the_growth_is_the_least_squares_slope_after_the_warm_up() -> None:
    samples = tuple(
        MemorySample(t, 1000 + (500 if t < 60 else 0) + int(2 * t)) for t in range(0, 600, 5)
    )  # 2 kB/s after the first minute, a start-up step before it
    result = SoakResult(0, samples, 10.0, "")
    assert result.growth_kb_per_min() == pytest.approx(120.0, abs=1.0)
    assert SoakResult(0, samples[:13], 1.0, "").growth_kb_per_min() is None  # too few


@pytest.mark.slow
def test_a_short_soak_prints_the_growth(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--minutes", "1.25", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "memory: offboard RSS" in out and "kB/min" in out
    assert (tmp_path / "soak_offboard.mcap").exists()
