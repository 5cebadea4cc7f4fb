"""Tile binning and front-to-back alpha compositing of projected Gaussians (forward pass).

Screen space is cut into TILE x TILE pixel tiles. Every visible Gaussian is listed once per tile its
3-sigma box touches, with the 64-bit key (tile id << 32) | float bits of its depth; after a radix sort
the list of each tile is in front-to-back order and ``tile_ranges`` finds its slice.

Compositing (Kerbl et al. 2023, eq. 3; constants of its reference code): for pixel p and the
Gaussians i of its tile in depth order, with d = p - mean2d_i and the conic Q_i,
    alpha_i = min(0.99, o_i exp(-d^T Q_i d / 2)), skipped when alpha_i < 1/255 or d^T Q_i d > 9
    (beyond 3 sigma), T_i = prod_{j < i} (1 - alpha_j), stopping before the first i with
    T_i (1 - alpha_i) < 1e-4;
    rgb = sum_i c_i alpha_i T_i + T_final background, alpha = 1 - T_final, depth = sum_i z_i alpha_i T_i.
Because the per-pixel tests above decide every contribution, the image does not depend on the tiling:
the tile lists only need to cover each Gaussian's 3-sigma / alpha >= 1/255 box, which they do.
"""

from __future__ import annotations

import warp as wp

from growsplat.warp_runtime import init

init()
wp.set_module_options({"enable_backward": False})

TILE = wp.constant(16)
TILE_PIXELS = wp.constant(256)
ALPHA_MIN = wp.constant(1.0 / 255.0)
ALPHA_MAX = wp.constant(0.99)
TRANSMITTANCE_MIN = wp.constant(1.0e-4)
SIGMA_CUT2 = wp.constant(9.0)

# Per-Gaussian record read by the compositing kernels:
# (mean2d x, y [px], conic a, b, c [1/px^2], opacity, r, g, b, depth [m]).
splat_record = wp.types.vector(length=10, dtype=wp.float32)


@wp.struct
class TileLists:
    """What the compositing kernels read: sorted tile lists, records and the image geometry."""

    ranges: wp.array2d(dtype=wp.int32)  # (tiles, 2): [first, end) into ids
    ids: wp.array(dtype=wp.int32)  # Gaussian index per sorted intersection
    records: wp.array(dtype=splat_record)  # (N,) per-Gaussian records
    background: wp.array(dtype=wp.vec3)  # (1,) background colour
    width: wp.int32
    height: wp.int32
    tiles_x: wp.int32


@wp.func
def gaussian_power(rec: splat_record, px: wp.float32, py: wp.float32) -> wp.float32:
    """-d^T Q d / 2 for pixel (px, py) and the record's mean and conic Q = [[a, b], [b, c]]."""
    dx = px - rec[0]
    dy = py - rec[1]
    return -0.5 * (rec[2] * dx * dx + rec[4] * dy * dy) - rec[3] * dx * dy


@wp.kernel
def count_tiles(
    means2d: wp.array(dtype=wp.vec2),
    conics: wp.array(dtype=wp.vec3),
    opacities: wp.array(dtype=wp.float32),
    depths: wp.array(dtype=wp.float32),
    width: wp.int32,
    height: wp.int32,
    rects: wp.array(dtype=wp.vec4i),
    counts: wp.array(dtype=wp.int32),
    radii: wp.array(dtype=wp.int32),
):
    """Screen box of Gaussian i: tiles [x0, x1) x [y0, y1), their number and its pixel radius.

    The half-widths are k sqrt(Sigma2d_xx), k sqrt(Sigma2d_yy) with k = min(3, sqrt(2 ln(255 o))):
    beyond k sigma either the 3-sigma cut or alpha < 1/255 rejects the pixel. Culled Gaussians
    (depth 0 from projection, opacity < 1/255, or a box containing no pixel centre) get 0 tiles and
    radius 0. Pixel (row r, column j) is centred at (j, r).
    """
    i = wp.tid()
    rects[i] = wp.vec4i(0)
    counts[i] = 0
    radii[i] = 0
    o = opacities[i]
    if depths[i] <= 0.0 or o < ALPHA_MIN:
        return
    q = conics[i]
    det = q[0] * q[2] - q[1] * q[1]
    k = wp.min(3.0, wp.sqrt(2.0 * wp.log(o / ALPHA_MIN)))
    # 1.001: a margin so that float rounding never drops a pixel that the per-pixel tests accept
    ext_x = 1.001 * k * wp.sqrt(q[2] / det)
    ext_y = 1.001 * k * wp.sqrt(q[0] / det)
    m = means2d[i]
    col0 = wp.max(wp.ceil(m[0] - ext_x), 0.0)
    col1 = wp.min(wp.floor(m[0] + ext_x), float(width - 1))
    row0 = wp.max(wp.ceil(m[1] - ext_y), 0.0)
    row1 = wp.min(wp.floor(m[1] + ext_y), float(height - 1))
    if not (col0 <= col1 and row0 <= row1):
        return
    x0 = int(col0) // TILE
    x1 = int(col1) // TILE + 1
    y0 = int(row0) // TILE
    y1 = int(row1) // TILE + 1
    rects[i] = wp.vec4i(x0, y0, x1, y1)
    counts[i] = (x1 - x0) * (y1 - y0)
    radii[i] = int(wp.ceil(wp.max(ext_x, ext_y)))


