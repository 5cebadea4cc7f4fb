"""Synthetic growing plant: procedural mesh, growth over capture days, daily placements in the rig.

Ground truth for every later stage: ``plant_mesh`` gives the plant (and pot) of a capture day in
the plant frame P, ``placement`` the rigid transform T_rig_plant of that day's capture, and
``sample_surface`` area-weighted surface points with colours and normals, ``organ_truth`` the
traits of the stem, internodes and leaves (growsplat.organs); ``make_rig`` the 15-camera rig,
``render_day`` the Warp renderer and ``generate`` a whole plant folder on disk, as ideal or as
hard as a real rig's (``Realism``, presets ``REALISM``).
"""

from growsplat.lazy import lazy_exports

__getattr__, __all__ = lazy_exports(__name__, {
    "make_rig": "cameras",
    "GroundTruthDay": "dataset", "SyntheticConfig": "dataset", "day_labelled_point_cloud": "dataset",
    "day_point_cloud": "dataset", "generate": "dataset", "read_ground_truth": "dataset",
    "PART_LEAF": "mesh", "PART_NAMES": "mesh", "PART_PETIOLE": "mesh", "PART_POT": "mesh", "PART_SOIL": "mesh",
    "PART_STEM": "mesh", "PLANT_PARTS": "mesh", "Mesh": "mesh", "read_mesh_ply": "mesh", "sample_surface": "mesh",
    "sample_surface_with_faces": "mesh", "write_mesh_ply": "mesh", "write_points_ply": "mesh",
    "GrowthParams": "plant", "capture_ages_days": "plant", "capture_dates": "plant", "leaf_area_m2": "plant",
    "leaf_count": "plant", "motion_yaw": "plant", "organ_truth": "plant", "placement": "plant",
    "plant_height_m": "plant", "plant_mesh": "plant", "plant_mesh_at_age": "plant",
    "stance": "plant",
    "DEFAULT_REALISM": "realism", "REALISM": "realism", "Realism": "realism",
    "Shading": "render", "render_day": "render",
})  # fmt: skip
