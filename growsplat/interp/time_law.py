"""Time in the interpolation: the times of ``--at``, the capture days' clock, and each leaf's
logistic growth curve (the leaf-logistic time law, growsplat.interp)."""

from __future__ import annotations

import csv
import datetime
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from growsplat.interp.config import InterpolationError

TIME_FORMAT = "YYYY-MM-DD or YYYY-MM-DDTHH:MM"
_TIME = re.compile(r"^(\d{4})-(\d{2})-(\d{2})(?:T(\d{2}):(\d{2}))?$")
# A logistic curve needs this many observed days of a leaf (three parameters).
MIN_CURVE_DAYS = 3


def parse_time(text: str) -> datetime.datetime:
    """A time of ``--at``: YYYY-MM-DD (midnight, when captures are dated) or YYYY-MM-DDTHH:MM."""
    m = _TIME.match(text.strip())
    try:
        if m is None:
            raise ValueError
        year, month, day, hour, minute = (int(g) if g is not None else 0 for g in m.groups())
        return datetime.datetime(year, month, day, hour, minute)
    except ValueError:
        raise InterpolationError(f"--at {text!r}: not a time; give {TIME_FORMAT} (e.g. 2026-03-02T12:00)") from None


def day_time(date: str) -> datetime.datetime:
    """A capture day's time: its date at midnight."""
    return datetime.datetime.fromisoformat(date)


def days_between(a: datetime.datetime, b: datetime.datetime) -> float:
    """b - a [days]."""
    return (b - a).total_seconds() / 86400.0


def label(when: datetime.datetime) -> str:
    """The time as burned into the daily video: YYYY-MM-DD HH:MM."""
    return when.strftime("%Y-%m-%d %H:%M")


@dataclass(frozen=True)
class LeafCurve:
    """A leaf's logistic growth f(t) = size_m / (1 + exp(-(t - mid_days) / rate_days)), t [days]
    from the run's first day."""

    size_m: float
    mid_days: float
    rate_days: float

    def __call__(self, t_days: float) -> float:
        return self.size_m / (1.0 + math.exp(-(t_days - self.mid_days) / self.rate_days))


def fit_logistic(t_days: np.ndarray, values: np.ndarray) -> LeafCurve | None:
    """The least-squares logistic through (t, value) points, or None with fewer than
    MIN_CURVE_DAYS days or no growth. A grid over the midpoint (0.1 day steps, 20 days either side
    of the observations) and the rate (0.3 to 15 days); the size is then linear, in closed form."""
    t, y = np.asarray(t_days, dtype=np.float64), np.asarray(values, dtype=np.float64)
    if len(np.unique(t)) < MIN_CURVE_DAYS or not np.ptp(y) > 0:
        return None
    mids = np.arange(t.min() - 20.0, t.max() + 20.0, 0.1)
    rates = np.geomspace(0.3, 15.0, 40)
    shape = 1.0 / (1.0 + np.exp(-(t[None, None, :] - mids[:, None, None]) / rates[None, :, None]))
    size = (shape @ y) / np.maximum(np.einsum("mrn,mrn->mr", shape, shape), 1e-300)
    residual = np.einsum("mrn,mrn->mr", *(2 * [size[..., None] * shape - y]))
    m, r = np.unravel_index(np.argmin(residual), residual.shape)
    return LeafCurve(float(size[m, r]), float(mids[m]), float(rates[r]))


def read_leaf_curves(path: Path, origin: datetime.datetime) -> dict[int, LeafCurve]:
    """Each leaf's fitted curve of length_m over the days of ``leaves.csv`` (t from ``origin``)."""
    try:
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
        series: dict[int, list[tuple[float, float]]] = {}
        for row in rows:
            series.setdefault(int(row["leaf_id"]), []).append(
                (days_between(origin, day_time(row["date"])), float(row["length_m"])))
    except FileNotFoundError:
        raise InterpolationError(f"{path}: not found; the leaf-logistic law needs the run's leaf table (a run "
                                 "with traits), or use the linear law") from None
    except (OSError, KeyError, ValueError) as e:
        raise InterpolationError(f"{path}: cannot read the leaf table ({e}); rerun `growsplat run` to write it "
                                 "again") from None
    curves = {leaf: fit_logistic(*np.array(points).T) for leaf, points in series.items()}
    return {leaf: c for leaf, c in curves.items() if c is not None}


def leaf_fraction(curve: LeafCurve, t: float, a: float, b: float) -> float:
    """(f(t) - f(a)) / (f(b) - f(a)); the linear fraction where the curve barely grows from a to b."""
    rise = curve(b) - curve(a)
    if not rise > 1e-6 * curve.size_m:
        return (t - a) / (b - a)
    return (curve(t) - curve(a)) / rise
