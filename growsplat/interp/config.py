"""Settings and the one error of the interpolation (growsplat.interp)."""

from __future__ import annotations

from dataclasses import dataclass

TIME_LAWS = ("linear", "leaf-logistic")


class InterpolationError(ValueError):
    """An interpolation the run folder cannot give; the message names the file or time and the fix."""


@dataclass(frozen=True)
class InterpolateConfig:
    """Settings of the interpolation and of growth_daily.mp4.

    ``frames_per_day``: time steps per day of the daily video, played at ``fps``. ``match_radius``: node spacings
    (the field's sigma) within which a moved older Gaussian and a newer one are partners (the
    growth solve's own fitness distance, DeformConfig.fitness_distance). ``organ_radius``: node
    spacings within which a Gaussian takes the organ of its nearest organs.ply point.
    ``time_law``: 'linear' or 'leaf-logistic' (growsplat.interp).
    """

    frames_per_day: int = 4
    fps: float = 8.0
    match_radius: float = 0.5
    organ_radius: float = 1.0
    time_law: str = "linear"

    def __post_init__(self):
        if self.time_law not in TIME_LAWS:
            raise ValueError(f"interpolate.time_law must be one of {', '.join(TIME_LAWS)}, got {self.time_law!r}")
        if self.frames_per_day < 1 or not self.fps > 0:
            raise ValueError(f"interpolate.frames_per_day must be at least 1 and interpolate.fps positive, got "
                             f"{self.frames_per_day} and {self.fps}")
