"""The demo's "all four" rows pool every scored step, not the per-trajectory figures."""

from __future__ import annotations

import numpy as np

from softarm_bringup.demo import overall


def summary(mode: str, errors: list[float], missing: int = 0) -> dict:
    values = np.array(errors)
    return {
        "trajectory": "t",
        "mode": mode,
        "steps": len(errors) + missing,
        "missing": missing,
        "mean_mm": float(values.mean()),
        "std_mm": float(values.std()),
        "max_mm": float(values.max()),
    }


def test_all_four_is_the_pooled_mean_and_std_of_every_scored_step() -> None:
    runs = [[1.0, 2.0, 3.0], [10.0, 30.0], [5.0]]
    rows = overall(
        [summary("open", r, missing=i) for i, r in enumerate(runs)]
        + [summary("closed", r) for r in runs]
    )
    pooled = np.concatenate(runs)
    (open_row,) = [row for row in rows if row["mode"] == "open"]
    assert np.isclose(open_row["mean_mm"], pooled.mean())
    assert np.isclose(open_row["std_mm"], pooled.std())
    assert open_row["max_mm"] == 30.0 and open_row["steps"] == 6 + 3
    # The mean of the per-trajectory stds would be 3.6 mm here; the pooled one is 9.4.
    assert not np.isclose(open_row["std_mm"], np.mean([np.std(r) for r in runs]))
