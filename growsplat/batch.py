"""Many plants at once: the pipeline as a Dask distributed task graph.

A batch is a manifest (plant folders or globs plus shared settings) run into one output folder,
``OUT/<plant>/`` per plant, exactly what ``growsplat run`` writes for that plant:

- one task per (plant, day): reconstruction and cloud (pipeline.reconstruct_day), days being
  independent of each other; resource ``GPU=1`` where the workers have GPUs;
- one task per plant once its days are done: ``pipeline.run``, which finds every reconstruction
  finished in its stages.json and does the registration chain, the world frame, the renders and
  the traits;
- a summary of all plants (``OUT/batch_summary.json`` and a table) and one trait table of all
  plants (``OUT/batch_traits.csv``: a row per plant and day, the plant's traits.csv columns after
  ``plant``), made by the client.

Tasks are idempotent because every stage writes atomically and records a content key: a rerun, a
task rescheduled after its worker died, or (in a network partition) a task that Dask believes lost
while it still runs, only ever renames complete files over identical complete files, and the worst
a stale stages.json can do is make the next reader redo a stage. Each (plant, day) is one task key,
derived from the plant, the output folder and the settings, so Dask never runs it twice at once,
even when two batches of the same work share a scheduler.

GPUs: a local cluster gets two worker processes per visible GPU (one where the machine has fewer
than WORKERS_PER_GPU x MIN_CORES_PER_WORKER CPU cores per GPU: :func:`default_workers`), each with
CUDA_VISIBLE_DEVICES set to its GPU alone (so the worker's ``cuda`` is its GPU) and a ``GPU=1``
resource; the assignment is the pure function :func:`worker_specs`. Without GPUs, one worker per
CPU core, each with an equal share of the cores for torch's threads.
"""

from __future__ import annotations

import dataclasses
import glob
import os
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from growsplat.config import apply_overrides
from growsplat.data import DatasetError, Plant, load_plant
from growsplat.io.atomic import write_json
from growsplat.pipeline import RunConfig, output_in_use, prepare_output
from growsplat.stages import fingerprint

MANIFEST_SUFFIXES = (".toml", ".yaml", ".yml")
SUMMARY = "batch_summary.json"
TRAITS = "batch_traits.csv"
GLOB_CHARS = frozenset("*?[")


class ManifestError(ValueError):
    """The manifest or one of its plants cannot be used; ``problems`` lists each issue."""

    def __init__(self, manifest: Path, problems: list[str]):
        self.problems = list(problems)
        super().__init__(f"{manifest}: batch not started:\n  - " + "\n  - ".join(self.problems))


@dataclass(frozen=True)
class BatchPlant:
    """One validated plant of a batch: its output sub-folder name, folder and loaded dataset."""

    name: str
    plant: Plant

    @property
    def folder(self) -> Path:
        return self.plant.folder


@dataclass(frozen=True)
class Manifest:
    """A validated manifest: its plants (manifest order, globs sorted) and the merged settings."""

    path: Path
    plants: tuple[BatchPlant, ...]
    config: RunConfig


# ------------------------------------------------------------------------------ manifest
def read_manifest(path: Path) -> dict:
    """The manifest's raw content: TOML (tomllib) or YAML, chosen by the file suffix."""
    path = Path(path)
    if path.suffix.lower() not in MANIFEST_SUFFIXES:
        raise ManifestError(path, [f"unknown manifest format {path.suffix!r}; use {', '.join(MANIFEST_SUFFIXES)}"])
    try:
        text = path.read_text()
    except OSError as e:
        raise ManifestError(path, [f"cannot read the manifest ({e.strerror or e})"]) from e
    try:
        content = _parse(text, path.suffix.lower())
    except ValueError as e:
        raise ManifestError(path, [f"not valid {path.suffix[1:].upper()}: {e}"]) from e
    if not isinstance(content, dict):
        raise ManifestError(path, ["expected a mapping with 'plants' and settings sections"])
    return content


def _parse(text: str, suffix: str):
    """TOML or YAML text as Python values; syntax errors raise ValueError."""
    if suffix == ".toml":
        import tomllib

        return tomllib.loads(text)  # TOMLDecodeError is a ValueError
    import yaml

    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise ValueError(str(e)) from e


