"""Launch helpers of the Gaussian-splat rasterizer: torch tensors in, torch tensors out.

Every buffer is a torch tensor on the inputs' device (so torch's allocator and memory statistics see
it) handed to Warp with ``wp.from_torch``; on CUDA the kernels run on torch's current stream. The one
host synchronisation per forward pass is reading the number of tile intersections, which sizes the
sort buffers. The kernels themselves live in raster_project, raster_composite and raster_backward.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass

import numpy as np
import torch
import warp as wp

from growsplat.camera import PinholeCamera
from growsplat.kernels import raster_backward, raster_composite, raster_project
from growsplat.kernels.threads import over_chunks
from growsplat.warp_runtime import init, warp_device

init()

TILE = int(raster_composite.TILE)
TILE_PIXELS = int(raster_composite.TILE_PIXELS)
NEAR_M = 0.01  # near plane [m]: Gaussians with camera depth z <= NEAR_M are culled
# Tiles a CPU chunk of the forward composite takes at least (a chunk's start costs ~0.1 ms).
MIN_CHUNK_TILES = 8
FOV_CLAMP = 1.3  # the Jacobian is evaluated at x/z, y/z clamped to 1.3 x the image's half field of view


@dataclass(frozen=True)
class View:
    """A PinholeCamera with what the kernels derive from it (the image spans [-0.5, W - 0.5] x [-0.5, H - 0.5])."""

    camera: PinholeCamera
    tiles_x: int
    tiles_y: int

    @classmethod
    def of(cls, camera: PinholeCamera) -> "View":
        return cls(camera, tiles_x=-(-int(camera.width) // TILE), tiles_y=-(-int(camera.height) // TILE))

    @property
    def width(self) -> int:
        return int(self.camera.width)

    @property
    def height(self) -> int:
        return int(self.camera.height)

    @property
    def num_tiles(self) -> int:
        return self.tiles_x * self.tiles_y

    def projection_args(self) -> list:
        """The camera arguments of raster_project.project_gaussians, in order."""
        cam = self.camera
        T = np.asarray(cam.T_cam_world, dtype=np.float32)
        # The Jacobian's x/z, y/z stay within the image edges widened by 0.3 x the half field of view.
        margin_x = (FOV_CLAMP - 1.0) * 0.5 * cam.width / cam.fx
        margin_y = (FOV_CLAMP - 1.0) * 0.5 * cam.height / cam.fy
        return [
            wp.mat33(T[:3, :3]),
            wp.vec3(*T[:3, 3]),
            float(cam.fx),
            float(cam.fy),
            float(cam.cx),
            float(cam.cy),
            -(cam.cx + 0.5) / cam.fx - margin_x,
            (cam.width - 0.5 - cam.cx) / cam.fx + margin_x,
            -(cam.cy + 0.5) / cam.fy - margin_y,
            (cam.height - 0.5 - cam.cy) / cam.fy + margin_y,
            NEAR_M,
        ]

    @staticmethod
    def projection_adjoint_args() -> list:
        """Zero adjoints of the camera arguments (explicit values: Warp's default for None is slow to build)."""
        return [wp.mat33(), wp.vec3(), *([0.0] * 9)]

    def centre(self) -> wp.vec3:
        """Camera centre in world coordinates [m]."""
        return wp.vec3(*np.asarray(self.camera.centre_world, dtype=np.float32))


@dataclass
class Bins:
    """Sorted tile lists: ids[ranges[t, 0]:ranges[t, 1]] are tile t's Gaussians, front to back."""

    ids: torch.Tensor  # (2 * count,) int32; the first count entries are the sorted list
    ranges: torch.Tensor  # (tiles, 2) int32
    radii: torch.Tensor  # (N,) int32 pixel radius, 0 where culled
    count: int  # number of (tile, Gaussian) intersections


@contextlib.contextmanager
def on_torch_stream(device: torch.device):
    """Run the enclosed Warp launches on torch's current stream of ``device`` (no-op on CPU)."""
    if device.type == "cuda":
        with wp.ScopedStream(wp.stream_from_torch(torch.cuda.current_stream(device))):
            yield
    else:
        yield


def _wp(tensor: torch.Tensor, dtype):
    """A kernel argument viewing ``tensor``: a bare array descriptor, which launches faster than a wp.array.

    It does not keep the tensor alive; on CUDA that is safe because torch only hands freed memory to
    later work on the same stream, i.e. after the kernel.
    """
    return wp.from_torch(tensor.detach().contiguous(), dtype=dtype, return_ctype=True)


def _array(tensor: torch.Tensor, dtype) -> wp.array:
    """A wp.array viewing ``tensor``, for wp.utils functions and struct fields."""
    return wp.from_torch(tensor.detach().contiguous(), dtype=dtype)


# dtypes of project_gaussians' arrays: (means, quats, log_scales, logit_opacities) -> (means2d, conics, depths, opacities)
_PROJECT_IN = (wp.vec3, wp.vec4, wp.vec3, wp.float32)
_PROJECT_OUT = (wp.vec2, wp.vec3, wp.float32, wp.float32)


def _wrap(tensors, dtypes) -> list:
    return [_wp(t, d) for t, d in zip(tensors, dtypes, strict=True)]


def project(means, quats, log_scales, logit_opacities, view: View):
    """(means2d (N, 2) [px], conics (N, 3), depths (N,) [m], opacities (N,)); see project_gaussians."""
    n = means.shape[0]
    outputs = [torch.empty(n, *shape, device=means.device) for shape in ((2,), (3,), (), ())]
    with on_torch_stream(means.device):
        wp.launch(
            raster_project.project_gaussians,
            dim=n,
            inputs=[*_wrap((means, quats, log_scales, logit_opacities), _PROJECT_IN), *view.projection_args()],
            outputs=_wrap(outputs, _PROJECT_OUT),
            device=warp_device(means.device),
        )
    return tuple(outputs)


def project_backward(inputs, outputs, grad_outputs, view: View):
    """Gradients of (means, quats, log_scales, logit_opacities) from those of project()'s outputs."""
    device = inputs[0].device
    grads = [torch.zeros_like(t) for t in inputs]
    with on_torch_stream(device):
        wp.launch(
            raster_project.project_gaussians,
            dim=inputs[0].shape[0],
            inputs=[*_wrap(inputs, _PROJECT_IN), *view.projection_args()],
            outputs=_wrap(outputs, _PROJECT_OUT),
            adj_inputs=[*_wrap(grads, _PROJECT_IN), *view.projection_adjoint_args()],
            adj_outputs=_wrap(grad_outputs, _PROJECT_OUT),
            adjoint=True,
            device=warp_device(device),
        )
    return grads


def _sh_inputs(means, sh_dc, sh_rest, num_rest: int, view: View) -> list:
    return [
        _wp(means, wp.vec3),
        _wp(sh_dc, wp.vec3),
        _wp(sh_rest, wp.vec3),
        num_rest,
        view.centre(),
    ]


def sh_colors(means, sh_dc, sh_rest, num_rest: int, view: View):
    """Colours (N, 3) for the view direction from the camera centre; see eval_sh_colors."""
    colors = torch.empty_like(sh_dc)
    with on_torch_stream(means.device):
        wp.launch(
            raster_project.eval_sh_colors,
            dim=means.shape[0],
            inputs=_sh_inputs(means, sh_dc, sh_rest, num_rest, view),
            outputs=[_wp(colors, wp.vec3)],
            device=warp_device(means.device),
        )
    return colors


def sh_colors_backward(means, sh_dc, sh_rest, num_rest: int, view: View, colors, grad_colors):
    """Gradients of (means, sh_dc, sh_rest) from those of the colours."""
    grads = [torch.zeros_like(means), torch.zeros_like(sh_dc), torch.zeros_like(sh_rest)]
    with on_torch_stream(means.device):
        wp.launch(
            raster_project.eval_sh_colors,
            dim=means.shape[0],
            inputs=_sh_inputs(means, sh_dc, sh_rest, num_rest, view),
            outputs=[_wp(colors, wp.vec3)],
            adj_inputs=[_wp(grads[0], wp.vec3), _wp(grads[1], wp.vec3), _wp(grads[2], wp.vec3), 0, wp.vec3()],
            adj_outputs=[_wp(grad_colors, wp.vec3)],
            adjoint=True,
            device=warp_device(means.device),
        )
    return grads


def bin_gaussians(means2d, conics, opacities, depths, view: View) -> Bins:
    """Tile lists of the projected Gaussians, sorted by (tile, depth) with Warp's radix sort."""
    n = means2d.shape[0]
    device = means2d.device
    wdev = warp_device(device)
    rects = torch.empty(n, 4, dtype=torch.int32, device=device)
    counts = torch.empty(n, dtype=torch.int32, device=device)
    radii = torch.empty(n, dtype=torch.int32, device=device)
    ranges = torch.zeros(view.num_tiles, 2, dtype=torch.int32, device=device)
    with on_torch_stream(device):
        wp.launch(
            raster_composite.count_tiles,
            dim=n,
            inputs=[
                _wp(means2d, wp.vec2),
                _wp(conics, wp.vec3),
                _wp(opacities, wp.float32),
                _wp(depths, wp.float32),
                view.width,
                view.height,
            ],
            outputs=[_wp(rects, wp.vec4i), _wp(counts, wp.int32), _wp(radii, wp.int32)],
            device=wdev,
        )
        counts64 = counts.to(torch.int64)
        offsets = torch.empty_like(counts64)
        wp.utils.array_scan(_array(counts64, wp.int64), _array(offsets, wp.int64), inclusive=True)
        # the one host synchronisation: the intersection count sizes the sort buffers
        count = int(offsets[-1]) if n else 0
        if count >= 2**31 - 1:
            raise RuntimeError(
                f"{count} tile intersections exceed the rasterizer's int32 indices: "
                "render at a lower resolution or with fewer/smaller Gaussians"
            )
        keys = torch.empty(2 * count, dtype=torch.int64, device=device)
        ids = torch.empty(2 * count, dtype=torch.int32, device=device)
        if count:
            wp.launch(
                raster_composite.emit_intersections,
                dim=n,
                inputs=[
                    _wp(rects, wp.vec4i),
                    _wp(offsets, wp.int64),
                    _wp(depths.view(torch.int32), wp.int32),
                    view.tiles_x,
                ],
                outputs=[_wp(keys, wp.int64), _wp(ids, wp.int32)],
                device=wdev,
            )
            tile_bits = max(1, int(view.num_tiles - 1).bit_length())
            wp.utils.radix_sort_pairs(_array(keys, wp.int64), _array(ids, wp.int32), count, end_bit=32 + tile_bits)
            wp.launch(
                raster_composite.tile_ranges,
                dim=count,
                inputs=[_wp(keys, wp.int64), count],
                outputs=[_wp(ranges, wp.int32)],
                device=wdev,
            )
    return Bins(ids=ids, ranges=ranges, radii=radii, count=count)


def pack_records(means2d, conics, opacities, colors, depths) -> torch.Tensor:
    """(N, 10) per-Gaussian records in the layout of raster_composite.splat_record."""
    return torch.cat([means2d, conics, opacities[:, None], colors, depths[:, None]], dim=1).contiguous()


def unpack_records(records: torch.Tensor):
    """(means2d, conics, opacities, colors, depths) views of (N, 10) records (or of their gradients)."""
    means2d, conics, opacities, colors, depths = torch.split(records, [2, 3, 1, 3, 1], dim=1)
    return means2d, conics, opacities[:, 0], colors, depths[:, 0]


def _tile_lists(bins: Bins, records: torch.Tensor, view: View, background: torch.Tensor):
    lists = raster_composite.TileLists()
    lists.ranges = _array(bins.ranges, wp.int32)
    lists.ids = _array(bins.ids, wp.int32)
    lists.records = _array(records, raster_composite.splat_record)
    lists.background = _array(background, wp.vec3)
    lists.width = view.width
    lists.height = view.height
    lists.tiles_x = view.tiles_x
    return lists


def composite(bins: Bins, records: torch.Tensor, view: View, background: torch.Tensor):
    """(rgb (H, W, 3), alpha (H, W), depth (H, W), transmittance (H, W), last (H, W) int32)."""
    device = records.device
    h, w = view.height, view.width
    rgb = torch.empty(h, w, 3, device=device)
    alpha = torch.empty(h, w, device=device)
    depth = torch.empty(h, w, device=device)
    transmittance = torch.empty(h, w, device=device)
    last = torch.empty(h, w, dtype=torch.int32, device=device)
    lists = _tile_lists(bins, records, view, background)
    outputs = [
        _wp(rgb.view(-1, 3), wp.vec3),
        _wp(alpha.view(-1), wp.float32),
        _wp(depth.view(-1), wp.float32),
        _wp(transmittance.view(-1), wp.float32),
        _wp(last.view(-1), wp.int32),
    ]

    def launch(lo: int, hi: int) -> None:
        wp.launch(raster_composite.composite_forward, dim=(hi - lo) * TILE_PIXELS, inputs=[lists, lo],
                  outputs=outputs, block_dim=TILE_PIXELS, device=warp_device(device))

    with on_torch_stream(device):
        # Each pixel is its own thread's: on the CPU runs of tiles share the cores (kernels/threads.py).
        over_chunks(view.num_tiles, device.type == "cuda", launch, MIN_CHUNK_TILES)
    return rgb, alpha, depth, transmittance, last


def composite_backward(bins: Bins, records, view: View, background, transmittance, last, grad_rgb, grad_alpha, grad_depth):
    """(N, 10) gradients of the records from the pixel gradients of rgb, alpha and depth."""
    device = records.device
    grad_records = torch.zeros_like(records)
    with on_torch_stream(device):
        wp.launch(
            raster_backward.composite_backward,
            dim=[view.num_tiles * raster_backward.STRIPS, raster_backward.WARP_LANES],
            inputs=[
                _tile_lists(bins, records, view, background),
                _wp(transmittance.reshape(-1), wp.float32),
                _wp(last.reshape(-1), wp.int32),
                _wp(grad_rgb.reshape(-1, 3), wp.vec3),
                _wp(grad_alpha.reshape(-1), wp.float32),
                _wp(grad_depth.reshape(-1), wp.float32),
            ],
            outputs=[_wp(grad_records, raster_composite.splat_record)],
            block_dim=raster_backward.WARP_LANES,
            device=warp_device(device),
        )
    return grad_records
