"""The span of the training commands: what the paper's campaign covers, and its checks."""

from __future__ import annotations

import numpy as np
import pytest

from softarm_common.errors import ConfigError
from softarm_ik.control.span import MIN_SPREAD_KPA, PressureSpan, min_spread_kpa
from softarm_ik.data.campaign import CollectionConfig, Schedule


def commands(mode: str, frames: int = 2000, noise_kpa: float = 3.0) -> np.ndarray:
    return Schedule(CollectionConfig(mode=mode, noise_kpa=noise_kpa), seed=3).frames(0, frames)


@pytest.mark.parametrize(
    ("mode", "dimensions"), [("duplicate", 2), ("mirrored", 2), ("independent", 4)]
)
def test_the_campaign_spans_its_fixed_sum_draws_and_not_its_noise(
    mode: str, dimensions: int
) -> None:
    """Each segment's sum is fixed (one direction less); duplicate and mirrored tie them."""
    assert PressureSpan.fit(commands(mode)).dimensions == dimensions


@pytest.mark.parametrize(("mode", "dimensions"), [("duplicate", 2), ("independent", 4)])
def test_a_noisier_campaign_needs_a_spread_above_its_noise(mode: str, dimensions: int) -> None:
    """12 kPa of noise spreads over every direction past the fixed floor: not the span."""
    noisy = commands(mode, noise_kpa=12.0)
    assert PressureSpan.fit(noisy, MIN_SPREAD_KPA).dimensions == 6
    assert PressureSpan.fit(noisy, min_spread_kpa(12.0)).dimensions == dimensions
    assert min_spread_kpa(12.0) == 36.0
    assert min_spread_kpa(None) == min_spread_kpa(1.0) == MIN_SPREAD_KPA


def test_projection_lands_on_the_duplicate_plane_and_keeps_what_is_on_it() -> None:
    span = PressureSpan.fit(commands("duplicate"))
    draw = Schedule(CollectionConfig(), seed=99).target(0)  # a noiseless command of the plane
    assert np.allclose(span.project(draw), draw, atol=1.0)  # kPa: the fit sees 3 kPa noise
    away = np.array([200.0, 10.0, 90.0, 0.0, 150.0, 40.0])
    moved = span.project(away)
    assert np.allclose(moved[:3], moved[3:], atol=1.0)  # both segments alike
    assert moved[:3].sum() == pytest.approx(250.0, abs=2.0)  # the campaign's fixed sum
    assert np.allclose(span.project(moved), moved)


def test_commands_that_spread_everywhere_span_the_whole_space() -> None:
    spread = np.random.default_rng(0).uniform(0, 250, (500, 6))
    span = PressureSpan.fit(spread)
    assert span.dimensions == 6
    assert np.allclose(span.project(spread[:5]), spread[:5])


def test_the_span_round_trips_and_a_bad_one_is_refused() -> None:
    span = PressureSpan.fit(commands("independent"))
    again = PressureSpan.from_dict(span.to_dict())
    assert np.allclose(again.basis, span.basis) and np.allclose(again.mean_kpa, span.mean_kpa)
    good = span.to_dict()
    for bad, reason in [
        ({"mean_kpa": good["mean_kpa"]}, "exactly"),
        ({**good, "mean_kpa": [1.0] * 5}, "mean_kpa"),
        ({**good, "mean_kpa": [float("nan")] * 6}, "mean_kpa"),
        ({**good, "basis": [[1.0, 1.0, 0, 0, 0, 0]]}, "orthonormal"),
        ({**good, "basis": [[1.0, 0, 0, 0, 0]]}, "orthonormal"),
        ({**good, "basis": "north"}, "numbers"),
    ]:
        with pytest.raises(ConfigError, match=reason):
            PressureSpan.from_dict(bad)
    with pytest.raises(ConfigError, match="at least"):
        PressureSpan.fit(commands("duplicate")[:10])
