"""Non-rigid growth between captures: T P + d with d bounded by beta (the paper's transformation model).

``solve_growth`` finds the embedded deformation graph that carries the older capture onto the newer
after the rigid registration; ``DeformationField`` evaluates it at any point and reads and writes
``deformation.npz``.
"""

from growsplat.deform.field import DeformationField, FieldFileError, NodeGraph, NodeState
from growsplat.deform.solve import DeformConfig, DeformationError, GrowthResult, solve_growth

__all__ = [
    "DeformConfig",
    "DeformationError",
    "DeformationField",
    "FieldFileError",
    "GrowthResult",
    "NodeGraph",
    "NodeState",
    "solve_growth",
]
