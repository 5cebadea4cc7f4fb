"""The registration methods a user chooses between (kept free of heavy imports for the CLI's --help).

FINE_METHODS and LEVELLING: see growsplat.register.pair.PairConfig, whose defaults are the first
entry of each.
"""

FINE_METHODS = {
    "growth": "yaw + shift with per-sector growth as nuisance, geometry + colour (default)",
    "upright": "yaw + shift, robust point-to-plane",
    "point_to_plane": "6 DoF point-to-plane",
    "colored": "6 DoF coloured ICP",
    "kiss": "KISS-ICP",
}
LEVELLING = {
    "conveyor": "growth axis from --up, stem base at the same height every day (default)",
    "frame": "growth axis from --up, height free",
    "axis": "stand each plant on its fitted stem axis nearest --up first (clouds in roughly upright frames)",
    "auto": "axis when both clouds have a good stem near --up and its answer passes the checks, else free",
    "free": "no shared frame: search every rotation, then 6-DoF ICP without a growth model (unrelated frames)",
}
