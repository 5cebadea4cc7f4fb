"""Leaf ids from day to day (growsplat.traits.track) on hand-made leaf sets in one frame."""

from __future__ import annotations

import numpy as np

from growsplat import organs
from growsplat.traits.track import relabel, track_leaves, tracking_radius

SPACING_M = 0.002  # about a trained cloud's point spacing


def strip(base, direction, length_m: float, width_m: float = 0.01) -> np.ndarray:
    """Points (N, 3) [m] on a flat strip from ``base`` along ``direction``, SPACING_M apart (across
    it horizontally; a vertical strip spans x)."""
    direction = np.asarray(direction, dtype=np.float64) / np.linalg.norm(direction)
    across = np.cross(direction, [0.0, 0.0, 1.0])
    across = across / np.linalg.norm(across) if np.linalg.norm(across) > 1e-9 else np.array([1.0, 0.0, 0.0])
    s, w = np.meshgrid(np.arange(0.0, length_m, SPACING_M), np.arange(-width_m / 2, width_m / 2, SPACING_M))
    return np.asarray(base) + s.reshape(-1, 1) * direction + w.reshape(-1, 1) * across


def plant(leaves: list[tuple], stem_height_m: float) -> tuple[np.ndarray, np.ndarray]:
    """A stem along z and one strip per (insertion height [m], azimuth [rad], length [m][, rise])
    (rise: the strip's slope, default 0.3), organ ids 1, 2, ... in list order (as a segmentation
    numbers them)."""
    parts = [strip([0, 0, 0], [0, 0, 1], stem_height_m, 0.004)]
    for z, azimuth, length, *rise in leaves:
        parts.append(strip([0, 0, z], [np.cos(azimuth), np.sin(azimuth), rise[0] if rise else 0.3], length))
    organ = np.concatenate([np.full(len(p), i, dtype=np.int32) for i, p in enumerate(parts)])
    return np.concatenate(parts), organ


def test_grown_and_shifted_leaves_keep_their_ids_and_a_new_leaf_gets_the_next():
    before, before_organ = plant([(0.02, 0.0, 0.06), (0.04, 2.4, 0.04)], 0.05)
    before_organ = relabel(before_organ, {1: 3, 2: 5})  # tracked ids of earlier days, not 1..n
    # A day later: both leaves 30 % longer, the whole plant 1.5 mm off (registration), a new leaf
    # above, and the segmentation numbering them in another order than the day before.
    after, organ = plant([(0.04, 2.4, 0.052), (0.02, 0.0, 0.078), (0.06, -2.0, 0.02)], 0.07)
    after = after + [0.0015, -0.001, 0.0005]
    radius = tracking_radius(after)
    assert 0.005 < radius < 0.02
    ids = track_leaves(before, before_organ, after, organ, radius, next_id=6)
    assert ids == {1: 5, 2: 3, 3: 6}
    tracked = relabel(organ, ids)
    assert sorted(np.unique(tracked).tolist()) == [organs.STEM, 3, 5, 6]
    assert (tracked[organ == organs.STEM] == organs.STEM).all()


def test_vanished_leaves_free_no_id_and_a_leaf_where_none_was_is_new():
    before, before_organ = plant([(0.02, 0.0, 0.06), (0.04, 2.4, 0.04), (0.05, -2.0, 0.03)], 0.06)
    # Leaves 2 and 3 are gone (lost from view); a leaf above them, on the other side, is new.
    after, organ = plant([(0.02, 0.0, 0.065), (0.062, 1.0, 0.03)], 0.07)
    organ[:20] = organs.UNASSIGNED
    ids = track_leaves(before, before_organ, after, organ, 0.008, next_id=4)
    assert ids == {1: 1, 2: 4}
    assert (relabel(organ, ids)[:20] == organs.UNASSIGNED).all()


def test_the_youngest_leaf_keeps_its_id_when_the_grown_stem_covers_its_base():
    from growsplat.register.knn import knn

    # The day before, the young leaf stands almost along the axis; a day later the stem has grown
    # through that place and the leaf leaves it higher up.
    before, before_organ = plant([(0.02, 0.0, 0.06), (0.035, 1.0, 0.012, 4.0)], 0.036)
    after, organ = plant([(0.02, 0.0, 0.065), (0.045, 1.0, 0.03)], 0.06)
    young = before[before_organ == 2]
    nearest = organ[knn(after, 1, queries=young)[0][:, 0]]
    assert np.mean(nearest == organs.STEM) > 0.7  # what the young leaf's points land on
    assert track_leaves(before, before_organ, after, organ, 0.015, next_id=3) == {1: 1, 2: 2}


def test_a_leaf_keeps_its_id_against_a_fragment_split_off_it_the_day_before():
    # The day before, the segmentation cut a sliver off leaf 2 as a leaf of its own (id 2; the
    # leaf is 3). Both land wholly on the leaf the next day: the leaf, bringing more points, wins.
    leaf = strip([0, 0, 0.04], [np.cos(2.4), np.sin(2.4), 0.3], 0.04)
    sliver = strip([0, 0, 0.04], [np.cos(2.4), np.sin(2.4), 0.3], 0.006, 0.004) + [0.0, 0.0, 0.001]
    before, before_organ = plant([(0.02, 0.0, 0.06)], 0.05)
    before = np.concatenate([before, sliver, leaf])
    before_organ = np.concatenate([before_organ, np.full(len(sliver), 2), np.full(len(leaf), 3)]).astype(np.int32)
    after, organ = plant([(0.02, 0.0, 0.065), (0.04, 2.4, 0.05)], 0.06)
    assert track_leaves(before, before_organ, after, organ, 0.01, next_id=4) == {1: 1, 2: 3}


def test_the_first_day_numbers_its_leaves_from_next_id():
    after, organ = plant([(0.02, 0.0, 0.06), (0.04, 2.4, 0.04)], 0.05)
    assert track_leaves(np.zeros((0, 3)), np.zeros(0, np.int32), after, organ, 0.01, next_id=1) == {1: 1, 2: 2}
