"""Holds: a periodic check that ran late is the process's own stall, counted."""

import pytest

from softarm_common.errors import ConfigError
from softarm_common.health import Holds


def test_a_late_check_is_a_hold_counted_with_its_length() -> None:
    holds = Holds(threshold_s=0.3)
    assert holds.check(10.0) is None  # the first call has nothing to compare with
    assert holds.check(10.05) is None
    assert holds.check(10.34) is None  # 0.29 s: not yet a hold
    assert holds.check(10.75) == pytest.approx(0.41)
    assert holds.check(10.80) is None
    assert holds.check(11.80) == pytest.approx(1.0)
    assert holds.count == 2
    assert holds.longest_s == pytest.approx(1.0)


@pytest.mark.parametrize("threshold_s", [0.0, -1.0, float("nan")])
def test_a_threshold_that_is_not_positive_is_refused(threshold_s: float) -> None:
    with pytest.raises(ConfigError, match="must be positive"):
        Holds(threshold_s)
