"""The same synthetic plants captured ideal, as a real rig captures them, and badly (issue 16).

For each seed and realism preset (growsplat.synthetic.realism: none, real, hard) one plant folder is
generated; `growsplat run` (growsplat.pipeline.run) then runs on it with and without the per-image
lighting factor (recon.lighting). Reported per run, against the generator's ground truth: held-out
masked PSNR / SSIM of every day (the rig's held-out cameras, compared with that day's own images, so
with their noise and exposure) and the exposure-matched masked PSNR (recon.evaluate: what the splats
can know of a held-out camera whose exposure they never saw), each registered pair's rotation and translation error (% of the
true plant height; a pair off by more than 2 deg or 2 % is wrong), each growth field's mean end-point
error (% of the height), and each day's leaf count and total leaf area
(growsplat.commands.demo.compare_with_truth).

    .venv/bin/python tools/eval_realism.py --seeds 7 21 --levels none real hard --days 4 --res 640 512 \\
        --iterations 600 --cap 5000 --work /tmp/w/realism --out /tmp/w/realism.json

Runs resume (the pipeline's stages), so a killed evaluation continues where it stopped.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from growsplat.commands.demo import compare_with_truth  # noqa: E402
from growsplat.config import apply_overrides  # noqa: E402
from growsplat.pipeline import RunConfig, run  # noqa: E402
from growsplat.synthetic import SyntheticConfig, generate  # noqa: E402
from growsplat.synthetic.realism import REALISM  # noqa: E402

WRONG_DEG, WRONG_PCT = 2.0, 2.0


def plant_folder(seed: int, level: str, args: argparse.Namespace) -> Path:
    folder = args.work / "plants" / f"seed{seed}_{level}"
    if not (folder / "ground_truth.json").is_file():
        width, height = args.res
        generate(folder, args.days, width, height, seed, args.device, SyntheticConfig(realism=REALISM[level]),
                 overwrite=folder.exists(), progress=True)  # fmt: skip
    return folder


def evaluate(seed: int, level: str, lighting: bool, args: argparse.Namespace) -> dict:
    plant = plant_folder(seed, level, args)
    out = args.work / "runs" / f"seed{seed}_{level}_{'light' if lighting else 'nolight'}"
    config = apply_overrides(RunConfig(), {
        "recon": {"iterations": args.iterations, "cap_max": args.cap, "lighting": lighting,
                  "photo_background_band_px": args.photo_background},
        "orbit": {"frames": 3, "width_px": 64, "height_px": 48},
    })  # fmt: skip
    records = run(plant, out, config, args.device, None, progress=False)
    figures = compare_with_truth(plant, out, records, interpolation=False)
    heldout = []
    for r in records:
        metrics = out / r.date / "metrics.json"
        if metrics.is_file():
            means = {k: v for k, v in json.loads(metrics.read_text()).get("heldout", {}).items() if k != "views"}
            heldout.append({"date": r.date, **means})
    return {"seed": seed, "level": level, "lighting": lighting, "status": [r.status for r in records],
            "heldout": heldout, **figures}


def summary(rows: list[dict]) -> dict:
    """Per (level, lighting): mean held-out PSNR / SSIM, registration (worst right pair, wrong passed,
    refused), mean growth error, exact leaf counts and mean absolute leaf-area error."""
    out = {}
    for level in dict.fromkeys(r["level"] for r in rows):
        for lighting in (True, False):
            group = [r for r in rows if r["level"] == level and r["lighting"] == lighting]
            if not group:
                continue
            pairs = [p for r in group for p in r["registration"]]
            passed = [p for p in pairs if p["ok"]]
            wrong = [p for p in passed if p["rotation_deg"] > WRONG_DEG or p["translation_pct"] > WRONG_PCT]
            right = [p for p in passed if p not in wrong]
            traits = [t for r in group for t in r["traits"]]
            heldout = [h for r in group for h in r["heldout"]]

            def mean(key: str) -> float | None:
                values = [h[key] for h in heldout if key in h]  # runs trained before a figure existed lack it
                return float(np.mean(values)) if values else None

            out[f"{level}, lighting {'on' if lighting else 'off'}"] = {
                "heldout_psnr_masked_db": mean("psnr_masked"),
                "heldout_psnr_masked_exposure_db": mean("psnr_masked_exposure"),
                "heldout_ssim_masked": mean("ssim_masked"),
                "pairs": len(pairs), "passed": len(passed), "wrong_passed": len(wrong),
                "worst_right_deg": max((p["rotation_deg"] for p in right), default=None),
                "worst_right_pct": max((p["translation_pct"] for p in right), default=None),
                "growth_epe_pct_mean": float(np.mean([g["epe_pct"] for r in group for g in r["growth"]]))
                if any(r["growth"] for r in group) else None,
                "leaf_count_exact": float(np.mean([t["leaf_count"] == t["true_leaf_count"] for t in traits]))
                if traits else None,
                "leaf_area_error_pct": float(np.mean([abs(t["leaf_area_cm2"] / t["true_leaf_area_cm2"] - 1) * 100
                                                      for t in traits])) if traits else None,
            }  # fmt: skip
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[7, 21])
    parser.add_argument("--levels", nargs="+", choices=tuple(REALISM), default=list(REALISM))
    parser.add_argument("--lighting", choices=("both", "on", "off"), default="both")
    parser.add_argument("--days", type=int, default=4)
    parser.add_argument("--res", type=int, nargs=2, default=(640, 512), metavar=("W", "H"))
    parser.add_argument("--iterations", type=int, default=600, help="training steps a day")
    parser.add_argument("--cap", type=int, default=5000, help="Gaussian cap")
    parser.add_argument("--photo-background", type=int, metavar="PX",
                        help="train and score over each photo's background (recon.photo_background_band_px)")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--work", type=Path, default=Path("/tmp/growsplat_eval_realism"))
    parser.add_argument("--out", type=Path, required=True, help="JSON of every run and the summary")
    args = parser.parse_args()
    lightings = {"both": (True, False), "on": (True,), "off": (False,)}[args.lighting]
    rows = []
    for seed in args.seeds:
        for level in args.levels:
            for lighting in lightings:
                rows.append(evaluate(seed, level, lighting, args))
                args.out.write_text(json.dumps({"runs": rows, "summary": summary(rows)}, indent=1))
    for name, s in summary(rows).items():
        print(name, json.dumps(s))


if __name__ == "__main__":
    main()
