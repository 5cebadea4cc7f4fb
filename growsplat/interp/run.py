"""A finished run as the interpolation reads it: which registered days a time falls between, the
files of a pair, and the daily time steps of growth_daily.mp4 (growsplat.interp)."""

from __future__ import annotations

import bisect
import datetime
import json
import math
from dataclasses import dataclass
from pathlib import Path

from growsplat.deform.field import DeformationField, FieldFileError
from growsplat.interp.config import InterpolateConfig, InterpolationError
from growsplat.interp.pair import PairInterpolator, organ_of
from growsplat.interp.time_law import day_time, days_between, label, read_leaf_curves
from growsplat.splats import Splats

# The stage of `growsplat run` that writes deformation.npz (pipeline.growth_day).
GROWTH_STAGE = "deform"


@dataclass(frozen=True)
class Span:
    """Where a time falls: between registered days ``older`` and ``newer`` at linear fraction
    ``tau`` (outside 0..1 only for an extrapolation); ``observed`` when it is exactly a day."""

    older: str
    newer: str
    tau: float
    observed: str | None = None


class RunSequence:
    """A finished ``growsplat run`` folder as the interpolation reads it: summary.json (each day's
    status), per day splats_world.ply, growth.json, deformation.npz, organs.ply and leaves.csv."""

    def __init__(self, run_out: str | Path):
        self.out = Path(run_out)
        summary = self.out / "summary.json"
        try:
            self.days = json.loads(summary.read_text())["days"]
        except FileNotFoundError:
            raise InterpolationError(f"{summary}: not found; {self.out} is not the output folder of a finished "
                                     "`growsplat run` (give the --out of a run)") from None
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise InterpolationError(f"{summary}: cannot read the run's summary ({e}); rerun `growsplat run` "
                                     "on this folder to write it again") from None
        self.registered = [d["date"] for d in self.days if d.get("status") == "ok" and d.get("T_W_k") is not None]
        if len(self.registered) < 2:
            raise InterpolationError(f"{summary}: {len(self.registered)} registered day(s); interpolation needs "
                                     "two (add capture days and rerun `growsplat run`)")

    def span(self, when: datetime.datetime, extrapolate: bool = False, across_failed: bool = False) -> Span:
        """The registered days around ``when``. Refused (InterpolationError) outside the registered
        days unless ``extrapolate``, and between two registered days with a failed day between them
        unless ``across_failed``."""
        first, last = self.registered[0], self.registered[-1]
        times = [day_time(d) for d in self.registered]
        if when in times:
            d = self.registered[times.index(when)]
            k = min(times.index(when), len(times) - 2)
            return Span(self.registered[k], self.registered[k + 1], 0.0 if d == self.registered[k] else 1.0, d)
        if not times[0] <= when <= times[-1] and not extrapolate:
            raise InterpolationError(
                f"--at {label(when)}: outside the registered days of {self.out} ({first} .. {last}); give a time "
                "in that range, or pass --extrapolate to carry the nearest pair's growth beyond it (an "
                "extrapolation, not an observation)")  # fmt: skip
        k = min(max(bisect.bisect_left(times, when) - 1, 0), len(times) - 2)
        older, newer = self.registered[k], self.registered[k + 1]
        between = [d for d in self.days if older < d["date"] < newer]
        if between and not across_failed:
            bad = between[0]
            raise InterpolationError(
                f"--at {label(when)}: the capture of {bad['date']} between {older} and {newer} is not in W "
                f"({bad.get('status')}: {bad.get('message') or 'no reason recorded'}); the plant of that day "
                f"is unknown, so choose a time outside {older} .. {newer} or fix that day and rerun "
                "`growsplat run`")  # fmt: skip
        return Span(older, newer, days_between(times[k], when) / days_between(times[k], times[k + 1]))

    def field(self, older: str, newer: str) -> DeformationField:
        """The growth field from ``older`` to ``newer`` (InterpolationError naming the file and fix)."""
        folder = self.out / newer
        growth, path = folder / "growth.json", folder / "deformation.npz"
        rerun = (f"rerun `growsplat run PLANT --out {self.out}`: its {GROWTH_STAGE} stage writes the growth "
                 "fields (finished stages are kept)")
        if not growth.is_file():
            raise InterpolationError(f"{growth}: not found; this run has no growth fields (made before the "
                                     f"{GROWTH_STAGE} stage existed): {rerun}")
        try:
            info = json.loads(growth.read_text())
        except (OSError, ValueError) as e:
            raise InterpolationError(f"{growth}: cannot read it ({e}); {rerun}") from None
        if info.get("from") != older:
            raise InterpolationError(f"{growth}: the field starts on {info.get('from')}, not on {older}: {rerun}")
        if not info.get("ok"):
            raise InterpolationError(f"{growth}: the growth from {older} to {newer} failed its checks "
                                     f"({info.get('reason')}); there is no field to interpolate along")
        try:
            return DeformationField.load(path)
        except FieldFileError as e:
            raise InterpolationError(f"{e}; {rerun}") from None

    def splats(self, date: str) -> Splats:
        """A registered day's splats in W."""
        from growsplat.io.splat_ply import SplatPlyError, read_splat_ply

        try:
            return read_splat_ply(self.out / date / "splats_world.ply")
        except SplatPlyError as e:
            raise InterpolationError(f"{e}; rerun `growsplat run` on this folder to write it again") from None

    def pair(self, older: str, newer: str, config: InterpolateConfig = InterpolateConfig(),
             device: str = "cpu") -> PairInterpolator:  # fmt: skip
        """The interpolator between two registered days (the leaf curves and organs when the
        config's law asks for them)."""
        field_ = self.field(older, newer)
        a, b = self.splats(older), self.splats(newer)
        origin = day_time(self.registered[0])
        span = (days_between(origin, day_time(older)), days_between(origin, day_time(newer)))
        organs, curves = [None, None], None
        if config.time_law != "linear":
            curves = read_leaf_curves(self.out / "leaves.csv", origin)
            radius = config.organ_radius * field_.graph.sigma
            for i, (date, s) in enumerate(((older, a), (newer, b))):
                path = self.out / date / "organs.ply"
                if not path.is_file():
                    raise InterpolationError(f"{path}: not found; the leaf-logistic law needs each day's organs "
                                             "(a day with traits), or use the linear law")
                organs[i] = organ_of(s.means.double().numpy(), path, radius, device)
        try:
            return PairInterpolator(a, b, field_, config, device, *organs, curves, span)
        except InterpolationError as e:
            files = " and ".join(str(self.out / d / "splats_world.ply") for d in (older, newer))
            raise InterpolationError(f"{files}: {e}") from None

    def splats_at(self, when: datetime.datetime, config: InterpolateConfig = InterpolateConfig(),
                  device: str = "cpu", extrapolate: bool = False) -> tuple[Splats, dict]:  # fmt: skip
        """The plant in W at ``when`` and what was done (the days, tau, the Gaussians' counts)."""
        span = self.span(when, extrapolate)
        info = {"at": label(when), "older": span.older, "newer": span.newer, "tau": span.tau,
                "time_law": config.time_law, "extrapolated": not 0.0 <= span.tau <= 1.0}  # fmt: skip
        if span.observed is not None:
            splats = self.splats(span.observed)
            return splats, info | {"observed": span.observed, "gaussians": len(splats)}
        pair = self.pair(span.older, span.newer, config, device)
        splats = pair.at(span.tau)
        return splats, info | pair.counts() | {"gaussians": len(splats)}


