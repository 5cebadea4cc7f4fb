"""Registration across growth: splats to cloud, neighbours, coarse and fine alignment, temporal chain.

    cloud, counts = splats_to_cloud(splats)                 # filter trained splats
    result = register_pair(newer, older)                    # T_older_newer, result.ok
    seq = register_sequence(clouds, dates)                  # T_prev_k and T_W_k per day
    write_transforms(plant_out / "registration_chain.json", seq)  # what `growsplat register` writes

`growsplat run` writes its own transforms.json (pipeline.write_sequence), in another schema.
"""

import importlib

_WHERE = {
    "CoarseConfig": "coarse", "coarse_register": "coarse", "PlantFrame": "frame", "plant_frame": "frame",
    "SplatFilter": "filter", "splats_to_cloud": "filter", "GrowthModel": "fine", "ICPCriteria": "fine",
    "ICPLevel": "fine", "growth_icp": "fine", "icp": "fine", "icp_batch": "fine", "kiss_icp": "fine",
    "multiscale_icp": "fine", "estimate_normals": "knn", "knn": "knn", "radius_neighbors": "knn",
    "remove_outliers": "knn", "voxel_downsample": "knn", "PairConfig": "pair", "register_pair": "pair",
    "RegistrationResult": "result", "Sequence": "sequence", "register_sequence": "sequence",
    "world_from_first": "sequence", "write_transforms": "sequence",
}  # fmt: skip


def __getattr__(name: str):
    # Lazy, so that the CLI can read growsplat.register.methods without importing Warp and torch.
    if name not in _WHERE:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"growsplat.register.{_WHERE[name]}"), name)


__all__ = sorted(_WHERE)
