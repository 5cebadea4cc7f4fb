"""Registration across growth: splats to cloud, neighbours, coarse and fine alignment, temporal chain.

    cloud, counts = splats_to_cloud(splats)                 # filter trained splats
    result = register_pair(newer, older)                    # T_older_newer, result.ok
    seq = register_sequence(clouds, dates)                  # T_prev_k and T_W_k per day
    write_transforms(plant_out / "registration_chain.json", seq)  # what `growsplat register` writes

`growsplat run` writes its own transforms.json (pipeline.write_sequence), in another schema.
"""

from growsplat.lazy import lazy_exports

__getattr__, __all__ = lazy_exports(__name__, {
    "CoarseConfig": "coarse", "coarse_register": "coarse", "PlantFrame": "frame", "plant_frame": "frame",
    "SplatFilter": "filter", "splats_to_cloud": "filter", "GrowthModel": "fine", "ICPCriteria": "fine",
    "ICPLevel": "fine", "growth_icp": "fine", "icp": "fine", "icp_batch": "fine", "kiss_icp": "fine",
    "multiscale_icp": "fine", "estimate_normals": "knn", "knn": "knn", "radius_neighbors": "knn",
    "remove_outliers": "knn", "voxel_downsample": "knn", "PairConfig": "pair", "register_pair": "pair",
    "RegistrationResult": "result", "Sequence": "sequence", "register_sequence": "sequence",
    "world_from_first": "sequence", "write_transforms": "sequence",
})  # fmt: skip
