"""The temporal chain: each day registered to the last good earlier day, composed into the world frame.

World frame W: origin at the stem base of the first day, +z along its growth axis (both from
:func:`growsplat.register.frame.plant_frame` of the first day's cloud), x from the first cloud's
x axis made orthogonal. Day k's pose T_W_k = T_W_prev @ T_prev_k, where prev is the latest
earlier day that registered; a day that fails is flagged (ok False, no T_W_k) and the next day
registers to the last good one instead.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from growsplat.cloud import Cloud
from growsplat.geometry import invert_transform
from growsplat.io.atomic import write_json
from growsplat.register.frame import plant_frame
from growsplat.register.pair import PairConfig, register_pair
from growsplat.register.knn import remove_outliers


@dataclass
class DayPose:
    """One day of the chain: its registration to ``prev`` and its world pose (None if it failed)."""

    name: str
    prev: str | None
    T_prev_k: np.ndarray
    T_W_k: np.ndarray | None
    fitness: float
    inlier_rmse: float
    seconds: float
    ok: bool
    reason: str = ""
    confidence: float = 1.0
    checks: dict = field(default_factory=dict)


@dataclass
class Sequence:
    """All days in order; ``days[0]`` is the reference day that defines W."""

    days: list[DayPose] = field(default_factory=list)

    def to_json(self) -> dict:
        mat = lambda T: None if T is None else np.asarray(T, dtype=float).tolist()  # noqa: E731
        return {
            "world_frame": "origin at the stem base of the first day, +z along its growth axis",
            "convention": "T_a_b maps points from frame b into frame a; matrices row-major",
            "days": [
                {"date": d.name, "prev": d.prev, "T_prev_k": mat(d.T_prev_k), "T_W_k": mat(d.T_W_k),
                 "fitness": d.fitness, "inlier_rmse": d.inlier_rmse, "seconds": d.seconds, "ok": d.ok,
                 "confidence": d.confidence, "reason": d.reason, "checks": d.checks}
                for d in self.days
            ],
        }


def world_from_first(cloud: Cloud, up=(0.0, 0.0, 1.0), device: str = "cpu") -> np.ndarray:
    """T_W_first: the first day's cloud frame into W (stem base at the origin, growth axis +z)."""
    return invert_transform(plant_frame(remove_outliers(cloud, device=device), up, device).T_cloud_plant())


def register_sequence(clouds: list[Cloud], names: list[str], config: PairConfig = PairConfig(),
                      device: str = "cpu", rng: np.random.Generator | None = None, log=None) -> Sequence:
    """Chain the days (in capture order) into W; ``log(message)`` reports progress."""
    if len(clouds) != len(names) or not clouds:
        raise ValueError("register_sequence needs one name per cloud and at least one cloud")
    rng = rng if rng is not None else np.random.default_rng(0)
    T_W_0 = world_from_first(clouds[0], config.coarse.up, device)
    seq = Sequence([DayPose(names[0], None, np.eye(4), T_W_0, 1.0, 0.0, 0.0, True)])
    good = 0
    for k in range(1, len(clouds)):
        result = register_pair(clouds[k], clouds[good], config, device, rng)
        pose = DayPose(names[k], names[good], result.T_target_source, None, result.fitness, result.inlier_rmse,
                       result.seconds, result.ok, result.reason, result.confidence, result.checks)
        if result.ok:
            pose.T_W_k = seq.days[good].T_W_k @ result.T_target_source
            good = k
        seq.days.append(pose)
        if log:
            log(f"{names[k]} -> {pose.prev}: {'ok' if pose.ok else 'FAILED ' + pose.reason} "
                f"fitness {pose.fitness:.3f} confidence {pose.confidence:.2f} rmse {pose.inlier_rmse:.3g} "
                f"({pose.seconds:.1f} s)")
    return seq


def write_transforms(path: str | os.PathLike, seq: Sequence) -> None:
    """Write the chain (Sequence.to_json) to ``path`` atomically."""
    write_json(path, seq.to_json())
