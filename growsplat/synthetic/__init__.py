"""Synthetic growing plant: procedural mesh, growth over capture days, daily placements in the rig.

Ground truth for every later stage: ``plant_mesh`` gives the plant (and pot) of a capture day in
the plant frame P, ``placement`` the rigid transform T_rig_plant of that day's capture, and
``sample_surface`` area-weighted surface points with colours and normals, ``organ_truth`` the
traits of the stem, internodes and leaves (growsplat.organs); ``make_rig`` the 15-camera rig,
``render_day`` the Warp renderer and ``generate`` a whole plant folder on disk.
"""

from growsplat.synthetic.cameras import make_rig
from growsplat.synthetic.dataset import (
    GroundTruthDay,
    SyntheticConfig,
    day_labelled_point_cloud,
    day_point_cloud,
    generate,
    read_ground_truth,
)
from growsplat.synthetic.mesh import (
    PART_LEAF,
    PART_NAMES,
    PART_PETIOLE,
    PART_POT,
    PART_SOIL,
    PART_STEM,
    PLANT_PARTS,
    Mesh,
    read_mesh_ply,
    sample_surface,
    sample_surface_with_faces,
    write_mesh_ply,
    write_points_ply,
)
from growsplat.synthetic.plant import (
    GrowthParams,
    capture_ages_days,
    capture_dates,
    leaf_area_m2,
    leaf_count,
    organ_truth,
    placement,
    plant_height_m,
    plant_mesh,
)
from growsplat.synthetic.render import Shading, render_day

__all__ = [
    "GroundTruthDay",
    "GrowthParams",
    "Mesh",
    "PART_LEAF",
    "PART_NAMES",
    "PART_PETIOLE",
    "PART_POT",
    "PART_SOIL",
    "PART_STEM",
    "PLANT_PARTS",
    "Shading",
    "SyntheticConfig",
    "capture_ages_days",
    "capture_dates",
    "day_labelled_point_cloud",
    "day_point_cloud",
    "generate",
    "leaf_area_m2",
    "leaf_count",
    "make_rig",
    "organ_truth",
    "placement",
    "plant_height_m",
    "plant_mesh",
    "read_ground_truth",
    "read_mesh_ply",
    "render_day",
    "sample_surface",
    "sample_surface_with_faces",
    "write_mesh_ply",
    "write_points_ply",
]
