"""The value object every registration step returns (after Open3D's RegistrationResult)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class RegistrationResult:
    """``T_target_source`` (4x4) maps source points into the target frame.

    fitness: fraction of the evaluated points with a correspondence closer than the threshold;
    inlier_rmse: RMS distance of those correspondences [cloud units]; seconds: wall time;
    ok: whether the result passed every check, ``reason`` saying why not; iterations: ICP
    iterations (0 for non-iterative steps); candidates: per-hypothesis diagnostics of a search;
    confidence: 0..1, how far the answer stands above the alternatives (register.pair.confidence);
    path: which levelling the registration took (PairConfig.level); checks: {name: {value, limit,
    ok}} of every check it was judged by (register.pair.PairChecks).
    """

    T_target_source: np.ndarray
    fitness: float
    inlier_rmse: float
    seconds: float = 0.0
    ok: bool = True
    reason: str = ""
    iterations: int = 0
    candidates: list[dict] = field(default_factory=list)
    confidence: float = 0.0
    path: str = ""
    checks: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        """The JSON form used by ``growsplat align``: transform row-major, plain floats."""
        return {
            "transform": np.asarray(self.T_target_source, dtype=float).tolist(),
            "fitness": float(self.fitness),
            "inlier_rmse": float(self.inlier_rmse),
            "seconds": float(self.seconds),
            "ok": bool(self.ok),
            "confidence": float(self.confidence),
            "reason": self.reason,
            "path": self.path,
            "checks": self.checks,
        }
