"""Batch throughput: `growsplat batch` against a loop of `growsplat run`, and multi-GPU scaling.

Profiles (each flag overrides them):
- ``throughput`` (issue 7): 4 synthetic plants x 3 days; variants ``loop`` (one `growsplat run`
  process per plant, one after another, as a shell loop would; ``loop:omp1`` the same with
  OMP_NUM_THREADS=1, the thread count batch gives a CPU worker), ``batch`` (growsplat batch's
  default: two workers per GPU, which overlap one plant's CPU stages with another's training, or
  one per CPU core) and ``batch:N`` (N workers).
- ``scaling`` (issue 8): 8 plants x 5 days at 1024 x 768 px (15 cameras), ``batch:1``, ``batch:2``,
  ``batch:all``: one worker per GPU on the first 1, 2 and all GPUs of the machine.

Each variant runs into a fresh output folder and is timed from the command's start to its exit
(process start-up, Warp/CUDA start and dataset validation included); plant-days per hour =
3600 x plant-days / wall seconds. GPU utilisation and memory come from ``nvidia-smi`` sampled every
0.5 s during the variant (per GPU), CPU utilisation from psutil. A warm-up run first fills Warp's
kernel cache, so no variant pays the kernel compile. Results accumulate in WORK/results-PROFILE.json
(variants can be run in separate calls on one machine; the plants are generated once) and the
whole table is written to OUT/bench_batch_PROFILE.{json,md}.

    .venv/bin/python tools/bench_batch.py --profile throughput --device cpu --out /tmp/bench_batch
    python3 tools/bench_batch.py --profile throughput --device cuda --out $OUT
    python3 tools/bench_batch.py --profile scaling --device cuda --variants batch:1 --out $OUT
    python3 tools/bench_batch.py --profile scaling --device cuda --variants batch:2 batch:all --out $OUT
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import threading
import time
from dataclasses import asdict, dataclass
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from growsplat.batch import default_workers  # noqa: E402
from growsplat.io.atomic import write_json, write_text  # noqa: E402


@dataclass(frozen=True)
class Profile:
    """A benchmark's plants [count x days], image size [px], training and orbit settings, variants."""

    plants: int
    days: int
    width_px: int
    height_px: int
    iterations: int
    cap_max: int
    orbit_frames: int
    orbit_px: tuple[int, int]
    variants: tuple[str, ...]


# CPU sizes keep a variant to a few minutes on two cores. The CUDA trainings are short (500 and 300
# iterations instead of 7000) so that each variant, 40 plant-days on one GPU included, fits one
# 10-minute device call; the figures are the batch's gain over the loop and across GPUs.
PROFILES = {
    ("throughput", "cpu"): Profile(4, 3, 320, 256, 300, 3000, 8, (96, 64), ("loop", "loop:omp1", "batch:1", "batch")),
    ("throughput", "cuda"): Profile(4, 3, 640, 512, 500, 100_000, 36, (320, 240), ("loop", "batch:1", "batch")),
    ("scaling", "cpu"): Profile(8, 5, 320, 256, 100, 3000, 4, (64, 48), ("batch:1", "batch:2")),
    ("scaling", "cuda"): Profile(8, 5, 1024, 768, 300, 200_000, 36, (320, 240), ("batch:1", "batch:2", "batch:all")),
}


class Sampler:
    """nvidia-smi (every 0.5 s, per GPU) and psutil CPU samples while a variant runs."""

    def __init__(self, log: Path):
        self.log, self.proc, self.file, self.cpu, self._stop = log, None, None, [], threading.Event()
        self._thread = threading.Thread(target=self._sample_cpu, daemon=True)

    def __enter__(self):
        if shutil.which("nvidia-smi"):
            query = "--query-gpu=index,utilization.gpu,memory.used"
            self.file = open(self.log, "w")
            self.proc = subprocess.Popen(["nvidia-smi", query, "--format=csv,noheader,nounits", "-lms", "500"],
                                         stdout=self.file, stderr=subprocess.DEVNULL)  # fmt: skip
        self._thread.start()
        return self

    def _sample_cpu(self):
        import psutil

        psutil.cpu_percent()
        while not self._stop.wait(0.5):
            self.cpu.append(psutil.cpu_percent())

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        if self.proc is not None:
            self.proc.terminate()
            self.proc.wait()
            self.file.close()

    def summary(self) -> dict:
        gpus: dict[str, dict[str, list[float]]] = {}
        if self.proc is not None:
            for line in self.log.read_text().splitlines():
                parts = [p.strip() for p in line.split(",")]
                if len(parts) == 3 and all(p.replace(".", "").isdigit() for p in parts):
                    g = gpus.setdefault(parts[0], {"util": [], "mem": []})
                    g["util"].append(float(parts[1]))
                    g["mem"].append(float(parts[2]))
        return {
            "gpu_util_mean_pct": {i: round(sum(g["util"]) / len(g["util"]), 1) for i, g in gpus.items()},
            "gpu_busy_fraction": {i: round(sum(u > 0 for u in g["util"]) / len(g["util"]), 3) for i, g in gpus.items()},
            "gpu_mem_max_mib": {i: max(g["mem"]) for i, g in gpus.items()},
            "cpu_util_mean_pct": round(sum(self.cpu) / len(self.cpu), 1) if self.cpu else None,
        }


