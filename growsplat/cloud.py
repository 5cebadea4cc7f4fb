"""Point clouds: what registration works on."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def plant_size(points: np.ndarray) -> float:
    """The plant size that scales lengths: the diagonal of the points' (N, 3) 1..99 % extent, in
    their unit (stray points do not move it)."""
    return float(np.linalg.norm(np.percentile(points, 99, axis=0) - np.percentile(points, 1, axis=0)))


class EmptyCloudError(ValueError):
    """A cloud that an operation needs points from has none."""


@dataclass(frozen=True, eq=False)
class Cloud:
    """Points (N, 3) [m, any consistent unit], optional colours (N, 3) in 0..1 and unit normals (N, 3)."""

    points: np.ndarray
    colors: np.ndarray | None = None
    normals: np.ndarray | None = None

    def __post_init__(self):
        n = len(self.points)
        if self.points.ndim != 2 or self.points.shape[1] != 3:
            raise ValueError(f"Cloud.points must be (N, 3), got {self.points.shape}")
        for name in ("colors", "normals"):
            a = getattr(self, name)
            if a is not None and a.shape != (n, 3):
                raise ValueError(f"Cloud.{name} must be ({n}, 3), got {a.shape}")
        if not np.all(np.isfinite(self.points)):
            raise ValueError("Cloud.points contains NaN or inf")

    def __len__(self) -> int:
        return len(self.points)

    def select(self, index) -> "Cloud":
        """The points picked by a boolean mask or an index array."""
        pick = lambda a: None if a is None else a[index]  # noqa: E731
        return Cloud(self.points[index], pick(self.colors), pick(self.normals))

    def transformed(self, T: np.ndarray) -> "Cloud":
        """The cloud moved by the rigid 4x4 transform T (normals rotated)."""
        R, t = T[:3, :3], T[:3, 3]
        normals = None if self.normals is None else self.normals @ R.T
        return Cloud(self.points @ R.T + t, self.colors, normals)

    def require_points(self, what: str, minimum: int = 1) -> "Cloud":
        """Self, or EmptyCloudError naming ``what`` when fewer than ``minimum`` points."""
        if len(self) < minimum:
            raise EmptyCloudError(f"{what}: cloud has {len(self)} points, needs at least {minimum}")
        return self
