"""growsplat batch MANIFEST --out OUT: many plants on Dask distributed (this machine or a cluster)."""

from __future__ import annotations

import argparse
import sys
import textwrap
from pathlib import Path

from growsplat.commands.run import add_run_arguments, config_from_args

MANIFEST_EXAMPLE = """\
plants = ["plants/P*", "/data/npec/P0042"]   # folders or globs, relative to the manifest
image_scale = 0.5                            # top-level settings before the first [section]
[recon]
iterations = 7000"""


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "batch",
        help="run many plants on a Dask cluster (this machine, a multi-GPU box or a cluster)",
        description=textwrap.fill("Runs `growsplat run` on every plant of MANIFEST as a Dask task graph: one "
        "reconstruction task per (plant, day) (one GPU each where the workers have GPUs), then per "
        "plant the registration chain, renders and traits, then a table of all plants (OUT/batch_summary.json) "
        "and one of their traits (OUT/batch_traits.csv). "
        "Each plant's outputs go to OUT/<plant folder name>/, identical to `growsplat run`'s; a rerun "
        "skips finished stages. MANIFEST (TOML or YAML) lists the plants and the settings shared by "
        "all (the sections of --config), for example:", 96) + "\n\n" + MANIFEST_EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("manifest", type=Path, help="TOML or YAML file: plants = [folders or globs] and shared settings")
    p.add_argument("--out", type=Path, required=True, help="output folder: one sub-folder per plant (reused to resume)")
    p.add_argument("--scheduler", default="local",
                   help="'local' (default): start a cluster on this machine, two workers per GPU (one where the "
                   "machine has fewer than 8 CPU cores per GPU; one per CPU core without GPUs); or the address "
                   "of a running Dask scheduler, e.g. tcp://HOST:8786 "
                   "(dask-jobqueue, `dask scheduler` + `dask worker --resources GPU=1`, ...)")  # fmt: skip
    p.add_argument("--workers", type=int, default=None,
                   help="local: number of worker processes (spread over the GPUs in order); "
                   "a running scheduler: wait until this many workers joined")  # fmt: skip
    p.add_argument("--dashboard-address", default=":8787", help="local: where the Dask dashboard listens")
    add_run_arguments(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from growsplat.batch import ManifestError, connect, exit_code, format_summary, load_manifest, run_batch
    from growsplat.pipeline import OutputError
    from growsplat.recon.config import profile_note

    if args.rerun:
        print("growsplat batch: --rerun is not available for a batch (each plant runs on another worker); "
              "record one plant with `growsplat run PLANT --out OUT/<plant> --rerun ...` (it resumes the batch's "
              "outputs)", file=sys.stderr)  # fmt: skip
        return 1
    try:
        manifest = load_manifest(args.manifest)
        config = config_from_args(args, base=manifest.config)
    except (ManifestError, ValueError, OSError) as e:
        print(f"growsplat batch: {e}", file=sys.stderr)
        return 1
    print(f"{manifest.path}: {len(manifest.plants)} plants, {sum(len(p.plant.days) for p in manifest.plants)} "
          f"plant-days")  # fmt: skip
    try:
        client, cluster, device = connect(args.scheduler, args.workers, args.device, args.dashboard_address)
    except (ValueError, OSError) as e:
        print(f"growsplat batch: {e}", file=sys.stderr)
        return 1
    try:
        workers = client.scheduler_info(n_workers=-1)["workers"]
        names = ", ".join(sorted(str(w.get("name")) for w in workers.values()))
        print(f"Dask scheduler {client.scheduler.address}, {len(workers)} workers ({names})")
        print(f"dashboard: {client.dashboard_link}", flush=True)
        if note := profile_note(config.recon, device or "cuda"):
            print(note, flush=True)
        summary = run_batch(manifest, args.out, client, config, device,
                            report=None if args.quiet else lambda line: print(line, flush=True))  # fmt: skip
    except OutputError as e:
        print(f"growsplat batch: {e}", file=sys.stderr)
        return 1
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    print("\n" + format_summary(summary))
    print(f"\nresults in {args.out}/<plant>/ (as `growsplat run` writes them); tables in {args.out}/batch_summary.json "
          f"and {args.out}/batch_traits.csv")  # fmt: skip
    return exit_code(summary)
