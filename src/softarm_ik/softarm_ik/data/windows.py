"""From datasets to training windows (numpy only): checks, the train/validation split, windows.

A window is ``history`` past frames followed by ``rollout`` target frames, all valid and
from one contiguous block of one episode: a window never spans an episode boundary, an
invalid frame (mocap dropout) or the boundary between the training and the validation
part. The split is by whole episodes or by one contiguous block of time at the end,
never by shuffled frames (neighbouring 3-s frames are nearly identical, so shuffling
would put copies of validation frames in the training set).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from softarm_common.arm import check_same_arm
from softarm_ik.data.checks import check_values
from softarm_ik.data.dataset import DatasetError


@dataclass
class Frames:
    """The columns training uses, concatenated over datasets, one row per 3-s frame."""

    u_kpa: np.ndarray  #: (N, 6) commanded pressures (the control input u)
    p_m: np.ndarray  #: (N, 3) tip positions in softarm_base
    usable: np.ndarray  #: (N,) bool: valid and finite
    block: np.ndarray  #: (N,) int: contiguous block id (dataset, episode, split side)
    train: np.ndarray  #: (N,) bool: in the training part (else validation)
    #: (N,) bool: the first frame of an episode (what the arm went through before is unknown)
    episode_start: np.ndarray
    split: str  #: how the split was made, for the record


def check_dataset(dataset: Any, name: str, arm: Mapping[str, Any] | None) -> None:
    """Raise DatasetError naming ``name`` if the dataset cannot be trained on.

    ``arm`` is the record (``softarm_common.arm.arm_record``) of the arm training is
    for; None skips the check.
    """
    bad_u = ~np.isfinite(dataset.commanded_kpa).all(1)
    if bad_u.any():
        raise DatasetError(
            f"{name}: {bad_u.sum()} frames have NaN or infinite commanded_kpa "
            f"(first at row {np.flatnonzero(bad_u)[0]}); commands are always known, "
            "so the dataset is corrupt"
        )
    bad_p = np.asarray(dataset.valid, bool) & ~np.isfinite(dataset.tip_position_m).all(1)
    if bad_p.any():
        raise DatasetError(
            f"{name}: {bad_p.sum()} frames are marked valid but have a NaN or infinite "
            f"tip_position_m (first at row {np.flatnonzero(bad_p)[0]})"
        )
    check_values(dataset, name, arm)
    if arm is None:
        return
    recorded = getattr(dataset, "arm_config", None) or {}
    if not recorded.get("fingerprint"):
        raise DatasetError("dataset records no arm_config fingerprint: cannot tell its arm")
    check_same_arm(
        recorded,
        arm,
        f"{name} was recorded on arm {{expected}}, but training is for arm {{actual}}",
        "train each arm's model on its own data",
        error=DatasetError,
    )


def _split_blocks(episode: np.ndarray, val_fraction: float, split: str) -> tuple[np.ndarray, str]:
    """Training mask over frames, by the last whole episodes or the last block of time."""
    n = len(episode)
    episodes = list(dict.fromkeys(episode.tolist()))
    if split == "auto":
        split = "episode" if len(episodes) >= 3 else "time"
    if split == "episode":
        train = np.ones(n, bool)
        for ep in reversed(episodes[1:]):
            if (~train).mean() >= val_fraction:
                break
            train[episode == ep] = False
        return train, f"episode: validation = episodes {sorted(set(episode[~train].tolist()))}"
    if split == "time":
        cut = round(n * (1.0 - val_fraction))
        train = np.arange(n) < cut
        return train, f"time: validation = the last {n - cut} of {n} frames"
    raise DatasetError(f"split must be 'auto', 'episode' or 'time', not {split!r}")


def frames_from_datasets(
    datasets: Sequence[Any],
    names: Sequence[str],
    *,
    arm: Mapping[str, Any] | None,
    val_fraction: float,
    split: str = "auto",
) -> Frames:
    """Check each dataset, then concatenate and split each into train and validation."""
    if not datasets:
        raise DatasetError("no dataset given")
    parts = []
    descriptions = []
    starts = []
    for index, (dataset, name) in enumerate(zip(datasets, names, strict=True)):
        check_dataset(dataset, name, arm)
        episode = np.asarray(dataset.episode)
        train, description = _split_blocks(episode, val_fraction, split)
        descriptions.append(f"{name}: {description}")
        # A new block wherever the episode or the split side changes.
        change = np.r_[True, (episode[1:] != episode[:-1]) | (train[1:] != train[:-1])]
        parts.append((dataset, train, np.cumsum(change) + 1_000_000 * index))
        starts.append(np.r_[True, episode[1:] != episode[:-1]])
    u = np.concatenate([np.asarray(d.commanded_kpa, float) for d, _, _ in parts])
    p = np.concatenate([np.asarray(d.tip_position_m, float) for d, _, _ in parts])
    usable = np.concatenate([np.asarray(d.valid, bool) for d, _, _ in parts])
    usable &= np.isfinite(p).all(1)
    return Frames(
        u_kpa=u,
        p_m=np.where(usable[:, None], p, 0.0),
        usable=usable,
        block=np.concatenate([b for _, _, b in parts]),
        train=np.concatenate([t for _, t, _ in parts]),
        episode_start=np.concatenate(starts),
        split="; ".join(descriptions),
    )


def window_targets(frames: Frames, history: int, rollout: int, train: bool) -> np.ndarray:
    """Index of the first target frame of every window in the train (or validation) part.

    The window of target index ``t`` is frames ``t - history .. t + rollout - 1``.
    """
    length = history + rollout
    n = len(frames.usable)
    if n < length:
        return np.zeros(0, int)
    ok = frames.usable & (frames.train == train)
    # A window is good when all its frames are usable and in one block.
    run = np.lib.stride_tricks.sliding_window_view(ok, length).all(1)
    same = np.lib.stride_tricks.sliding_window_view(frames.block, length)
    run &= (same == same[:, :1]).all(1)
    return np.flatnonzero(run) + history


def gather(values: np.ndarray, targets: np.ndarray, history: int, rollout: int) -> np.ndarray:
    """Rows ``t - history .. t + rollout - 1`` of ``values`` for each t: (B, L, ...)."""
    return values[targets[:, None] + np.arange(-history, rollout)]


def z_statistics(
    u_z: np.ndarray,
    p_z: np.ndarray,
    targets: np.ndarray,
    *,
    history: int,
    max_pressure_kpa: float,
    norm: Any,
    margin: float = 0.1,
    play_radii_kpa: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """The z-space statistics the networks hold as buffers, from the training windows.

    ``du_mean``/``du_std``: one-step pressure differences; ``increment_std``: one-step
    position increments; ``p_low``/``p_high``: the box of training tip positions widened
    by ``margin`` of its size per side (F's Sigmoid range); ``u_low``/``u_high``: 0 and
    ``max_pressure_kpa`` in z-space (G's Sigmoid range); ``play_radii_z`` (with play
    radii): each radius in each channel's z units.
    """
    u_win = gather(u_z, targets, history, 1)
    p_win = gather(p_z, targets, history, 1)
    du = np.diff(u_win, axis=1).reshape(-1, 6)
    dp = np.diff(p_win, axis=1).reshape(-1, 3)
    p_all = p_win.reshape(-1, 3)
    low, high = p_all.min(0), p_all.max(0)
    size = np.maximum(high - low, 1e-6)
    play = {}
    if play_radii_kpa is not None and len(play_radii_kpa):
        radii = np.asarray(play_radii_kpa, dtype=float)
        play["play_radii_z"] = radii[None, :] / np.asarray(norm.u_std_kpa)[:, None]
    return {
        **play,
        "du_mean": du.mean(0),
        "du_std": np.maximum(du.std(0), 1e-6),
        "p_low": low - margin * size,
        "p_high": high + margin * size,
        "increment_std": np.maximum(dp.std(0), 1e-6),
        "u_low": norm.u_to_z(np.zeros(6)),
        "u_high": norm.u_to_z(np.full(6, max_pressure_kpa)),
    }
