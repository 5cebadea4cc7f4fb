"""The ``growsplat`` command line: one sub-command per verb, each in growsplat/commands/<verb>.py (see MODULES)."""

from __future__ import annotations

import argparse
import importlib
import sys

from growsplat import __version__

COMMANDS = ("validate", "export", "import", "synth", "render", "align", "track", "register", "traits", "reconstruct",
            "run", "interpolate", "demo", "batch")
# A verb whose name is a Python keyword lives in another module of growsplat/commands.
MODULES = {"import": "import_data"}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="growsplat",
        description="Temporal digital twins of growing plants: splats per day, registered into one world frame.",
    )
    parser.add_argument("--version", action="version", version=f"growsplat {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(f"growsplat.commands.{MODULES.get(name, name)}").add_parser(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not hasattr(args, "func"):
        parser.print_help()
        return 1
    # One check for every verb's --device (batch places its own workers on GPUs).
    if getattr(args, "device", None) and args.command != "batch":
        from growsplat.warp_runtime import DeviceError, resolve_device

        try:
            resolve_device(args.device)
        except DeviceError as e:
            print(f"growsplat {args.command}: {e}", file=sys.stderr)
            return 1
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
