"""Leaf ids from day to day: each leaf of a day takes the id of the leaf it overlaps on the previous
day, both clouds in the world frame W (the registration put them there); a leaf that overlaps none
is new and gets the next unused id.

Overlap of a previous leaf j with a new leaf i: the fraction of j's points whose nearest leaf point
of the new day, within ``radius``, belongs to i. A leaf grows and bends from one day to the next, but
the part it had the day before stays where it was (near its base most of all), so j's points land
on i. Only the new day's leaf points count: the stem grows too, and the youngest leaf's base of the
day before is stem the day after (on the demo plant 93 % of a day's youngest leaf landed on the
next day's stem, and the leaf lost its id). A pair is a candidate when its overlap reaches
``min_overlap``; candidates are taken greedily, one to one, the one whose previous leaf brings the
most points to the new leaf first: a fragment the segmentation split off a leaf lands on that
leaf's continuation as wholly as the leaf itself, and must not win it (on the demo plant a
0.02 cm2 piece beside a 2.6 cm2 leaf took the leaf's id the next day when pairs were ranked by
overlap).

The radius: RADIUS_FRACTION of the plant's size (the diagonal of its 1-99 % box), so that it
grows with the plant as the distances leaves move do. Measured on the demo plant (4 days, 7.5-8.8
cm tall, 18-27 cm across, ~2 mm point spacing): a leaf's points lie a median 0.8-2.7 mm from their
own leaf's points the next day, the youngest leaf's up to 7.2 mm (p90, the pair three days
apart). Every leaf found on both days kept its id for radii from 3 % to 20 % of the size (the
largest tried); at 2 % the youngest leaf of the three-day pair got a new id, at 1 % and below
young leaves of every pair did. 5 % leaves room on both sides; a neighbour leaf within it can take
a leaf's id only where its own predecessor brings it fewer points (the pairing is one to one).
"""

from __future__ import annotations

import numpy as np

from growsplat import organs
from growsplat.cloud import plant_size
from growsplat.register.knn import knn

MIN_OVERLAP = 0.3
RADIUS_FRACTION = 0.05


def tracking_radius(points: np.ndarray) -> float:
    """The matching radius [m] for a day's plant points (N, 3) [m]: RADIUS_FRACTION of its size
    (module doc)."""
    if len(points) == 0:
        return 0.0
    return RADIUS_FRACTION * plant_size(points)


def leaf_overlaps(prev_points: np.ndarray, prev_organ: np.ndarray, points: np.ndarray, organ: np.ndarray,
                  radius: float, device: str = "cpu") -> dict[tuple[int, int], tuple[int, float]]:
    """{(previous leaf id, new leaf id): (points of the previous leaf landing on the new one, their
    fraction of it: the overlap)} for every pair with a non-zero overlap (module doc)."""
    prev_leaf = prev_organ >= organs.FIRST_LEAF
    leaf = np.flatnonzero(organ >= organs.FIRST_LEAF)
    if not prev_leaf.any() or len(leaf) == 0:
        return {}
    index, dist = knn(points[leaf], 1, queries=prev_points[prev_leaf], device=device)
    landed = np.where(dist[:, 0] <= radius, organ[leaf[index[:, 0]]], organs.UNASSIGNED)
    prev_ids = prev_organ[prev_leaf]
    out = {}
    for j in np.unique(prev_ids):
        on_j = prev_ids == j
        ids, counts = np.unique(landed[on_j], return_counts=True)
        for i, c in zip(ids, counts):
            if i >= organs.FIRST_LEAF:
                out[(int(j), int(i))] = (int(c), float(c) / int(on_j.sum()))
    return out


def track_leaves(prev_points: np.ndarray, prev_organ: np.ndarray, points: np.ndarray, organ: np.ndarray,
                 radius: float, next_id: int, min_overlap: float = MIN_OVERLAP,
                 device: str = "cpu") -> dict[int, int]:  # fmt: skip
    """{this day's leaf id: tracked id}. Matched leaves take the previous day's id; the others get
    ``next_id``, ``next_id + 1``, ... in the order of their own ids (their insertion height)."""
    overlaps = leaf_overlaps(prev_points, prev_organ, points, organ, radius, device)
    candidates = [(count, pair) for pair, (count, overlap) in overlaps.items() if overlap >= min_overlap]
    mapping, used = {}, set()
    for _, (j, i) in sorted(candidates, key=lambda item: (-item[0], item[1])):
        if i not in mapping and j not in used:
            mapping[i] = j
            used.add(j)
    for i in sorted(int(i) for i in np.unique(organ) if i >= organs.FIRST_LEAF):
        if i not in mapping:
            mapping[i] = next_id
            next_id += 1
    return mapping


def relabel(organ: np.ndarray, mapping: dict[int, int]) -> np.ndarray:
    """Organ ids with each leaf id replaced by ``mapping[id]`` (stem and unassigned unchanged)."""
    out = organ.copy()
    for local, tracked in mapping.items():
        out[organ == local] = tracked
    return out
