"""The disk watch: a floor of free space, and a warning timed by how fast space goes."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import pytest

from softarm_bag.disk import DiskWatch

MB = 1_000_000


class Disk:
    """A filesystem whose free space the test sets."""

    def __init__(self, free_mb: float) -> None:
        self.free = int(free_mb * MB)
        self.asked: list[Path] = []

    def __call__(self, path: Path) -> SimpleNamespace:
        self.asked.append(path)
        return SimpleNamespace(free=self.free)


def test_below_the_floor_is_full_and_says_where() -> None:
    disk = Disk(150)
    report = DiskWatch(Path("/data/bags"), 200 * MB, 1800, usage=disk).check(0.0)
    assert report.status == "full"
    assert report.line() == "150 MB free on the disk of /data/bags, below min_free_mb 200"


def test_the_time_left_comes_from_the_fall_over_the_window() -> None:
    disk = Disk(10_000)
    watch = DiskWatch(Path("."), 1_000 * MB, 1800, usage=disk)
    assert watch.check(0.0).seconds_left is None  # one reading: no rate yet
    for t in range(1, 61):
        disk.free -= 5 * MB  # 5 MB a second
        report = watch.check(float(t))
    # 9,700 MB free, 8,700 above the floor at 5 MB/s: 1,740 s, under the 1,800 s warning.
    assert report.seconds_left == pytest.approx(1740.0)
    assert report.status == "low"
    assert "down to min_free_mb 1000 in 29 min" in report.line()


def test_a_fall_that_stopped_a_window_ago_no_longer_warns() -> None:
    disk = Disk(2_000)
    watch = DiskWatch(Path("."), 1_000 * MB, 1800, window_s=60.0, usage=disk)
    for t in range(0, 30):
        disk.free -= 10 * MB
        report = watch.check(float(t))
    assert report.status == "low"
    for t in range(30, 100):
        report = watch.check(float(t))
    assert report.seconds_left is None and report.status == "ok"


def test_a_slow_fall_is_ok_and_a_rising_one_has_no_end() -> None:
    disk = Disk(50_000)
    watch = DiskWatch(Path("."), 200 * MB, 1800, usage=disk)
    watch.check(0.0)
    disk.free -= 10 * MB
    slow = watch.check(10.0)  # 1 MB/s: 13.8 hours left
    assert slow.status == "ok" and slow.seconds_left == pytest.approx(49_790.0)
    disk.free += 100 * MB
    assert watch.check(20.0).seconds_left is None


def test_no_warning_time_never_warns_but_the_floor_still_holds() -> None:
    disk = Disk(300)
    watch = DiskWatch(Path("."), 200 * MB, 0.0, usage=disk)
    watch.check(0.0)
    disk.free -= 90 * MB
    assert watch.check(10.0).status == "ok"
    disk.free -= 20 * MB
    assert watch.check(20.0).status == "full"


def test_a_directory_not_made_yet_is_judged_where_it_will_be(tmp_path: Path) -> None:
    disk = Disk(1_000)
    DiskWatch(tmp_path / "a" / "b", 0, 0.0, usage=disk).check(0.0)
    assert disk.asked == [tmp_path]
