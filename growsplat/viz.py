"""Rerun logging of a run: rig cameras, initial points, training curves, splats, registration, growth,
organs and traits.

One recording per run, opened from a sink string (``save:FILE.rrd``, ``spawn``, ``connect[:URL]``,
``serve``) by :func:`open_logger`; without a sink the logger is disabled, imports nothing and every
method returns at once. Rerun is imported lazily because the GPU machine has none.

Entity tree and frames (``day`` is a sequence timeline, one step per capture day):

- ``rig/cam_XX``: Transform3D (camera-to-rig) + Pinhole (OpenCV axes, RDF), children ``image`` and
  ``mask`` (undistorted views of the day);
- ``day/points_init``, ``day/splats``: that day's initial points and trained splats, rig frame;
- ``train/<metric>`` (``loss``, ``psnr``, ...) and ``train/render`` on the ``iteration`` timeline,
  counted across days so that the curves of successive days follow one another;
- ``register/source`` (aligned by the estimate), ``register/target``, ``register/correspondences``;
- ``world/plant``: the day's plant in the world frame W, so scrubbing ``day`` shows the growth;
- ``world/interpolated``: the plant interpolated between the registered days (growth_daily.mp4's
  steps) on the ``time`` timeline (timestamps), so scrubbing ``time`` shows it grow hour by hour;
- ``world/organs``: the day's cloud in W by organ (class id = organ id: the stem, each tracked leaf
  in its own colour, unassigned points grey), with its AnnotationContext;
- ``traits/height_cm``, ``traits/leaf_count``, ``traits/total_leaf_area_cm2`` and
  ``traits/leaf_area_cm2/<leaf id>`` on the ``day`` timeline.
"""

from __future__ import annotations

import contextlib
import functools
from typing import TYPE_CHECKING, Callable

import numpy as np

from growsplat import organs
from growsplat.cloud import Cloud
from growsplat.geometry import invert_transform, wxyz_to_xyzw
from growsplat.splats import Splats, sh_dc_to_rgb

if TYPE_CHECKING:
    from growsplat.data import View

SINK_FORMS = "save:FILE.rrd, spawn, connect, connect:URL or serve"
SOURCE_RGB = (255, 140, 0)
TARGET_RGB = (40, 120, 255)
MATCH_RGB = (220, 220, 220)
GROWTH_RGB = (230, 60, 200)
PLANT_CLASS_ID = 1
WEB_PORT = 9090
STEM_RGB = (140, 90, 40)
UNASSIGNED_RGB = (150, 150, 150)
# Class ids are u16: unassigned points (organ id -1) take the largest.
UNASSIGNED_CLASS_ID = 65535

TrainingLog = Callable[[int, dict, "np.ndarray | None"], None]


def _when_enabled(method):
    """Make ``method`` a no-op (returning None) on a logger without a recording."""

    @functools.wraps(method)
    def wrapper(self, *args, **kwargs):
        if self._rec is None:
            return None
        return method(self, *args, **kwargs)

    return wrapper


def blueprint():
    """The viewer layout: the world (growth) view first and active, then rig/day and registration."""
    import rerun.blueprint as rrb

    scenes = rrb.Tabs(
        rrb.Spatial3DView(name="World (growth)", origin="/world"),
        rrb.Spatial3DView(name="Day (rig frame)", origin="/", contents=["/rig/**", "/day/**"]),
        rrb.Spatial3DView(name="Registration", origin="/register"),
        active_tab=0,
    )
    training = rrb.Vertical(
        rrb.TimeSeriesView(name="loss", origin="/train/loss"),
        rrb.TimeSeriesView(name="PSNR [dB]", origin="/train/psnr"),
        rrb.Spatial2DView(name="render", origin="/train/render"),
        name="training",
    )
    traits = rrb.Vertical(
        rrb.TimeSeriesView(name="height [cm], leaf count, leaf area [cm²]", origin="/traits",
                           contents=["/traits/height_cm", "/traits/leaf_count", "/traits/total_leaf_area_cm2"]),
        rrb.TimeSeriesView(name="area of each leaf [cm²]", origin="/traits/leaf_area_cm2"),
        name="traits",
    )  # fmt: skip
    side = rrb.Tabs(training, traits, active_tab=0)
    return rrb.Blueprint(rrb.Horizontal(scenes, side, column_shares=[3, 1]), collapse_panels=True)


def leaf_rgb(leaf_id: int) -> tuple[int, int, int]:
    """A leaf's colour, fixed by its id (so a tracked leaf keeps it): hues a golden angle apart."""
    import colorsys

    r, g, b = colorsys.hsv_to_rgb((0.13 + 0.381966 * leaf_id) % 1.0, 0.75, 0.9)
    return round(255 * r), round(255 * g), round(255 * b)


