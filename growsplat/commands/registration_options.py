"""The registration options that ``growsplat align`` and ``growsplat register`` share."""

from __future__ import annotations

from growsplat.register.methods import FINE_METHODS, LEVELLING


def add_registration_arguments(p, up_help: str, default_level: str = next(iter(LEVELLING))) -> None:
    """--up, --fine, --level (default ``default_level``), --features, --device, --seed."""
    p.add_argument("--up", type=float, nargs=3, default=(0.0, 0.0, 1.0), metavar=("X", "Y", "Z"), help=up_help)
    p.add_argument("--fine", choices=tuple(FINE_METHODS), default=next(iter(FINE_METHODS)),
                   help="fine step: " + "; ".join(f"{k}: {v}" for k, v in FINE_METHODS.items()))
    p.add_argument("--level", choices=tuple(LEVELLING), default=default_level,
                   help=f"where the upright motion comes from (default {default_level}): "
                        + "; ".join(f"{k}: {v}" for k, v in LEVELLING.items()))
    p.add_argument("--features", action="store_true",
                   help="add Open3D's FPFH + RANSAC / FGR answers to the coarse hypotheses (off: measured no gain "
                        "on the synthetic plants and seed-dependent answers on real maize, BENCHMARKS.md)")
    p.add_argument("--device", choices=("cpu", "cuda"), default=None, help="default: cuda when available, else cpu")
    p.add_argument("--seed", type=int, default=0, help="seed of the RANSAC hypotheses (with --features)")


def pair_config(args):
    """The PairConfig of the parsed options."""
    from growsplat.register.coarse import CoarseConfig
    from growsplat.register.pair import PairConfig

    return PairConfig(coarse=CoarseConfig(up=tuple(args.up), use_features=args.features), fine=args.fine,
                      level=args.level)