def daily_times(sequence: RunSequence, frames_per_day: int) -> list[datetime.datetime]:
    """Uniform time steps, ``frames_per_day`` a day, from the first registered day to the last."""
    first, last = day_time(sequence.registered[0]), day_time(sequence.registered[-1])
    count = int(math.floor(days_between(first, last) * frames_per_day + 1e-9)) + 1
    return [first + datetime.timedelta(days=i / frames_per_day) for i in range(count)]


def daily_plants(sequence: RunSequence, config: InterpolateConfig = InterpolateConfig(), device: str = "cpu"):
    """(time, splats in W, note) at every daily_times step. A failed day between two registered
    ones is spanned by the field between them; where a pair has no field to follow (its growth
    failed its checks) the older day is held until the newer and ``note`` says why (else None)."""
    current, pair, note = None, None, None
    for when in daily_times(sequence, config.frames_per_day):
        span = sequence.span(when, across_failed=True)
        if span.observed is not None:
            yield when, sequence.splats(span.observed), None
            continue
        if current != (span.older, span.newer):
            current = (span.older, span.newer)
            try:
                pair, note = sequence.pair(span.older, span.newer, config, device), None
            except InterpolationError as e:
                pair, note = None, str(e)
        yield when, (pair.at(span.tau) if pair else sequence.splats(span.older)), note
