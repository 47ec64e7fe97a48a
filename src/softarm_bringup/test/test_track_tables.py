"""The tracking tables the demo and softarm_track print."""

from __future__ import annotations

from softarm_bringup.track import results_table, worst_steps_table

RUN = {
    "trajectory": "star",
    "mode": "closed",
    "steps": 40,
    "open_loop_steps": 3,
    "mean_mm": 6.62,
    "std_mm": 3.61,
    "max_mm": 18.74,
    "worst_step": 18,
    "first_mm": 1.26,
}


def test_a_closed_run_that_fell_back_says_so_in_its_row() -> None:
    header, rule, row = results_table([RUN]).splitlines()
    assert header.count("|") == rule.count("|") == row.count("|") == 7
    assert row == "| star | closed | 40 (3 open loop) | 6.6 | 3.6 | 18.7 |"
    opened = results_table([{**RUN, "mode": "open", "open_loop_steps": 40}])
    assert opened.splitlines()[2].startswith("| star | open | 40 |")


def test_the_worst_step_table_names_the_step_and_the_first() -> None:
    row = worst_steps_table([RUN]).splitlines()[2]
    assert row == "| star | closed | 19 of 40 | 18.7 | 1.3 |"  # counted from 1
