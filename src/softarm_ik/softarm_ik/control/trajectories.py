"""The paper's planar trajectories, and mapping a planar path into the arm's workspace.

The paper maps "a predefined planar trajectory into the workspace of the soft robotic
arm". The tip positions a campaign reached are not spread through a volume but over a
curved sheet (three fixed-sum pressures per segment leave two bending freedoms), so a
path drawn in a flat plane would ask for points the arm cannot reach. ``Workspace``
therefore fits that sheet: a principal-axes frame of the training tip positions
(``u``, ``v`` across the sheet, ``w`` its normal) and a quadratic height
``w = h(u, v)``. A planar path is scaled into the covered part of the (u, v) extent,
keeping its aspect ratio, and lifted onto the sheet.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from softarm_common.errors import ConfigError

#: The paper's four trajectories (Figure 4), in its order.
TRAJECTORY_NAMES: tuple[str, ...] = ("circle", "u_shape", "figure8", "star")

#: Label of the steps that bring the arm from rest to a path's start (not scored).
LEAD_IN = "lead_in"
#: How many such steps a run makes before the path, by default. From rest the first
#: command is open loop and the closed loop needs a few more to settle on the start
#: (the actuators creep for seconds after each command). Offline, the demo's model on
#: arm seeds 1 to 3, closed loop: the first scored step's error was 5.7 mm on average
#: (up to 9.7) with 4 steps, 2.1 (up to 3.0) with 8; with 2, often a run's worst.
LEAD_IN_STEPS = 8

#: Fewer tip positions than this cannot define a workspace.
MIN_WORKSPACE_POINTS = 20


def planar_path(name: str, n_steps: int = 40) -> np.ndarray:
    """Return ``n_steps`` points of a named planar path, shape (n_steps, 2), in [-1, 1].

    Closed paths (circle, figure8, star) do not repeat their first point at the end;
    the U shape is open. Points are evenly spaced along the path's length, so one
    command every 3 s moves the target at a steady speed.
    """
    if n_steps < 4:
        raise ConfigError(f"a trajectory needs at least 4 steps, got {n_steps}")
    t = np.linspace(0.0, 2.0 * np.pi, 721)
    if name == "circle":
        curve, closed = np.column_stack([np.cos(t), np.sin(t)]), True
    elif name == "figure8":
        # Lemniscate of Gerono: one lobe each side of the centre.
        curve, closed = np.column_stack([np.sin(t), np.sin(t) * np.cos(t) * 2.0]), True
    elif name == "star":
        angles = np.pi / 2 + np.arange(10) * np.pi / 5
        radii = np.where(np.arange(10) % 2 == 0, 1.0, 0.382)
        vertices = np.column_stack([radii * np.cos(angles), radii * np.sin(angles)])
        curve, closed = np.vstack([vertices, vertices[:1]]), True
    elif name == "u_shape":
        bottom = np.linspace(np.pi, 2 * np.pi, 181)
        left = np.column_stack([np.full(50, -1.0), np.linspace(1.0, 0.0, 50)])
        arc = np.column_stack([np.cos(bottom), np.sin(bottom)])
        right = np.column_stack([np.full(50, 1.0), np.linspace(0.0, 1.0, 50)])
        curve, closed = np.vstack([left, arc, right]), False
    else:
        raise ConfigError(
            f"unknown trajectory {name!r}; known: {', '.join(TRAJECTORY_NAMES)}, "
            "or give a path file"
        )
    return _normalized(_resample(curve, n_steps, closed))


def load_planar_path(path: str | Path, n_steps: int | None = None) -> np.ndarray:
    """Read a planar path from a text file of ``x y`` (or ``x,y``) rows, any unit.

    The path is centred and scaled into [-1, 1] keeping its aspect ratio; with
    ``n_steps`` it is resampled evenly along its length (as an open path).
    """
    file = Path(path)
    if not file.is_file():
        raise ConfigError(f"path file {file} does not exist")
    rows: list[tuple[float, float]] = []
    for number, line in enumerate(file.read_text().splitlines(), start=1):
        text = line.split("#", 1)[0].replace(",", " ").split()
        if not text:
            continue
        try:
            x, y = (float(v) for v in text)
        except ValueError:
            raise ConfigError(
                f"{file}:{number}: expected two numbers 'x y', got {line.strip()!r}"
            ) from None
        if not (np.isfinite(x) and np.isfinite(y)):
            raise ConfigError(f"{file}:{number}: non-finite coordinate {line.strip()!r}")
        rows.append((x, y))
    if len(rows) < 2:
        raise ConfigError(f"{file}: a path needs at least 2 points, found {len(rows)}")
    points = np.asarray(rows)
    if n_steps is not None:
        points = _resample(points, n_steps, closed=False)
    return _normalized(points)


@dataclass(frozen=True)
class Workspace:
    """The sheet of tip positions a campaign covered, in ``softarm_base`` metres.

    ``axes`` rows are the unit vectors u, v (across the sheet, largest spread first)
    and w (its normal); ``half_extent_m`` the covered half-widths along u and v;
    ``height`` the coefficients of w = h(u, v) = c0 + c1 u + c2 v + c3 u^2 + c4 uv +
    c5 v^2 (local coordinates about ``center_m``); ``height_band_m`` the spread of the
    data about that surface, which ``project`` tolerates.
    """

    center_m: np.ndarray
    axes: np.ndarray
    half_extent_m: np.ndarray
    height: np.ndarray
    height_band_m: float

    @classmethod
    def from_positions(cls, positions_m: np.ndarray, coverage: float = 0.96) -> Workspace:
        """Fit the workspace to tip positions; ``coverage`` is the central fraction kept."""
        points = np.asarray(positions_m, dtype=float)
        points = points[np.isfinite(points).all(axis=1)] if points.ndim == 2 else points
        if points.ndim != 2 or points.shape[1] != 3 or len(points) < MIN_WORKSPACE_POINTS:
            raise ConfigError(
                f"a workspace needs at least {MIN_WORKSPACE_POINTS} finite 3-D tip "
                f"positions, got {points.shape}"
            )
        if not 0.5 <= coverage <= 1.0:
            raise ConfigError(f"coverage must be in [0.5, 1], got {coverage}")
        center = np.median(points, axis=0)
        _, _, vt = np.linalg.svd(points - center, full_matrices=False)
        axes = vt.copy()
        axes[2] = np.cross(axes[0], axes[1])  # right-handed
        local = (points - center) @ axes.T
        tail = (1.0 - coverage) / 2.0 * 100.0
        low, high = np.percentile(local[:, :2], [tail, 100.0 - tail], axis=0)
        # Re-centre across the sheet on the covered box, not the median.
        shift = (low + high) / 2.0
        center = center + shift @ axes[:2]
        local[:, :2] -= shift
        half = (high - low) / 2.0
        if np.any(half <= 1e-6):
            raise ConfigError("the tip positions do not span two directions: no planar workspace")
        height, *_ = np.linalg.lstsq(_height_terms(local[:, 0], local[:, 1]), local[:, 2])
        residual = local[:, 2] - _height_terms(local[:, 0], local[:, 1]) @ height
        return cls(center, axes, half, height, float(np.percentile(np.abs(residual), 95)))

    def map_path(self, path_2d: np.ndarray, fill: float = 0.6) -> np.ndarray:
        """Map planar points in [-1, 1] onto the sheet; ``fill`` is the share of the extent used.

        One scale for both directions keeps the path's shape (a circle stays a circle).
        """
        if not 0.0 < fill <= 1.0:
            raise ConfigError(f"fill must be in (0, 1], got {fill}")
        path = np.asarray(path_2d, dtype=float)
        scale = fill * float(self.half_extent_m.min())
        return self._lift(path[:, 0] * scale, path[:, 1] * scale)

    def project(self, point_m: np.ndarray) -> tuple[np.ndarray, bool]:
        """Return the nearest workspace point to ``point_m`` and whether it was inside.

        Across the sheet the covered region is the ellipse of ``half_extent_m``; along
        the normal a point may lie within ``height_band_m`` of the fitted surface.
        """
        local = (np.asarray(point_m, dtype=float) - self.center_m) @ self.axes.T
        radius = float(np.hypot(*(local[:2] / self.half_extent_m)))
        inside = radius <= 1.0
        uv = local[:2] / radius if radius > 1.0 else local[:2]
        surface = float((_height_terms(uv[:1], uv[1:]) @ self.height)[0])
        offset = local[2] - surface
        if abs(offset) > self.height_band_m:
            inside = False
            offset = float(np.clip(offset, -self.height_band_m, self.height_band_m))
        return self.center_m + np.array([uv[0], uv[1], surface + offset]) @ self.axes, inside

    def to_dict(self) -> dict[str, list[float] | float]:
        """A JSON-ready description (stored in model files and reports)."""
        return {
            "center_m": self.center_m.tolist(),
            "axes": self.axes.tolist(),
            "half_extent_m": self.half_extent_m.tolist(),
            "height": self.height.tolist(),
            "height_band_m": self.height_band_m,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, object]) -> Workspace:
        """Rebuild a workspace from ``to_dict`` output."""
        try:
            return cls(
                np.asarray(data["center_m"], dtype=float).reshape(3),
                np.asarray(data["axes"], dtype=float).reshape(3, 3),
                np.asarray(data["half_extent_m"], dtype=float).reshape(2),
                np.asarray(data["height"], dtype=float).reshape(6),
                float(data["height_band_m"]),  # type: ignore[arg-type]
            )
        except (KeyError, ValueError, TypeError) as error:
            raise ConfigError(f"not a workspace description: {error}") from None

    def _lift(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        w = _height_terms(u, v) @ self.height
        return self.center_m + np.column_stack([u, v, w]) @ self.axes


def trajectory_targets(
    name_or_file: str, workspace: Workspace, n_steps: int = 40, fill: float = 0.6
) -> tuple[np.ndarray, np.ndarray]:
    """Return (planar path, mapped targets in metres) for a named path or a path file."""
    if name_or_file in TRAJECTORY_NAMES:
        path = planar_path(name_or_file, n_steps)
    else:
        path = load_planar_path(name_or_file, n_steps)
    return path, workspace.map_path(path, fill)


def _height_terms(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    u, v = np.atleast_1d(u), np.atleast_1d(v)
    return np.column_stack([np.ones_like(u), u, v, u * u, u * v, v * v])


def _resample(points: np.ndarray, n: int, closed: bool) -> np.ndarray:
    """``n`` points evenly spaced along a polyline (closed: the last segment returns home)."""
    if closed and not np.allclose(points[0], points[-1]):
        points = np.vstack([points, points[:1]])
    steps = np.linalg.norm(np.diff(points, axis=0), axis=1)
    length = np.concatenate([[0.0], np.cumsum(steps)])
    if length[-1] <= 0:
        raise ConfigError("the path has zero length")
    stations = np.linspace(0.0, length[-1], n, endpoint=not closed)
    return np.column_stack(
        [np.interp(stations, length, points[:, 0]), np.interp(stations, length, points[:, 1])]
    )


def _normalized(points: np.ndarray) -> np.ndarray:
    """Centre on the bounding box and scale the larger half-width to 1."""
    low, high = points.min(axis=0), points.max(axis=0)
    half = float((high - low).max()) / 2.0
    return (points - (low + high) / 2.0) / half