def settings(p: Profile) -> list[str]:
    values = {"recon.iterations": p.iterations, "recon.cap_max": p.cap_max, "orbit.frames": p.orbit_frames,
              "orbit.width_px": p.orbit_px[0], "orbit.height_px": p.orbit_px[1]}  # fmt: skip
    return [a for k, v in values.items() for a in ("--set", f"{k}={v}")]


def cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "growsplat.cli", *args]


def make_plants(root: Path, p: Profile, device: str, seed: int) -> list[Path]:
    """The profile's synthetic plants (seeds seed, seed+1, ...), generated unless already there."""
    from growsplat.synthetic import generate

    folders = []
    for i in range(p.plants):
        folder = root / f"plant{i:02d}"
        if not (folder / "ground_truth.json").is_file():
            print(f"generating {folder} ({p.days} days, {p.width_px}x{p.height_px} px)", flush=True)
            generate(folder, p.days, p.width_px, p.height_px, seed + i, device, overwrite=folder.exists())
        folders.append(folder)
    return folders


def warm_up(work: Path, device: str) -> None:
    """One tiny 2-day run: compiles every Warp module of the pipeline into the kernel cache (again
    whenever the code changed)."""
    from growsplat.stages import fingerprint
    from growsplat.synthetic import generate

    root = Path(__file__).resolve().parents[1]
    code = fingerprint(sorted([*root.glob("growsplat/**/*.py"), *root.glob("kernels/*.py")]))
    marker = work / "warm" / f"done-{device}-{code}"
    if marker.is_file():
        return
    plant = generate(work / "warm" / "plant", 2, 320, 256, 99, device, overwrite=(work / "warm" / "plant").exists())
    tiny = ["--set", "recon.iterations=20", "--set", "recon.cap_max=3000", "--set", "orbit.frames=2", "--set", "orbit.width_px=32",
            "--set", "orbit.height_px=24"]  # fmt: skip
    subprocess.run(cli("run", str(plant), "--out", str(work / "warm" / "out"), "--device", device, "--quiet", *tiny),
                   check=True, stdout=subprocess.DEVNULL)  # fmt: skip
    marker.write_text("ok")


def gpu_count() -> int:
    import torch

    return torch.cuda.device_count() if torch.cuda.is_available() else 0


def run_variant(name: str, plants: list[Path], p: Profile, work: Path, device: str) -> dict:
    """Time one variant; its outputs go to WORK/out/NAME."""
    out = work / "out" / name.replace(":", "-")
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    log = work / "logs" / f"{name.replace(':', '-')}.log"
    log.parent.mkdir(exist_ok=True)
    workers, env = 1, dict(os.environ)
    if name.startswith("loop"):
        if name == "loop:omp1":
            env["OMP_NUM_THREADS"] = "1"
        commands = [cli("run", str(pl), "--out", str(out / pl.name), "--device", device, "--quiet", *settings(p))
                    for pl in plants]  # fmt: skip
    else:
        manifest = work / "manifest.toml"
        manifest.write_text("plants = [" + ", ".join(json.dumps(str(pl)) for pl in plants) + "]\n")
        count = name.partition(":")[2]
        gpus = [str(i) for i in range(gpu_count() if device == "cuda" else 0)]
        workers = int(count) if count not in ("", "all") else len(gpus) or os.cpu_count()
        if not count:
            workers = default_workers(gpus, os.cpu_count() or 1)
        extra = ["--workers", str(workers)] if count else []
        commands = [cli("batch", str(manifest), "--out", str(out), "--device", device, *extra, *settings(p))]
    print(f"{name}: {len(plants)} plants x {p.days} days ...", flush=True)
    codes = []
    with open(log, "w") as f, Sampler(work / "logs" / "nvidia-smi.csv") as sampler:
        start = time.perf_counter()
        for c in commands:
            f.write("$ " + " ".join(c) + "\n")
            f.flush()
            codes.append(subprocess.run(c, stdout=f, stderr=subprocess.STDOUT, env=env).returncode)
        wall = time.perf_counter() - start
    plant_days = len(plants) * p.days
    result = {"variant": name, "workers": workers, "exit_codes": codes, "wall_s": round(wall, 1),
              "plant_days": plant_days, "plant_days_per_hour": round(3600 * plant_days / wall, 1),
              **sampler.summary(), "log": str(log)}  # fmt: skip
    print(f"  {result['wall_s']} s, {result['plant_days_per_hour']} plant-days/h, "
          f"GPU util {result['gpu_util_mean_pct'] or '-'} %, exit {codes}", flush=True)  # fmt: skip
    return result


