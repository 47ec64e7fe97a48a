"""Draw the simulated actuator's hysteresis loops (like the paper's Figure 2) and print the table.

A nominal actuator of the default arm goes up a 0 to 250 kPa staircase in 25 kPa
steps and back down, each level held for the step interval; its length is read at
the end of each hold. Usage: ``python tools/plot_hysteresis.py [out.png]``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from softarm_sim import SimulatorConfig, staircase_response

INTERVALS_S = (0.3, 1.0, 3.0, 10.0)
QUASI_STATIC_S = 120.0
DEFAULT_OUT = Path(__file__).resolve().parents[1] / "docs" / "img" / "hysteresis.png"


def main(argv: list[str]) -> int:
    """Print the loop-width table and write the PNG; return the exit code."""
    out = Path(argv[1]) if len(argv) > 1 else DEFAULT_OUT
    config = SimulatorConfig.default()
    rest_mm = config.arm.segment_lengths_m[0] * 1000
    responses = [staircase_response(config, s) for s in (*INTERVALS_S, QUASI_STATIC_S)]
    print("| step interval | loop width (mm) | loop area (mm·kPa) | length at 250 kPa (mm) |")
    print("|---|---|---|---|")
    for r in responses:
        name = "quasi-static (120 s)" if r.interval_s == QUASI_STATIC_S else f"{r.interval_s:g} s"
        print(
            f"| {name} | {r.loop_width_m * 1000:.2f} | {r.loop_area_m_kpa * 1000:.0f} | "
            f"{rest_mm + r.loading_m[-1] * 1000:.1f} |"
        )
    figure, (gaps, loops) = plt.subplots(1, 2, figsize=(11, 4.5))
    for r in responses:
        label = "quasi-static" if r.interval_s == QUASI_STATIC_S else f"{r.interval_s:g} s steps"
        style = {"color": "black", "linestyle": "--"} if r.interval_s == QUASI_STATIC_S else {}
        (line,) = loops.plot(
            r.levels_kpa, rest_mm + r.loading_m * 1000, marker="o", ms=3, label=label, **style
        )
        loops.plot(
            r.levels_kpa,
            rest_mm + r.unloading_m * 1000,
            marker="s",
            ms=3,
            color=line.get_color(),
            linestyle=":",
        )
        gaps.plot(
            r.levels_kpa,
            (r.unloading_m - r.loading_m) * 1000,
            marker="o",
            ms=3,
            label=label,
            **style,
        )
    gaps.set(
        title="(a) length difference, unloading - loading",
        xlabel="pressure (kPa)",
        ylabel="length difference (mm)",
    )
    loops.set(
        title="(b) length-pressure loops (solid: loading, dotted: unloading)",
        xlabel="pressure (kPa)",
        ylabel="actuator length (mm)",
    )
    for axis in (gaps, loops):
        axis.grid(alpha=0.3)
        axis.legend(fontsize=8)
    figure.suptitle("Simulated McKibben actuator on a 0-250-0 kPa staircase, 25 kPa steps")
    figure.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(out, dpi=110)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv))