def expand_plants(entries, base: Path) -> tuple[list[Path], list[str]]:
    """Plant folders named by the manifest's ``plants`` entries (folders or globs, relative to
    ``base``), in entry order, each once; and the problems found (missing folders, empty globs)."""
    if isinstance(entries, str):
        entries = [entries]
    if not isinstance(entries, list) or not entries or not all(isinstance(e, str) for e in entries):
        return [], ["'plants' must be a non-empty list of plant folders or glob patterns, e.g. plants = [\"plants/*\"]"]
    folders: list[Path] = []
    problems: list[str] = []
    for entry in entries:
        pattern = base / Path(entry).expanduser()
        if GLOB_CHARS & set(entry):
            found = sorted(Path(p) for p in glob.glob(str(pattern), recursive=True) if Path(p).is_dir())
            if not found:
                problems.append(f"plants entry {entry!r}: the pattern {pattern} matches no folder")
            folders += found
        elif not pattern.is_dir():
            what = "is a file, not a plant folder" if pattern.exists() else "does not exist"
            problems.append(f"plants entry {entry!r}: plant folder {pattern} {what}")
        else:
            folders.append(pattern)
    unique = list(dict.fromkeys(f.resolve() for f in folders))
    return unique, problems


def load_manifest(path: Path, validate_threads: int = 8) -> Manifest:
    """Read and validate a manifest and every plant it names, before any work starts.

    Raises ManifestError listing every problem: unreadable manifest, unknown settings, missing
    folders, globs matching nothing, two plants with one name, and each plant's DatasetError.
    """
    path = Path(path).resolve()
    content = dict(read_manifest(path))
    if "plants" not in content:
        raise ManifestError(path, ["no 'plants' entry: list the plant folders, e.g. plants = [\"plants/*\"]"])
    folders, problems = expand_plants(content.pop("plants"), path.parent)
    config = RunConfig()
    try:
        config = apply_overrides(RunConfig(), content, "settings")
    except ValueError as e:
        problems.append(str(e))
    by_name: dict[str, list[Path]] = {}
    for f in folders:
        by_name.setdefault(f.name, []).append(f)
    for name, same in by_name.items():
        if len(same) > 1:
            problems.append(f"plants {', '.join(map(str, same))} share the name {name!r} (their output folder); "
                            "rename one")  # fmt: skip
    # Decoding every image is most of the validation; OpenCV releases the GIL, so threads help.
    with ThreadPoolExecutor(max(1, min(validate_threads, len(folders)))) as pool:
        loaded = list(pool.map(_try_load, folders))
    plants = []
    for folder, result in zip(folders, loaded):
        if isinstance(result, DatasetError):
            problems += [f"plant {folder.name}: {p}" for p in result.problems]
        else:
            plants.append(BatchPlant(folder.name, result))
    if problems:
        raise ManifestError(path, problems)
    return Manifest(path, tuple(plants), config)


def _try_load(folder: Path) -> Plant | DatasetError:
    try:
        return load_plant(folder, strict=False)
    except DatasetError as e:
        return e


# ------------------------------------------------------------------------------ GPUs and workers
@dataclass(frozen=True)
class WorkerSpec:
    """One local worker process: its name, the environment it starts with, its Dask resources."""

    name: str
    env: dict[str, str]
    resources: dict[str, float]


def visible_gpus(environ: dict, device_count: int) -> list[str]:
    """The GPUs a local cluster may hand out: CUDA_VISIBLE_DEVICES's entries (ids or UUIDs) when it
    is set, CUDA's rule included (an entry of -1 hides itself and all after it), else 0..count-1;
    never more than the ``device_count`` CUDA reports."""
    value = environ.get("CUDA_VISIBLE_DEVICES")
    if value is None:
        return [str(i) for i in range(device_count)]
    gpus = []
    for entry in (e.strip() for e in value.split(",")):
        if not entry or entry.lstrip("-").isdigit() and int(entry) < 0:
            break
        gpus.append(entry)
    return gpus[:device_count]


# Two workers per GPU overlap one plant's CPU stages (process start, registration, renders) with
# another's training: 1.61x the plant-days per hour of one worker on one H200 (BENCHMARKS.md, Batch).
WORKERS_PER_GPU = 2
MIN_CORES_PER_WORKER = 4


def default_workers(gpus: list[str], cpus: int) -> int:
    """Local workers when ``--workers`` is not given: two per GPU where every worker keeps
    MIN_CORES_PER_WORKER CPU cores, else one per GPU; one per CPU core without GPUs."""
    if not gpus:
        return max(1, cpus)
    per_gpu = WORKERS_PER_GPU if cpus >= WORKERS_PER_GPU * MIN_CORES_PER_WORKER * len(gpus) else 1
    return per_gpu * len(gpus)