def organ_annotations(organ_ids) -> list[tuple[int, str, tuple[int, int, int]]]:
    """(class id, label, colour) of every organ id: stem, ``leaf <id>``, unassigned (module doc)."""
    out = []
    for i in sorted({int(i) for i in organ_ids}):
        if i == organs.UNASSIGNED:
            out.append((UNASSIGNED_CLASS_ID, "unassigned", UNASSIGNED_RGB))
        elif i == organs.STEM:
            out.append((organs.STEM, "stem", STEM_RGB))
        else:
            out.append((i, f"leaf {i}", leaf_rgb(i)))
    return out


def _rgba_u8(rgb: np.ndarray, alpha: np.ndarray | None = None) -> np.ndarray:
    """Colours (N, 3) in 0..1 (and alpha (N,) in 0..1) as uint8 RGBA (N, 4)."""
    a = np.ones(len(rgb)) if alpha is None else alpha
    return np.round(np.clip(np.column_stack([rgb, a]), 0.0, 1.0) * 255.0).astype(np.uint8)


def _image_u8(image: np.ndarray) -> np.ndarray:
    """An RGB image as uint8 (float images are read as 0..1)."""
    if image.dtype == np.uint8:
        return image
    return np.round(np.clip(image, 0.0, 1.0) * 255.0).astype(np.uint8)


def _splat_archetype(splats: Splats, max_ellipsoids: int):
    """Ellipsoids3D of one standard deviation per Gaussian, or Points3D when there are too many."""
    import rerun as rr

    s = splats.map(lambda t: t.detach().cpu().double())
    centres = s.means.numpy()
    colours = _rgba_u8(sh_dc_to_rgb(s.sh_dc).numpy(), s.opacities.numpy())
    if len(s) > max_ellipsoids:
        return rr.Points3D(centres, colors=colours, radii=s.scales.mean(dim=1).numpy())
    return rr.Ellipsoids3D(centers=centres, half_sizes=s.scales.numpy(), colors=colours,
                           quaternions=wxyz_to_xyzw(s.unit_quats.numpy()), fill_mode="solid")  # fmt: skip


def _cloud_archetype(cloud: Cloud, colour_rgb: tuple[int, int, int] | None = None, radius_m: float | None = None):
    """Points3D of a cloud, in its own colours unless ``colour_rgb`` is given."""
    import rerun as rr

    colours = colour_rgb if colour_rgb is not None or cloud.colors is None else _rgba_u8(cloud.colors)
    return rr.Points3D(cloud.points, colors=colours, radii=radius_m)


def _plant_archetype(plant: Splats | Cloud, max_ellipsoids: int):
    return _splat_archetype(plant, max_ellipsoids) if isinstance(plant, Splats) else _cloud_archetype(plant)


