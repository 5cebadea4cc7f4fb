"""growsplat render SPLATS.ply --camera CAM.json --out IMG.png: a still image of a splat PLY."""

from __future__ import annotations

import sys
from pathlib import Path


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "render",
        help="render a splat PLY through a camera JSON into a PNG",
        description="Render Gaussian splats (INRIA PLY layout: x y z, f_dc_*, f_rest_*, opacity as logit, "
        "scale_* as log, rot_0..3 as w x y z) through a pinhole camera JSON {width, height, fx, fy, cx, cy, "
        "world_to_camera (4 x 4 row-major, OpenCV axes), optional background [r, g, b] in 0..1}. "
        "SH colours are evaluated for the view direction of each Gaussian.",
    )
    p.add_argument("splats", type=Path, help="splat PLY (INRIA 3DGS layout)")
    p.add_argument("--camera", type=Path, required=True, help="camera JSON (see description)")
    p.add_argument("--out", type=Path, required=True, help="output image (PNG)")
    p.add_argument("--device", choices=("cpu", "cuda"), default=None, help="default: cuda when available, else cpu")
    p.add_argument(
        "--background",
        type=float,
        nargs=3,
        metavar=("R", "G", "B"),
        default=None,
        help="background colour in 0..1 (default: the camera JSON's, else black)",
    )
    p.add_argument("--sh-degree", type=int, default=None, help="SH degrees to evaluate (default: all in the file)")
    p.set_defaults(func=run)


def run(args) -> int:
    import torch

    from growsplat.io.camera_json import CameraJsonError, read_camera_json
    from growsplat.io.images import write_image
    from growsplat.io.splat_ply import SplatPlyError, read_splat_ply
    from growsplat.raster import rasterize
    from growsplat.warp_runtime import default_device

    device = torch.device(args.device) if args.device else default_device()
    if args.background is not None and not all(0.0 <= v <= 1.0 for v in args.background):
        print(f"render: --background values must be in 0..1, got {args.background}", file=sys.stderr)
        return 1
    try:
        camera, json_background = read_camera_json(args.camera)
        splats = read_splat_ply(args.splats, device)
    except (CameraJsonError, SplatPlyError) as error:
        print(error, file=sys.stderr)
        return 1
    if args.sh_degree is not None and not 0 <= args.sh_degree <= splats.sh_degree:
        print(f"render: --sh-degree must be in 0..{splats.sh_degree} for {args.splats}", file=sys.stderr)
        return 1
    background = args.background or json_background or (0.0, 0.0, 0.0)
    with torch.no_grad():
        out = rasterize(splats, camera, background=background, sh_degree=args.sh_degree)
    image = (out.rgb.clamp(0.0, 1.0) * 255.0).round().to(torch.uint8).cpu().numpy()
    write_image(args.out, image)
    visible = int((out.radii > 0).sum())
    print(f"{args.out}: {camera.width}x{camera.height} px, {visible} of {len(splats)} Gaussians visible ({device.type})")
    return 0