def worker_specs(gpus: list[str], cpus: int, workers: int | None = None) -> list[WorkerSpec]:
    """Worker processes for a local cluster.

    With GPUs: ``workers`` (default: :func:`default_workers`) workers over the GPUs in order, round
    robin when there are more workers than GPUs; each sees only its GPU (CUDA_VISIBLE_DEVICES) and
    offers ``GPU=1``, so one GPU task runs per worker. Without: ``workers`` (default one per CPU
    core). Each worker gets an equal share of the CPU cores for torch/OpenMP threads.
    """
    if workers is not None and workers < 1:
        raise ValueError(f"--workers {workers}: give at least 1")
    count = workers or default_workers(gpus, cpus)
    threads = str(max(1, cpus // count))
    if not gpus:
        return [WorkerSpec(f"cpu-{i}", {"OMP_NUM_THREADS": threads}, {}) for i in range(count)]
    specs = []
    for i in range(count):
        gpu = gpus[i % len(gpus)]
        name = f"gpu-{gpu}" if count <= len(gpus) else f"gpu-{gpu}-{i // len(gpus)}"
        specs.append(WorkerSpec(name, {"CUDA_VISIBLE_DEVICES": gpu, "OMP_NUM_THREADS": threads}, {"GPU": 1}))
    return specs


def local_gpus(device: str | None) -> list[str]:
    """The GPUs a local batch uses for ``--device`` (None: all visible ones; cpu: none)."""
    import torch

    if device is not None and device != "cuda" and device != "cpu":
        raise ValueError(f"--device {device}: a batch places workers on GPUs itself; give cuda or cpu "
                         "(choose GPUs with CUDA_VISIBLE_DEVICES)")  # fmt: skip
    if device == "cpu":
        return []
    gpus = visible_gpus(dict(os.environ), torch.cuda.device_count() if torch.cuda.is_available() else 0)
    if device == "cuda" and not gpus:
        raise ValueError("--device cuda: no CUDA device is visible on this machine")
    return gpus


def start_local_cluster(specs: list[WorkerSpec], dashboard_address: str = ":8787"):
    """A cluster on this machine: a scheduler and one nanny-supervised worker process per spec
    (a killed worker is restarted and its task rescheduled). Close it when done."""
    import logging

    from distributed import Nanny, Scheduler, SpecCluster

    quiet = logging.WARNING
    scheduler = {"cls": Scheduler, "options": {"host": "127.0.0.1", "dashboard_address": dashboard_address}}
    workers = {s.name: {"cls": Nanny, "options": {"host": "127.0.0.1", "nthreads": 1, "env": s.env,
                                                  "resources": s.resources, "silence_logs": quiet}}
               for s in specs}  # fmt: skip
    return SpecCluster(workers=workers, scheduler=scheduler, silence_logs=quiet, name="growsplat")


def task_resources(client) -> dict | None:
    """``{"GPU": 1}`` when any worker of the cluster offers GPUs, else None (no constraint)."""
    workers = client.scheduler_info(n_workers=-1)["workers"].values()
    return {"GPU": 1} if any(w.get("resources", {}).get("GPU") for w in workers) else None


# ------------------------------------------------------------------------------ tasks (run on workers)
def reconstruct_task(plant: Plant, k: int, out: Path, config: RunConfig, device: str | None) -> dict:
    """Stages 1-2 of day k of one plant; a diverged training or a day without enough usable views
    is a result, not an error: the plant task then reports the day as the sequential run does."""
    import torch

    from growsplat.pipeline import UnusableDay, reconstruct_day
    from growsplat.recon.trainer import ReconstructionDiverged
    from growsplat.warp_runtime import default_device

    start = time.perf_counter()
    status, message = "reconstructed", ""
    try:
        reconstruct_day(plant, k, out, config, torch.device(device) if device else default_device(), None, False)
    except (UnusableDay, ReconstructionDiverged) as e:
        status = "input_failed" if isinstance(e, UnusableDay) else "reconstruction_failed"
        message = str(e)
    return {"date": plant.days[k].date, "status": status, "message": message, "worker": _worker_name(),
            "seconds": time.perf_counter() - start}  # fmt: skip


def plant_task(folder: Path, out: Path, config: RunConfig, device: str | None, *days: dict) -> dict:
    """The whole pipeline on one plant whose days are reconstructed: registration chain, world frame,
    renders, traits and the plant's summary files. ``days`` (the day tasks' results) only order it after them."""
    from growsplat.pipeline import run

    start = time.perf_counter()
    records = run(folder, out, config, device, None, progress=False)
    return {"days": [dataclasses.asdict(r) for r in records], "worker": _worker_name(),
            "seconds": time.perf_counter() - start}  # fmt: skip


def _worker_name() -> str:
    from distributed import get_worker

    return str(get_worker().name)


# ------------------------------------------------------------------------------ the batch (client side)
@dataclass
class PlantStatus:
    """What the client knows of one plant while the batch runs."""

    name: str
    days: int
    reconstructed: int = 0
    state: str = "queued"  # queued | reconstructing | chain | done | error
    records: list | None = None
    error: str = ""

    def short(self) -> str:
        if self.state in ("queued", "reconstructing"):
            return f"{self.name} {self.reconstructed}/{self.days} days"
        if self.state == "chain":
            return f"{self.name} registering"
        if self.state == "error":
            return f"{self.name} ERROR"
        ok = sum(r["status"] == "ok" for r in self.records)
        return f"{self.name} done {ok}/{self.days} ok"


def task_key(kind: str, plant: BatchPlant, out: Path, config: RunConfig, date: str | None = None) -> str:
    """The Dask key of a task: readable, and unique to the plant, output folder and settings."""
    tag = fingerprint(str(plant.folder), str(out), config)[:12]
    return "-".join([kind, plant.name, *([date] if date else []), tag])


def run_batch(manifest: Manifest, out: Path, client, config: RunConfig | None = None, device: str | None = None,
              report=print) -> dict:  # fmt: skip
    """Run every plant of ``manifest`` into ``out/<plant>`` on ``client``'s cluster; returns the
    summary (also written to ``out/batch_summary.json``). ``report`` gets one progress line per
    finished task (None: silent)."""
    from distributed import as_completed

    config = config or manifest.config
    out = prepare_output(Path(out).resolve())
    # One batch per output folder. Inside it a plant's folder is held only by its plant task
    # (pipeline.run, pipeline.output_in_use); its day tasks run at once on several workers, so they
    # rely on per-process temporary names and stages.json's lock instead.
    with output_in_use(out):
        resources = task_resources(client)
        status = {p.name: PlantStatus(p.name, len(p.plant.days)) for p in manifest.plants}
        futures = {}  # future -> (plant name, date or None)
        start = time.perf_counter()
        for p in manifest.plants:
            plant_out = prepare_output(out / p.name)
            days = []
            for k, day in enumerate(p.plant.days):
                f = client.submit(reconstruct_task, p.plant, k, plant_out, config, device, resources=resources,
                                  key=task_key("reconstruct", p, plant_out, config, day.date))  # fmt: skip
                futures[f] = (p.name, day.date)
                days.append(f)
            f = client.submit(plant_task, p.folder, plant_out, config, device, *days, resources=resources,
                              key=task_key("plant", p, plant_out, config))  # fmt: skip
            futures[f] = (p.name, None)
        total = len(futures)
        for done, future in enumerate(as_completed(list(futures)), 1):
            name, date = futures[future]
            plant = status[name]
            line = _record(plant, date, future)
            if report:
                report(f"[{done:>{len(str(total))}}/{total}] {line} | " + " · ".join(s.short() for s in status.values()))
        elapsed = time.perf_counter() - start
        summary = summarize(list(status.values()), elapsed, len(client.scheduler_info(n_workers=-1)["workers"]))
        write_json(out / SUMMARY, summary)
        write_batch_traits(out, [p.name for p in manifest.plants])
        return summary


def write_batch_traits(out: Path, plants: list[str]) -> None:
    """OUT/batch_traits.csv: every plant's traits.csv rows (values as written) after a ``plant``
    column, plants in manifest order; plants without traits add no rows."""
    import csv

    from growsplat.traits.series import plant_csv_columns, write_csv

    rows = []
    for name in plants:
        table = Path(out) / name / "traits.csv"
        if table.is_file():
            with open(table, newline="") as f:
                rows += [{"plant": name, **row} for row in csv.DictReader(f)]
    write_csv(Path(out) / TRAITS, rows, ["plant", *plant_csv_columns()])


def _record(plant: PlantStatus, date: str | None, future) -> str:
    """Fold one finished future into its plant's status; the progress line's first part."""
    if future.status == "error":
        error = f"{type(future.exception()).__name__}: {future.exception()}"
        if plant.state != "error":
            plant.state, plant.error = "error", f"{date or 'registration/render'}: {error}"
        return f"{plant.name} {date or 'chain'} FAILED: {error}"
    result = future.result()
    if date is not None:
        plant.reconstructed += 1
        if plant.state == "queued" or plant.state == "reconstructing":
            plant.state = "chain" if plant.reconstructed == plant.days else "reconstructing"
        return f"{plant.name} {date} {result['status']} on {result['worker']} ({result['seconds']:.0f} s)"
    plant.state, plant.records = "done", result["days"]
    return f"{plant.name} registered and rendered on {result['worker']} ({result['seconds']:.0f} s)"


def summarize(plants: list[PlantStatus], elapsed_s: float, workers: int) -> dict:
    """batch_summary.json: one row per plant plus the batch's throughput."""
    rows = []
    for p in plants:
        row = {"plant": p.name, "days": p.days, "status": p.state, "error": p.error or None, "ok": None,
               "failed": None, "psnr_heldout_mean_db": None, "plant_height_last_m": None,
               "leaf_count_last": None}  # fmt: skip
        if p.records is not None:
            psnr = [r["psnr_heldout_db"] for r in p.records if r["psnr_heldout_db"] is not None]
            heights = [r["plant_height_m"] for r in p.records if r["plant_height_m"] is not None]
            leaves = [r["leaf_count"] for r in p.records if r["leaf_count"] is not None]
            row.update(ok=sum(r["status"] == "ok" for r in p.records),
                       failed=[r["date"] for r in p.records if r["status"] != "ok"],
                       psnr_heldout_mean_db=sum(psnr) / len(psnr) if psnr else None,
                       plant_height_last_m=heights[-1] if heights else None,
                       leaf_count_last=leaves[-1] if leaves else None)  # fmt: skip
        rows.append(row)
    plant_days = sum(p.days for p in plants if p.state == "done")
    return {"plants": rows, "workers": workers, "elapsed_s": elapsed_s,
            "plant_days_per_hour": 3600.0 * plant_days / elapsed_s if elapsed_s > 0 else None}  # fmt: skip


def format_summary(summary: dict) -> str:
    """The final table of all plants."""
    fmt = lambda v, spec: "-" if v is None else format(v, spec)  # noqa: E731
    lines = [f"{'plant':<20} {'days':>4} {'ok':>3}  {'PSNR dB':>7} {'height cm':>9} {'leaves':>6}  status"]
    for r in summary["plants"]:
        height = None if r["plant_height_last_m"] is None else 100 * r["plant_height_last_m"]
        state = r["error"] if r["error"] else (f"failed: {', '.join(r['failed'])}" if r["failed"] else r["status"])
        lines.append(f"{r['plant']:<20} {r['days']:>4} {fmt(r['ok'], '3d')}  {fmt(r['psnr_heldout_mean_db'], '7.2f')} "
                     f"{fmt(height, '9.1f')} {fmt(r['leaf_count_last'], '6d')}  {state}")  # fmt: skip
    lines.append(f"{summary['workers']} workers, {summary['elapsed_s']:.0f} s, "
                 f"{fmt(summary['plant_days_per_hour'], '.1f')} plant-days per hour")  # fmt: skip
    return "\n".join(lines)


def exit_code(summary: dict) -> int:
    """0: every day of every plant ok; 3: some day failed (as ``growsplat run``); 1: a plant errored."""
    rows = summary["plants"]
    if any(r["status"] != "done" for r in rows):
        return 1
    return 0 if all(not r["failed"] for r in rows) else 3


def connect(scheduler: str, workers: int | None, device: str | None, dashboard_address: str = ":8787"):
    """(client, cluster or None, device for the tasks): a local cluster sized to this machine for
    ``scheduler`` 'local', else a client of the running scheduler at that address."""
    from distributed import Client

    if scheduler == "local":
        gpus = local_gpus(device)
        cluster = start_local_cluster(worker_specs(gpus, os.cpu_count() or 1, workers), dashboard_address)
        return Client(cluster), cluster, ("cuda" if gpus else "cpu")
    if "://" not in scheduler:
        raise ValueError(f"--scheduler {scheduler!r}: give 'local' or a scheduler address such as tcp://HOST:8786")
    try:
        client = Client(scheduler, timeout=30)
    except OSError as e:
        raise ValueError(f"--scheduler {scheduler}: cannot reach the Dask scheduler ({e}); is it running?") from e
    print(f"waiting for {workers or 1} worker(s) to join {scheduler} ...", file=sys.stderr)
    client.wait_for_workers(workers or 1)
    return client, None, device