@wp.kernel
def emit_intersections(
    rects: wp.array(dtype=wp.vec4i),
    offsets: wp.array(dtype=wp.int64),
    depth_bits: wp.array(dtype=wp.int32),
    tiles_x: wp.int32,
    keys: wp.array(dtype=wp.int64),
    ids: wp.array(dtype=wp.int32),
):
    """Write (tile id << 32 | depth bits, i) for every tile of Gaussian i's box, from offsets[i] - count.

    offsets is the inclusive prefix sum of the counts; depth_bits are the IEEE-754 bits of the
    positive depths, which order like the depths themselves.
    """
    i = wp.tid()
    r = rects[i]
    n = (r[2] - r[0]) * (r[3] - r[1])
    if n == 0:
        return
    base = wp.int32(offsets[i]) - n
    low = wp.int64(depth_bits[i])
    for ty in range(r[1], r[3]):
        for tx in range(r[0], r[2]):
            keys[base] = (wp.int64(ty * tiles_x + tx) << wp.int64(32)) | low
            ids[base] = i
            base += 1


@wp.kernel
def tile_ranges(keys: wp.array(dtype=wp.int64), count: wp.int32, ranges: wp.array2d(dtype=wp.int32)):
    """For sorted keys, ranges[tile] = [first, end) of the tile's entries (untouched, i.e. 0 0, if none)."""
    k = wp.tid()
    tile = wp.int32(keys[k] >> wp.int64(32))
    if k == 0:
        ranges[tile, 0] = 0
    else:
        prev = wp.int32(keys[k - 1] >> wp.int64(32))
        if prev != tile:
            ranges[prev, 1] = k
            ranges[tile, 0] = k
    if k == count - 1:
        ranges[tile, 1] = count


@wp.kernel
def composite_forward(
    lists: TileLists,
    first_tile: wp.int32,
    rgb: wp.array(dtype=wp.vec3),
    alpha: wp.array(dtype=wp.float32),
    depth: wp.array(dtype=wp.float32),
    transmittance: wp.array(dtype=wp.float32),
    last: wp.array(dtype=wp.int32),
):
    """Composite one pixel per thread; threads t = (tile - first_tile) * 256 + l, l = 16 * row +
    column in the tile (``first_tile``: where this launch's run of tiles starts).

    Outputs per pixel (row-major, H * W): rgb, alpha = 1 - T_final, depth = sum_i z_i alpha_i T_i [m]
    (not divided by alpha), T_final, and last = 1 + the sorted-list index of the last Gaussian
    composited (the backward pass replays from there).
    """
    t = wp.tid()
    local = t % TILE_PIXELS
    tile = first_tile + t // TILE_PIXELS
    ty = tile // lists.tiles_x
    px = (tile - ty * lists.tiles_x) * TILE + local % TILE
    py = ty * TILE + local // TILE
    if px >= lists.width or py >= lists.height:
        return
    fpx = float(px)
    fpy = float(py)
    T = float(1.0)
    c = wp.vec3(0.0)
    d = float(0.0)
    first = lists.ranges[tile, 0]
    stop = lists.ranges[tile, 1]
    end = first
    # software pipelining: the next record's loads are issued before this one is composited
    upcoming = splat_record()
    if first < stop:
        upcoming = lists.records[lists.ids[first]]
    for k in range(first, stop):
        rec = upcoming
        if k + 1 < stop:
            upcoming = lists.records[lists.ids[k + 1]]
        power = gaussian_power(rec, fpx, fpy)
        if power > 0.0 or power < -0.5 * SIGMA_CUT2:
            continue
        a = wp.min(ALPHA_MAX, rec[5] * wp.exp(power))
        if a < ALPHA_MIN:
            continue
        T_next = T * (1.0 - a)
        if T_next < TRANSMITTANCE_MIN:
            break
        w = a * T
        c += w * wp.vec3(rec[6], rec[7], rec[8])
        d += w * rec[9]
        T = T_next
        end = k + 1
    p = py * lists.width + px
    rgb[p] = c + T * lists.background[0]
    alpha[p] = 1.0 - T
    depth[p] = d
    transmittance[p] = T
    last[p] = end
