"""Organ segmentation of a plant cloud: the stem and each leaf, from geodesic level sets.

The cloud is in its plant frame (z along the stem, origin at the stem base). The method follows
the skeleton a botanist would draw:

1. Neighbour graph: each point joined to its k nearest within ``edge_factor`` x the point scale
   (the median distance to the 8th nearest point); pieces cut off by a gap in the capture join the
   rest through their nearest point if the gap is short (``max_gap_factor`` x the plant size).
2. Geodesic distance g along the graph from the stem base (the lowest points near the axis).
3. Level sets: slices of g, ``bin_factor`` x the point scale wide; each connected piece of a slice is
   a cluster, the skeleton's node. A cluster's parent is the cluster its first point (smallest g) was
   reached from, so the clusters form a tree rooted at the base.
4. The stem is the trunk: from the root, the child that continues the trunk's direction (within
   ``stem_cone_deg``) with a subtree ``min_leaf_slices`` deep; the stem ends at its last branching and
   a trunk that goes on above it is the youngest leaf (a whorl or a young leaf along the axis).
5. Every other child subtree of a stem cluster at least ``min_leaf_slices`` deep and holding
   ``min_leaf_fraction`` of the points is a leaf; a branch inside a leaf as deep as
   ``split_fraction`` of that leaf's depth is a second leaf that shared its base; smaller branches
   belong to the organ they grow from (bumps, holes, torn edges). Stem points off the stem's
   surface are the bases of the leaves beside them or, at the stem's top, a leaf too young to
   have left the stem's slices (``_leaves_off_stem``; leaf points near the top on the far side of
   their own leaf are judged with them, ``_far_side_near_top``).
6. Two leaves that leave the stem at one place in one direction and lie against each other are
   one leaf the slices cut in two (a base that hugs the stem for a slice, a young blade's two
   edges): they are joined.

Leaves are numbered 1..n by insertion height; points no organ claims are -1 (organs.UNASSIGNED).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from growsplat import organs
from growsplat.cloud import plant_size
from growsplat.geometry import angle_between_deg
from growsplat.register.knn import knn
from growsplat.traits.graph import NeighbourGraph, components, geodesic_distance, neighbour_graph


@dataclass(frozen=True)
class SegmentConfig:
    """Scales are multiples of the point scale s (median distance to the 8th nearest point, [m])."""

    k: int = 20
    edge_factor: float = 2.0
    max_edge_factor: float = 6.0
    bin_factor: float = 2.0
    stem_cone_deg: float = 45.0
    # The trunk's direction is measured over this many slices (one slice is noisy at junctions).
    direction_slices: int = 3
    min_leaf_slices: int = 2
    min_leaf_fraction: float = 0.0005
    split_fraction: float = 0.35
    max_gap_factor: float = 0.05
    source_radius_factor: float = 3.0
    # Above the last branching, the youngest leaf starts where the trunk stands off the stem's
    # surface (its radius in the top slices) by this many point scales; a trunk that stays on the
    # axis for ``whorl_slices`` is a leaf rolled along it. No stem shows above a maize plant's top
    # leaf: what goes on is the whorl, the youngest leaf rolled up, and on corn_plant01 2023-02-28
    # (6.8 mm point scale) it shows for 2 slices only (4 took it for the stem's top). On 300
    # generator days a trunk of 2-3 slices above the last branching always turned off the axis
    # (the generator's stem ends at the youngest leaf's insertion), so it is read there as before.
    off_axis_factor: float = 2.0
    whorl_slices: int = 2
    # Step 6: leaves whose directions from the stem differ by at most ``merge_azimuth_deg``, whose
    # insertions lie within ``merge_insertion_slices`` slices, and where ``merge_contact`` of the
    # smaller one's points have a graph neighbour in the other, are one leaf. The pieces seen on
    # trained clouds differ by under 3 deg and 2 slices and touch along 80-100 % of the smaller; a
    # strip along one edge of a short broad leaf points 23 deg off the rest. Distinct leaves of one
    # direction are 7 or more slices apart and do not touch, and leaves inserted close together
    # stand a phyllotaxis angle apart (137.5 deg in the generator, 180 in maize; BENCHMARKS.md).
    merge_azimuth_deg: float = 30.0
    merge_insertion_slices: float = 3.0
    merge_contact: float = 0.5
    stem_surface_factor: float = 1.0
    surface_margin_factor: float = 1.0
    # A leaf base claims off-surface stem points this many graph edges from the leaf and within
    # ``claim_side_deg`` of its direction around the stem (beyond it lies a young leaf beside it);
    # a leaf's own points near the stem's top farther round than that are judged again (step 5).
    leaf_base_reach: float = 2.0
    claim_side_deg: float = 90.0
    # A leaf just emerging from the stem's top slices (segmentation step 5's bump): it must reach
    # beyond the stem's surface by ``emerging_reach_factor`` point scales and by
    # ``emerging_noise_factor`` sigmas of the surface's radial noise (the largest of the ~100
    # residuals of a top slab stays under 3 sigmas, so noise alone rarely does). On 300 generator
    # days the youngest leaf's off-surface piece holds 3-16 points reaching 3.2-6.2 sigmas, noise
    # on young plants' stem tops 2.5-2.7 (BENCHMARKS.md).
    emerging_slices: int = 3
    min_emerging_points: int = 4
    emerging_reach_factor: float = 1.5
    emerging_noise_factor: float = 3.0
    # Such a piece against a leaf within this azimuth of it is that leaf's base (a base clasps the
    # stem): the pieces of a leaf seen lay 2-42 deg from it (generator seeds 7, 15, 18 and
    # corn_plant01 2023-02-15), young leaves against an older one 52-132 deg.
    emerging_side_deg: float = 45.0
    # The stem base is looked for within this fraction of the plant's size from the z axis.
    base_radius: float = 0.05


@dataclass(frozen=True, eq=False)
class Segmentation:
    """Per point: organ id (N,), geodesic distance from the base g (N,) [m], slice index (N,) and
    cluster id (N,); per cluster: slice, parent (-1 at a root), centroid (C, 3), organ; the trunk's
    clusters from the base up (stem part only), each leaf's clusters, the point scale and slice
    width [m], and the base point (3,) the geodesics start from."""

    organ: np.ndarray
    geodesic: np.ndarray
    slice_index: np.ndarray
    cluster: np.ndarray
    cluster_slice: np.ndarray
    cluster_parent: np.ndarray
    cluster_centroid: np.ndarray
    cluster_organ: np.ndarray
    stem_clusters: list[int]
    leaf_clusters: dict[int, list[int]]
    leaf_attachment: dict[int, int]
    scale: float
    slice_width: float
    base: np.ndarray
    sources: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    axis: "StemAxis | None" = None

    @property
    def leaf_ids(self) -> list[int]:
        return sorted(self.leaf_clusters)


def point_scale(points: np.ndarray, device: str = "cpu") -> float:
    """Median distance to the 8th nearest other point [m]: the sampling scale of the cloud."""
    _, dist = knn(points, min(9, len(points)), device=device)
    return float(np.median(dist[:, -1]))


def base_sources(points: np.ndarray, radius: float, height: float) -> np.ndarray:
    """Indices of the stem base: of the points within ``radius`` of the z axis (the lowest points
    overall when none is), those within ``height`` of the lowest."""
    near = np.flatnonzero(np.hypot(points[:, 0], points[:, 1]) <= radius)
    if len(near) == 0:
        near = np.arange(len(points))
    z = points[near, 2]
    return near[z <= z.min() + height]


def _bridge_gaps(points: np.ndarray, graph: NeighbourGraph, g: np.ndarray, max_gap: float,
                 device: str) -> tuple[np.ndarray, np.ndarray]:
    """Distances with the unreached pieces joined through their closest point to the reached part.

    Returns (g (N,), predecessor across a bridge (N,), -1 elsewhere). Each round joins every
    unreached piece within ``max_gap`` of the reached part at once (so a piece can hang from one
    joined in an earlier round); pieces farther away stay unreached (inf).
    """
    bridge_from = np.full(len(points), -1, dtype=np.int64)
    piece = components(graph)
    while True:
        reached = np.isfinite(g)
        if reached.all() or not reached.any():
            return g, bridge_from
        rest = np.flatnonzero(~reached)
        index, dist = knn(points[reached], 1, queries=points[rest], device=device)
        anchor, gap = np.flatnonzero(reached)[index[:, 0]], dist[:, 0]
        order = np.lexsort((gap, piece[rest]))
        first = np.ones(len(order), dtype=bool)
        first[1:] = piece[rest[order[1:]]] != piece[rest[order[:-1]]]
        entries = order[first]
        entries = entries[gap[entries] <= max_gap]
        if len(entries) == 0:
            return g, bridge_from
        start = np.where(reached, g, np.inf)
        start[rest[entries]] = g[anchor[entries]] + gap[entries]
        bridge_from[rest[entries]] = anchor[entries]
        g = geodesic_distance(graph, start=start)


def _predecessors(graph: NeighbourGraph, g: np.ndarray) -> np.ndarray:
    """For each point, the neighbour on its shortest path from the base (argmin g[j] + w_ij); -1 at
    sources and unreached points."""
    src, dst = graph.edges()
    via = g[dst] + graph.weights.numpy()
    ok = np.isfinite(via) & (g[dst] < g[src])
    src, dst, via = src[ok], dst[ok], via[ok]
    order = np.lexsort((via, src))
    src, dst = src[order], dst[order]
    first = np.ones(len(src), dtype=bool)
    first[1:] = src[1:] != src[:-1]
    pred = np.full(len(g), -1, dtype=np.int64)
    pred[src[first]] = dst[first]
    return pred


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v)
    return v / n if n > 0 else v


def segment_organs(points: np.ndarray, config: SegmentConfig = SegmentConfig(), device: str = "cpu") -> Segmentation:
    """Stem and leaf instances of a plant cloud (N, 3) [m] in its plant frame (see module doc)."""
    n = len(points)
    scale = point_scale(points, device)
    graph = neighbour_graph(points, config.k, config.edge_factor, config.max_edge_factor * scale, device)
    size = plant_size(points)
    sources = base_sources(points, config.base_radius * size, config.source_radius_factor * scale)
    g = geodesic_distance(graph, sources)
    g, bridge_from = _bridge_gaps(points, graph, g, config.max_gap_factor * size, device)
    pred = _predecessors(graph, g)
    pred = np.where(bridge_from >= 0, bridge_from, pred)

    width = config.bin_factor * scale
    reached = np.isfinite(g)
    slice_index = np.where(reached, np.floor(np.where(reached, g, 0.0) / width), -1).astype(np.int32)
    cluster = components(graph, slice_index)
    cluster[~reached] = -1
    ids, cluster = np.unique(cluster, return_inverse=True)
    cluster = cluster.reshape(-1) - (1 if ids[0] == -1 else 0)
    count = int(cluster.max()) + 1 if reached.any() else 0

    pts_r = np.flatnonzero(reached)
    sizes = np.bincount(cluster[pts_r], minlength=count)
    centroid = np.stack([np.bincount(cluster[pts_r], points[pts_r, a], minlength=count) for a in range(3)], 1)
    centroid /= np.maximum(sizes, 1)[:, None]
    cslice = np.zeros(count, dtype=np.int32)
    cslice[cluster[pts_r]] = slice_index[pts_r]
    # A cluster's entry: its point of smallest g; its parent: the cluster that point came from.
    order = pts_r[np.lexsort((g[pts_r], cluster[pts_r]))]
    first = np.ones(len(order), dtype=bool)
    first[1:] = cluster[order[1:]] != cluster[order[:-1]]
    entry = np.full(count, -1, dtype=np.int64)
    entry[cluster[order[first]]] = order[first]
    parent = np.full(count, -1, dtype=np.int64)
    has_pred = pred[entry] >= 0
    parent[has_pred] = cluster[pred[entry[has_pred]]]
    parent[parent == np.arange(count)] = -1

    children: list[list[int]] = [[] for _ in range(count)]
    for c in np.flatnonzero(parent >= 0):
        children[parent[c]].append(int(c))
    depth = np.zeros(count, dtype=np.int64)  # slices from a cluster to its deepest descendant
    weight = sizes.astype(np.int64).copy()  # points in the subtree
    for c in np.argsort(-g[entry], kind="stable"):  # children before parents: an entry's g exceeds its parent's
        if parent[c] >= 0:
            depth[parent[c]] = max(depth[parent[c]], depth[c] + cslice[c] - cslice[parent[c]])
            weight[parent[c]] += weight[c]

    min_points = max(config.min_leaf_fraction * n, 3)
    substantial = lambda c: depth[c] + 1 >= config.min_leaf_slices and weight[c] >= min_points  # noqa: E731

    roots = [c for c in range(count) if parent[c] < 0 and cslice[c] == 0]
    cluster_organ = np.full(count, organs.UNASSIGNED, dtype=np.int64)
    if not roots:
        return _result(points, cluster, cluster_organ, g, slice_index, cslice, parent, centroid, [], {}, {},
                       scale, width, sources)
    root = max(roots, key=lambda c: weight[c])

    trunk = [root]
    cos_cone = np.cos(np.radians(config.stem_cone_deg))
    up = np.array([0.0, 0.0, 1.0])
    while True:
        c = trunk[-1]
        # Where the trunk runs: the median of its last slices across, ``direction_slices`` slices
        # below. A slice where a leaf joins has its centroid pulled towards the leaf; the median
        # of several is not, so a junction does not turn the trunk's direction.
        recent = centroid[trunk[-(config.direction_slices + 2):]]
        anchor = np.array([*np.median(recent[:, :2], axis=0), centroid[c][2] - config.direction_slices * width])
        best, best_cos = -1, cos_cone
        for ch in children[c]:
            if not substantial(ch):
                continue
            cos = float(_unit(centroid[ch] - anchor) @ up)
            if cos > best_cos:
                best, best_cos = ch, cos
        if best < 0:
            break
        trunk.append(best)

    on_trunk = set(trunk)
    branch_at = [i for i, c in enumerate(trunk) if any(substantial(ch) and ch not in on_trunk for ch in children[c])]
    stem_end = branch_at[-1] if branch_at else len(trunk) - 1
    axis = StemAxis.fit(centroid[trunk[: stem_end + 1]])
    beyond = trunk[stem_end + 1:]
    # Above the last branching the trunk is the stem's top while it stays on the stem's axis, then
    # the youngest leaf bending away from it; a trunk that never leaves the axis is a leaf rolled
    # along it (a whorl) when long enough.
    top_points = np.flatnonzero(np.isin(cluster, trunk[max(0, stem_end - 2): stem_end + 1]))
    top_radius = float(np.median(axis.offset(points[top_points]))) if len(top_points) else 0.0
    off = [i for i, c in enumerate(beyond)
           if axis.offset(centroid[c][None])[0] > top_radius + config.off_axis_factor * scale]
    split = off[0] if off else (0 if len(beyond) >= config.whorl_slices else len(beyond))
    stem = trunk[: stem_end + 1 + split]
    youngest = beyond[split:]

    leaves: list[tuple[int, list[int]]] = []  # (attachment stem cluster, clusters)
    if youngest:
        leaves.append((stem[-1], _subtree(youngest[0], children)))
    stem_set = set(stem)
    for c in stem:
        for ch in children[c]:
            if ch in stem_set or (youngest and ch == youngest[0]):
                continue
            if substantial(ch):
                leaves.extend((c, part) for part in _split_leaf(ch, children, depth, substantial, config))
    for c in stem:
        cluster_organ[_subtree(c, children, stop=stem_set | {p[0] for _, p in leaves})] = organs.STEM
    cluster_organ[stem] = organs.STEM

    # Leaves numbered by where they leave the stem (height of the attachment, then azimuth).
    def insertion_key(item):
        attach, part = item
        v = centroid[part[0]] - centroid[attach]
        return (centroid[attach][2], np.arctan2(v[1], v[0]))

    leaves.sort(key=insertion_key)
    leaf_clusters, leaf_attachment = {}, {}
    for number, (attach, part) in enumerate(leaves, start=organs.FIRST_LEAF):
        cluster_organ[part] = number
        leaf_clusters[number] = part
        leaf_attachment[number] = attach
    organ = np.where(cluster >= 0, cluster_organ[np.maximum(cluster, 0)], organs.UNASSIGNED).astype(np.int32)
    stem_points = np.flatnonzero(organ == organs.STEM)
    top_z = float(points[stem_points, 2].max()) if len(stem_points) else 0.0
    # A young leaf inserted at the stem's top beside an older leaf can fall into that leaf's
    # slices; the leaves' points near the top on the far side of their own leaf are judged with
    # the stem's (the emerging-leaf test) and given back where no leaf takes them.
    owner = organ.copy()
    far = _far_side_near_top(points, organ, axis, top_z, width, list(leaf_clusters), config)
    organ[far] = organs.STEM
    organ = _leaves_off_stem(points, organ, graph, axis, top_z, scale, width, config, device)
    back = far[organ[far] == organs.STEM]
    organ[back] = owner[back]
    emerging = int(organ.max())
    if emerging >= organs.FIRST_LEAF and emerging not in leaf_attachment:
        leaf_clusters[emerging] = []
        leaf_attachment[emerging] = stem[-1]
    organ, leaf_clusters, leaf_attachment = _join_split_leaves(
        points, organ, graph, g, axis, leaf_clusters, leaf_attachment, width, config)
    return _result(points, cluster, cluster_organ, g, slice_index, cslice, parent, centroid, stem, leaf_clusters,
                   leaf_attachment, scale, width, sources, organ, StemAxis.fit(centroid[stem]))


def _join_split_leaves(points: np.ndarray, organ: np.ndarray, graph: NeighbourGraph, g: np.ndarray,
                       axis: "StemAxis", leaf_clusters: dict[int, list[int]], leaf_attachment: dict[int, int],
                       width: float, config: SegmentConfig) -> tuple[np.ndarray, dict, dict]:  # fmt: skip
    """Step 6 of the module doc: (organ (N,), leaf clusters, leaf attachments) with the pieces of
    one leaf joined and the leaves renumbered 1..n in their former order.

    A leaf's insertion is its point nearest the base (smallest geodesic ``g``), its direction
    ``_azimuth_deg`` at the insertion's height.
    The joined leaf keeps the lower piece's number order and attachment.
    """
    ids = [i for i in sorted(leaf_attachment) if np.any(organ == i)]
    if len(ids) < 2:
        return organ, leaf_clusters, leaf_attachment
    azimuth, insertion, count = {}, {}, {}
    for i in ids:
        mask = organ == i
        insertion[i] = points[np.flatnonzero(mask)[np.argmin(g[mask])], 2]
        azimuth[i] = _azimuth_deg(points[mask], axis, insertion[i])
        count[i] = int(mask.sum())
    src, dst = graph.edges()
    cross = (organ[src] != organ[dst]) & (organ[src] >= organs.FIRST_LEAF) & (organ[dst] >= organs.FIRST_LEAF)
    if not cross.any():
        return organ, leaf_clusters, leaf_attachment
    # One row per (leaf, other leaf, point of the leaf with a neighbour in the other).
    touches = np.unique(np.stack([organ[src[cross]], organ[dst[cross]], src[cross]], 1), axis=0)
    touching, counts = np.unique(touches[:, :2], axis=0, return_counts=True)
    into = {i: i for i in ids}

    def root(i: int) -> int:
        while into[i] != i:
            i = into[i]
        return i

    for (a, b), n in zip(touching.tolist(), counts):
        # ``n``: points of a with a neighbour in b; the test is on the smaller of the two.
        if count[a] > count[b]:
            continue
        turn = angle_between_deg(azimuth[a], azimuth[b])
        near = abs(insertion[a] - insertion[b]) <= config.merge_insertion_slices * width
        if turn <= config.merge_azimuth_deg and near and n >= config.merge_contact * count[a]:
            ra, rb = root(a), root(b)
            if ra != rb:
                into[max(ra, rb)] = min(ra, rb)
    if all(root(i) == i for i in ids):
        return organ, leaf_clusters, leaf_attachment
    number = {r: k for k, r in enumerate(sorted({root(i) for i in ids}), start=organs.FIRST_LEAF)}
    lookup = np.arange(int(organ.max()) + 1)
    for i in ids:
        lookup[i] = number[root(i)]
    organ = np.where(organ >= organs.FIRST_LEAF, lookup[np.maximum(organ, 0)], organ).astype(organ.dtype)
    clusters: dict[int, list[int]] = {}
    for i in ids:
        clusters.setdefault(number[root(i)], []).extend(leaf_clusters.get(i, []))
    return organ, clusters, {number[r]: leaf_attachment[r] for r in number}


def _far_side_near_top(points: np.ndarray, organ: np.ndarray, axis: "StemAxis", top_z: float, width: float,
                       leaves: list[int], config: SegmentConfig) -> np.ndarray:
    """Indices of leaf points within ``emerging_slices`` slices of the stem's top height ``top_z``
    [m] that lie more than ``claim_side_deg`` around the stem from their own leaf's direction
    (``_leaf_azimuth_deg``): no part of that leaf, but possibly a younger one beside its base."""
    band = np.abs(points[:, 2] - top_z) <= config.emerging_slices * width
    far = []
    for leaf in leaves:
        near_top = np.flatnonzero((organ == leaf) & band)
        if not len(near_top):
            continue
        turn = angle_between_deg(_around_deg(points[near_top], axis), _leaf_azimuth_deg(points, organ, leaf, axis))
        far.append(near_top[turn > config.claim_side_deg])
    return np.concatenate(far) if far else np.zeros(0, dtype=np.int64)


def _leaves_off_stem(points: np.ndarray, organ: np.ndarray, graph: NeighbourGraph, axis: "StemAxis", top_z: float,
                     scale: float, width: float, config: SegmentConfig, device: str) -> np.ndarray:  # fmt: skip
    """Stem points standing off the stem's surface: the bases of leaves, or a leaf just emerging.

    A slice where a leaf joins the stem is one cluster, so the leaf's base is labelled stem; such
    points take the organ of the nearest leaf point within ``leaf_base_reach`` edges when they lie
    within ``claim_side_deg`` of that leaf's direction (``_azimuth_deg``). Off-surface
    points no leaf claims, near the stem's top (within ``emerging_slices`` slices of ``top_z``)
    and connected into a piece of at least ``min_emerging_points`` that reaches beyond the stem's
    surface by ``emerging_reach_factor`` point scales and by ``emerging_noise_factor`` sigmas of
    the surface's radial noise (1.4826 x the median absolute deviation of the stem points' axis
    distances from the local radius), are a leaf too young to have left the stem's slices: a new
    leaf, numbered after the others. Off the surface: farther from the axis than
    ``stem_surface_factor`` x the stem's radius at that height (the median axis distance of the
    stem points in a window of heights) plus ``surface_margin_factor`` point scales.
    """
    stem = np.flatnonzero(organ == organs.STEM)
    if len(stem) < 10:
        return organ
    r = axis.offset(points[stem])
    z = points[stem, 2]
    order = np.argsort(z)
    window = max(len(stem) // 20, 5)
    local = np.empty(len(stem))
    local[order] = [np.median(r[order[max(0, i - window):i + window + 1]]) for i in range(len(stem))]
    candidates = stem[r > config.stem_surface_factor * local + config.surface_margin_factor * scale]
    if len(candidates) == 0:
        return organ
    organ = organ.copy()
    leaf = np.flatnonzero(organ >= organs.FIRST_LEAF)
    claimed = np.zeros(len(candidates), dtype=bool)
    if len(leaf):
        index, dist = knn(points[leaf], 1, queries=points[candidates], device=device)
        nearest = organ[leaf[index[:, 0]]]
        direction = {i: _leaf_azimuth_deg(points, organ, i, axis) for i in np.unique(nearest)}
        turn = angle_between_deg(_around_deg(points[candidates], axis), [direction[i] for i in nearest])
        claimed = dist[:, 0] <= config.edge_factor * scale * config.leaf_base_reach
        claimed &= turn <= config.claim_side_deg
        organ[candidates[claimed]] = nearest[claimed]
    loose = candidates[~claimed & (points[candidates, 2] >= top_z - config.emerging_slices * width)]
    if len(loose) < config.min_emerging_points:
        return organ
    group = np.full(len(points), -1, dtype=np.int32)
    group[loose] = 1
    piece = components(graph, group)[loose]
    ids, counts = np.unique(piece, return_counts=True)
    biggest = loose[piece == ids[np.argmax(counts)]]
    # A leaf reaches out from the stem; a patch of noise on its surface does not.
    reach = axis.offset(points[biggest]).max() - np.median(local[points[stem, 2] >= top_z - config.emerging_slices * width])
    noise = 1.4826 * float(np.median(np.abs(r - local)))
    needed = max(config.emerging_reach_factor * scale, config.emerging_noise_factor * noise)
    if len(biggest) < config.min_emerging_points or reach < needed:
        return organ
    # A piece against a leaf on that leaf's side of the stem is the leaf's base, not a new leaf.
    src, dst = graph.edges()
    touched = organ[dst[np.isin(src, biggest)]]
    touched, contacts = np.unique(touched[touched >= organs.FIRST_LEAF], return_counts=True)
    direction = _azimuth_deg(points[biggest], axis, float(points[biggest, 2].min()))
    same_side = [(n, i) for i, n in zip(touched.tolist(), contacts)
                 if angle_between_deg(direction, _leaf_azimuth_deg(points, organ, i, axis)) <= config.emerging_side_deg]
    organ[biggest] = max(same_side)[1] if same_side else max(int(organ.max()), organs.STEM) + 1
    return organ


def _around_deg(points: np.ndarray, axis: "StemAxis") -> np.ndarray:
    """Azimuth [deg] of each point (M, 3) around the stem, seen from the axis at its own height."""
    away = points[:, :2] - axis.at(points[:, 2])[:, :2]
    return np.degrees(np.arctan2(away[:, 1], away[:, 0]))


def _azimuth_deg(points: np.ndarray, axis: "StemAxis", insertion_z: float) -> float:
    """Direction [deg] of an organ's points (M, 3) from the stem: the azimuth of their centroid seen
    from the axis at the organ's insertion height [m] (not from its attachment cluster, whose
    centroid a leaf base on the other side pulls off the axis)."""
    v = points.mean(axis=0) - axis.at(np.array([insertion_z]))[0]
    return float(np.degrees(np.arctan2(v[1], v[0])))


def _leaf_azimuth_deg(points: np.ndarray, organ: np.ndarray, leaf: int, axis: "StemAxis") -> float:
    """``_azimuth_deg`` of organ ``leaf``, its insertion taken at its lowest point."""
    mask = organ == leaf
    return _azimuth_deg(points[mask], axis, float(points[mask, 2].min()))


@dataclass(frozen=True)
class StemAxis:
    """The stem's axis as x(z), y(z) quadratics [m], fitted to slice centroids with robust weights,
    and vertical outside the fitted heights ``z_range`` (a quadratic's extrapolation bends away)."""

    coefficients: np.ndarray
    z_range: tuple[float, float] = (-np.inf, np.inf)

    @staticmethod
    def fit(centres: np.ndarray) -> "StemAxis":
        if len(centres) < 3:
            mean = centres.mean(axis=0) if len(centres) else np.zeros(3)
            return StemAxis(np.array([[0.0, 0.0, mean[0]], [0.0, 0.0, mean[1]]]))
        z = centres[:, 2]
        A = np.column_stack([z**2, z, np.ones_like(z)])
        weight = np.ones(len(z))
        for _ in range(5):
            coefficients = np.stack(
                [np.linalg.lstsq(A * weight[:, None], centres[:, a] * weight, rcond=None)[0] for a in (0, 1)])
            residual = np.hypot(*(A @ coefficients.T - centres[:, :2]).T)
            # Junction slices pull their centroid towards the leaf: Cauchy weights ignore them.
            spread = max(float(np.median(residual)), 1e-9)
            weight = 1.0 / (1.0 + (residual / (2.0 * spread)) ** 2)
        return StemAxis(coefficients, (float(z.min()), float(z.max())))

    def at(self, z: np.ndarray) -> np.ndarray:
        """(M, 3) axis points at heights z [m]."""
        z = np.asarray(z, dtype=np.float64)
        zc = np.clip(z, *self.z_range)
        A = np.column_stack([zc**2, zc, np.ones_like(zc)])
        return np.column_stack([A @ self.coefficients.T, z])

    def offset(self, points: np.ndarray) -> np.ndarray:
        """Horizontal distance [m] of points (M, 3) from the axis at their height."""
        z = np.clip(points[:, 2], *self.z_range)
        A = np.column_stack([z**2, z, np.ones_like(z)])
        return np.hypot(*(A @ self.coefficients.T - points[:, :2]).T)


def _subtree(c: int, children: list[list[int]], stop: set[int] | frozenset = frozenset()) -> list[int]:
    """Clusters of the subtree under ``c`` (itself first), not descending into ``stop`` clusters."""
    out, todo = [], [c]
    while todo:
        x = todo.pop()
        out.append(x)
        todo.extend(ch for ch in children[x] if ch not in stop)
    return out


def _split_leaf(c: int, children, depth, substantial, config: SegmentConfig) -> list[list[int]]:
    """The leaves in the subtree under ``c``: the deepest path is one leaf; a side branch as deep as
    ``split_fraction`` of it (and substantial) is another leaf that shared the base, recursively."""
    own, side, todo = [], [], [c]
    while todo:
        x = todo.pop()
        own.append(x)
        kids = sorted(children[x], key=lambda ch: -depth[ch])
        for i, ch in enumerate(kids):
            if i > 0 and substantial(ch) and depth[ch] + 1 >= config.split_fraction * (depth[c] + 1):
                side.append(ch)
            else:
                todo.append(ch)
    parts = [own]
    for s in side:
        parts.extend(_split_leaf(s, children, depth, substantial, config))
    return parts


def _result(points, cluster, cluster_organ, g, slice_index, cslice, parent, centroid, stem, leaf_clusters,
            leaf_attachment, scale, width, sources, organ=None, axis=None) -> Segmentation:
    if organ is None:
        organ = np.where(cluster >= 0, cluster_organ[np.maximum(cluster, 0)], organs.UNASSIGNED).astype(np.int32)
    base = points[sources].mean(axis=0) if len(sources) else np.zeros(3)
    return Segmentation(organ, g, slice_index, cluster, cslice, parent, centroid, cluster_organ, list(stem),
                        leaf_clusters, leaf_attachment, scale, width, base, np.asarray(sources), axis)