class Logger:
    """A run's Rerun recording; disabled (every method a no-op) when opened without a sink.

    Use as a context manager or call :meth:`close` once: it flushes the recording and, for a
    ``save:`` sink, moves the finished .rrd onto its path.
    """

    def __init__(self, rec=None, where: str = "", finish: contextlib.ExitStack | None = None):
        self._rec = rec
        self.where = where
        self._finish = finish or contextlib.ExitStack()
        self._next_iteration = 0

    @property
    def enabled(self) -> bool:
        """Whether anything is logged; callers may skip preparing data for a disabled logger."""
        return self._rec is not None

    def __bool__(self) -> bool:
        # ``if log:`` then skips reading files for a run without a sink (the pipeline re-logs a
        # resumed run's finished stages from disk only when something records them).
        return self.enabled

    def __enter__(self) -> "Logger":
        return self

    def __exit__(self, *exc) -> None:
        self.close(*exc)

    def close(self, *exc) -> None:
        """Flush and end the recording (idempotent). With the exception of a run that died
        (``exc`` as ``__exit__`` gets it), a ``save:`` sink's partial recording is dropped and the
        file at its path, if any, stays as it was."""
        if self._rec is not None:
            self._rec.flush()
            self._rec.disconnect()
            self._rec = None
        if exc and exc[0] is not None:
            self._finish.__exit__(*exc)
        else:
            self._finish.close()

    def _at_day(self, day: int) -> None:
        self._rec.reset_time()
        self._rec.set_time("day", sequence=day)

    @_when_enabled
    def log_views(self, day: int, views: list[View], jpeg_quality: int = 85) -> None:
        """Rig cameras ``rig/<view name>``: pose, pinhole, undistorted image and plant mask of a day."""
        import rerun as rr

        self._at_day(day)
        self._rec.log("rig", rr.AnnotationContext([(0, "background", (0, 0, 0, 0)),
                                                   (PLANT_CLASS_ID, "plant", (0, 255, 0, 110))]), static=True)  # fmt: skip
        for view in views:
            cam = view.camera
            T_rig_cam = invert_transform(cam.T_cam_world)
            entity = f"rig/{view.name}"
            # Rerun puts pixel corners at integers, the project puts pixel centres there: shift by 0.5.
            self._rec.log(entity, rr.Transform3D(translation=T_rig_cam[:3, 3], mat3x3=T_rig_cam[:3, :3]),
                          rr.Pinhole(focal_length=[cam.fx, cam.fy], principal_point=[cam.cx + 0.5, cam.cy + 0.5],
                                     resolution=[cam.width, cam.height], camera_xyz=rr.ViewCoordinates.RDF))  # fmt: skip
            self._rec.log(f"{entity}/image", rr.Image(_image_u8(view.image)).compress(jpeg_quality=jpeg_quality))
            if view.mask is not None:
                self._rec.log(f"{entity}/mask", rr.SegmentationImage(view.mask.astype(np.uint8) * PLANT_CLASS_ID))

    @_when_enabled
    def log_points_init(self, day: int, cloud: Cloud, radius_m: float | None = None) -> None:
        """``day/points_init``: the points the day's Gaussians start from (rig frame)."""
        self._at_day(day)
        self._rec.log("day/points_init", _cloud_archetype(cloud, radius_m=radius_m))

    def training_hook(self, day: int) -> TrainingLog | None:
        """The trainer's ``log(iteration, metrics, render)`` callable for a day; None when disabled.

        Each numeric metric goes to ``train/<name>``, a render (H, W, 3; float 0..1 or uint8) to
        ``train/render``. Iterations continue from the previous day's last one.
        """
        if self._rec is None:
            return None
        offset = self._next_iteration

        def log(iteration: int, metrics: dict, render: np.ndarray | None = None) -> None:
            import rerun as rr

            step = offset + int(iteration)
            self._next_iteration = max(self._next_iteration, step + 1)
            self._at_day(day)
            self._rec.set_time("iteration", sequence=step)
            for name, value in metrics.items():
                if isinstance(value, (int, float, np.floating, np.integer)):
                    self._rec.log(f"train/{name}", rr.Scalars(float(value)))
            if render is not None:
                self._rec.log("train/render", rr.Image(_image_u8(np.asarray(render))))

        return log

    @_when_enabled
    def log_splats(self, day: int, splats: Splats, max_ellipsoids: int = 20_000) -> None:
        """``day/splats``: the trained Gaussians (rig frame) as ellipsoids, or points when many."""
        self._at_day(day)
        self._rec.log("day/splats", _splat_archetype(splats, max_ellipsoids))

    @_when_enabled
    def log_registration(self, day: int, source: Cloud, target: Cloud, T_target_source: np.ndarray,
                         max_distance_m: float, max_lines: int = 2000) -> None:  # fmt: skip
        """``register/*``: target, source moved by ``T_target_source``, and lines to nearest targets.

        A line joins a source point (an evenly spaced subset of at most ``max_lines``) to its nearest
        target point when they are closer than ``max_distance_m``: the correspondences behind fitness.
        """
        import rerun as rr

        from growsplat.register.knn import knn

        aligned = source.transformed(np.asarray(T_target_source, dtype=np.float64))
        self._at_day(day)
        self._rec.log("register/target", _cloud_archetype(target, TARGET_RGB))
        self._rec.log("register/source", _cloud_archetype(aligned, SOURCE_RGB))
        if len(aligned) == 0 or len(target) == 0:
            self._rec.log("register/correspondences", rr.Clear(recursive=False))
            return
        queries = aligned.points[:: max(1, -(-len(aligned) // max_lines))]
        index, _ = knn(target.points, 1, queries=queries, radius=max_distance_m)
        matched = index[:, 0] >= 0
        strips = np.stack([queries[matched], target.points[index[matched, 0]]], axis=1)
        self._rec.log("register/correspondences", rr.LineStrips3D(strips, colors=MATCH_RGB))

    @_when_enabled
    def log_world_plant(self, day: int, plant_in_W: Splats | Cloud, max_ellipsoids: int = 20_000) -> None:
        """``world/plant``: the day's splats or cloud already moved into W, on the ``day`` timeline."""
        self._at_day(day)
        self._rec.log("world/plant", _plant_archetype(plant_in_W, max_ellipsoids))

    @_when_enabled
    def log_interpolated(self, when, plant_in_W: Splats, max_ellipsoids: int = 20_000) -> None:
        """``world/interpolated``: the interpolated plant in W at ``when`` (a datetime) on the ``time``
        timeline."""
        self._rec.reset_time()
        self._rec.set_time("time", timestamp=np.datetime64(when, "ns"))
        self._rec.log("world/interpolated", _splat_archetype(plant_in_W, max_ellipsoids))

    @_when_enabled
    def log_growth(self, day: int, older_W: np.ndarray, moved_W: np.ndarray, max_arrows: int = 2000) -> None:
        """``world/growth``: arrows from the last day's points (N, 3) [m, W] to where the growth field
        carried them on this day (an evenly spaced subset of at most ``max_arrows``)."""
        import rerun as rr

        step = max(1, -(-len(older_W) // max_arrows))
        self._at_day(day)
        self._rec.log("world/growth", rr.Arrows3D(origins=older_W[::step], vectors=(moved_W - older_W)[::step],
                                                  colors=GROWTH_RGB))

    @_when_enabled
    def log_organs(self, day: int, cloud_in_W: Cloud, organ: np.ndarray) -> None:
        """``world/organs``: the day's cloud in W coloured by its (N,) organ ids (module doc)."""
        import rerun as rr

        organ = np.asarray(organ)
        self._at_day(day)
        class_ids = np.where(organ == organs.UNASSIGNED, UNASSIGNED_CLASS_ID, organ).astype(np.uint16)
        # The context is logged with every day's points (not once, static): the ids grow as leaves emerge.
        self._rec.log("world/organs", rr.AnnotationContext(organ_annotations(np.unique(organ))),
                      rr.Points3D(cloud_in_W.points, class_ids=class_ids))

    @_when_enabled
    def log_traits(self, day: int, traits: dict) -> None:
        """``traits/*`` scalars of a day's traits.json (metres in the file, cm and cm² here)."""
        import rerun as rr

        self._at_day(day)
        self._rec.log("traits/height_cm", rr.Scalars(100.0 * traits["plant_height_m"]))
        self._rec.log("traits/leaf_count", rr.Scalars(float(traits["leaf_count"])))
        self._rec.log("traits/total_leaf_area_cm2", rr.Scalars(1e4 * traits["total_leaf_area_m2"]))
        for leaf in traits["leaves"]:
            self._rec.log(f"traits/leaf_area_cm2/{leaf['id']}", rr.Scalars(1e4 * leaf["area_m2"]))


def _start_save(rec, target: str, bp) -> tuple[str, contextlib.ExitStack]:
    from growsplat.io.atomic import atomic_path

    finish = contextlib.ExitStack()
    tmp = finish.enter_context(atomic_path(target))
    rec.save(tmp, default_blueprint=bp)
    return f"recording {target}", finish


def _start_serve(rec, bp) -> str:
    import rerun as rr

    grpc_url = rec.serve_grpc(default_blueprint=bp)
    rr.serve_web_viewer(web_port=WEB_PORT, open_browser=False, connect_to=grpc_url)
    return f"web viewer on http://localhost:{WEB_PORT} (data at {grpc_url})"


def open_logger(sink: str | None, application_id: str = "growsplat", recording_name: str | None = None,
                recording_id: str | None = None) -> Logger:  # fmt: skip
    """A logger for ``sink``: ``save:FILE.rrd`` | ``spawn`` | ``connect[:URL]`` | ``serve`` | None.

    ``None`` (or "") gives a disabled logger and imports nothing. ``save:`` writes FILE.rrd
    atomically when the logger is closed; ``serve`` starts a web viewer (see ``Logger.where``).
    """
    if not sink:
        return Logger()
    kind, _, arg = sink.partition(":")
    takes_arg = {"save": True, "connect": None, "spawn": False, "serve": False}
    if kind not in takes_arg or takes_arg[kind] not in (None, bool(arg)):
        raise ValueError(f"--rerun {sink!r}: expected {SINK_FORMS}")
    import rerun as rr

    rec = rr.RecordingStream(application_id, recording_id=recording_id)
    bp = blueprint()
    finish = None
    if kind == "save":
        where, finish = _start_save(rec, arg, bp)
    elif kind == "spawn":
        rec.spawn(default_blueprint=bp)
        where = "spawned Rerun viewer"
    elif kind == "connect":
        rec.connect_grpc(arg or None, default_blueprint=bp)
        where = f"Rerun viewer at {arg or 'the default address'}"
    else:
        where = _start_serve(rec, bp)
    if recording_name:
        rec.send_recording_name(recording_name)
    return Logger(rec, where, finish)