def identical_days(a: Path, b: Path) -> int:
    """Plant-days whose splats.ply is byte-identical in two variants' outputs."""
    return sum(1 for f in a.glob("*/*/splats.ply")
               if (b / f.relative_to(a)).is_file() and (b / f.relative_to(a)).read_bytes() == f.read_bytes())  # fmt: skip


def report(results: dict, meta: dict) -> str:
    order = {v: i for i, v in enumerate(meta["variants"])}
    rows = sorted(results.values(), key=lambda r: order.get(r["variant"], len(order)))
    loop = results.get("loop")
    one = results.get("batch:1")
    lines = [f"{meta['profile']}: {meta['plants']} plants x {meta['days']} days, {meta['width_px']}x{meta['height_px']} px, "
             f"{meta['iterations']} iterations, device {meta['device']} ({meta['gpus']} GPUs, {meta['cpus']} CPU cores)",
             "", "| variant | workers | wall s | plant-days/h | vs loop | scaling efficiency | GPU util % (per GPU) "
             "| GPU busy | GPU mem MiB | CPU util % | exit |", "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]  # fmt: skip
    for r in rows:
        speed = f"{r['plant_days_per_hour'] / loop['plant_days_per_hour']:.2f}x" if loop else "-"
        eff = (f"{r['plant_days_per_hour'] / (r['workers'] * one['plant_days_per_hour']):.2f}"
               if one and r["variant"].startswith("batch") else "-")  # fmt: skip
        fmt = lambda d: " / ".join(f"{v}" for v in d.values()) or "-"  # noqa: E731
        lines.append(f"| {r['variant']} | {r['workers']} | {r['wall_s']} | {r['plant_days_per_hour']} | "
                     f"{speed} | {eff} | {fmt(r['gpu_util_mean_pct'])} | {fmt(r['gpu_busy_fraction'])} | "
                     f"{fmt(r['gpu_mem_max_mib'])} | {r['cpu_util_mean_pct']} | {r['exit_codes']} |")  # fmt: skip
    for r in rows:
        if "identical_to_loop" in r:
            lines.append(f"\n{r['variant']}: {r['identical_to_loop']} of {r['plant_days']} plant-days' splats.ply "
                         "byte-identical to the loop's")  # fmt: skip
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", choices=("throughput", "scaling"), default="throughput")
    ap.add_argument("--device", default="cpu", choices=("cpu", "cuda"))
    ap.add_argument("--variants", nargs="*", default=None, help="loop, batch, batch:N, batch:all")
    ap.add_argument("--plants", type=int)
    ap.add_argument("--days", type=int)
    ap.add_argument("--res", type=int, nargs=2, metavar=("W", "H"))
    ap.add_argument("--iterations", type=int)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--work", type=Path, default=Path("/tmp/growsplat-bench-batch"), help="plants, outputs, logs")
    ap.add_argument("--out", type=Path, required=True, help="folder for bench_batch_PROFILE.json and .md")
    args = ap.parse_args(argv)

    base = PROFILES[(args.profile, args.device)]
    changes = {k: v for k, v in {"plants": args.plants, "days": args.days, "iterations": args.iterations,
                                 "variants": tuple(args.variants) if args.variants else None}.items() if v}  # fmt: skip
    if args.res:
        changes.update(width_px=args.res[0], height_px=args.res[1])
    p = Profile(**{**asdict(base), **changes})
    meta = {"profile": args.profile, "device": args.device, **asdict(p), "gpus": gpu_count(),
            "cpus": os.cpu_count(), "host": platform.node(), "date": time.strftime("%Y-%m-%d")}  # fmt: skip
    work = args.work / f"{args.profile}-{p.plants}x{p.days}-{p.width_px}x{p.height_px}"
    work.mkdir(parents=True, exist_ok=True)
    store = work / f"results-{args.profile}.json"
    saved = json.loads(store.read_text()) if store.is_file() else {}
    results = saved.get("results", {}) if saved.get("meta", {}).get("iterations") == p.iterations else {}

    plants = make_plants(work / "plants", p, args.device, args.seed)
    warm_up(args.work, args.device)
    args.out.mkdir(parents=True, exist_ok=True)
    for name in p.variants:
        results[name] = run_variant(name, plants, p, work, args.device)
        if not name.startswith("loop") and (work / "out" / "loop").is_dir():
            results[name]["identical_to_loop"] = identical_days(work / "out" / name.replace(":", "-"), work / "out" / "loop")
        write_json(store, {"meta": meta, "results": results})
        write_json(args.out / f"bench_batch_{args.profile}.json", {"meta": meta, "results": results})
        write_text(args.out / f"bench_batch_{args.profile}.md", report(results, meta))
    print("\n" + report(results, meta))
    return 0 if all(c == 0 for r in results.values() for c in r["exit_codes"]) else 1


if __name__ == "__main__":
    sys.exit(main())
