"""Rate statistics over a sliding window (topic hz)."""

import pytest

from softarm_tools.rate import RateWindow


def test_rate_min_max_std_over_the_window() -> None:
    window = RateWindow(window=4)
    assert window.stats() is None
    for t in [0.0, 0.1, 0.2, 0.4, 0.5]:
        window.add(t)
    stats = window.stats()
    assert stats is not None
    assert stats.window == 4
    assert stats.rate_hz == pytest.approx(8.0)
    assert (stats.min_s, stats.max_s) == pytest.approx((0.1, 0.2))
    assert stats.std_s == pytest.approx(0.0433, abs=1e-4)
    window.add(0.6)  # the oldest interval (0 -> 0.1) leaves the window
    assert window.stats().rate_hz == pytest.approx(4 / 0.5)
    assert "average rate: 8.000" in window.stats().format()
    assert "window: 4" in window.stats().format()
