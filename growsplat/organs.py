"""Organ ids and trait definitions: one source of truth for the generator's ground truth, the
segmentation and every table.

Organ ids (per point, ``organ`` property of labelled PLY files, int32):
  -1  unassigned (outliers, pot, soil, points no organ claims)
   0  the stem (main axis, base to top)
  1..n leaves, each its own instance (petiole, if any, and blade). The generator numbers them in
       order of emergence (leaf index k -> id k + 1); a run's ids follow the leaf from day to day.

Trait definitions (plant frame: z up along the stem, origin at the stem base; metres, degrees):
  plant_height_m        highest plant point above the stem base
  stem.length_m         along the stem axis from the base to the stem's top
  stem.base_diameter_m  the stem's diameter at its base
  leaf area_m2          one-sided area of the blade's curved surface (not a projection)
  leaf length_m         along the midrib from the insertion on the stem to the tip (petiole included)
  leaf max_width_m      largest straight distance across the blade, edge to edge, perpendicular to
                        the midrib
  leaf inclination_deg  elevation above the horizontal of the direction from the insertion to the
  leaf azimuth_deg      leaf's area centroid, and its azimuth (atan2(y, x), counter-clockwise from +x)
  insertion_height_m    height of the point where the leaf leaves the stem, above the stem base
  internode_lengths_m   differences of the sorted insertion heights (n - 1 values)
"""

UNASSIGNED = -1
STEM = 0
FIRST_LEAF = 1


def leaf_organ_id(leaf_index: int) -> int:
    """The organ id of the generator's leaf ``leaf_index`` (0 = first to emerge)."""
    return FIRST_LEAF + int(leaf_index)
