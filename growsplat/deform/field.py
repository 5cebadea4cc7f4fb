"""The deformation field of growth between two captures: a rigid T followed by an embedded graph.

A point p of the older capture (SOURCE frame) moves to D(T p) on the newer one (TARGET frame):
T is the rigid registration, D the embedded deformation graph of growsplat.kernels.deform, whose
nodes sit on the rigidly moved older plant. The non-rigid displacement of p is d = D(T p) - T p,
the d_k of the paper's T_k P_k + d_k.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from growsplat.geometry import transform_points
from growsplat.kernels import deform as deform_kernels
from growsplat.register.knn import as_points, knn
from growsplat.warp_runtime import init, warp_device

wp = init()

FIELD_FORMAT = "growsplat.deformation/1"


class FieldFileError(ValueError):
    """A deformation.npz that is missing, not ours, or damaged; the message names the file."""


@dataclass(frozen=True, eq=False)
class NodeGraph:
    """Graph nodes (J, 3) [m, TARGET frame] and their undirected edges in CSR (offsets (J + 1,),
    neighbours (E,)); ``sigma`` [m] the skinning width (the node spacing)."""

    positions: np.ndarray
    offsets: np.ndarray
    neighbours: np.ndarray
    sigma: float

    def __len__(self) -> int:
        return len(self.positions)

    def edges(self) -> tuple[np.ndarray, np.ndarray]:
        """(from, to) of every directed half-edge."""
        return np.repeat(np.arange(len(self), dtype=np.int32), np.diff(self.offsets)), self.neighbours


@dataclass(frozen=True, eq=False)
class Skin:
    """Each point's K nodes (N, K) int32 and weights (N, K) float64 (rows sum to 1), on a device."""

    nodes: "wp.array"
    weights: "wp.array"


def bind(graph: NodeGraph, points: np.ndarray, device: str = "cpu") -> Skin:
    """Skinning of ``points`` (N, 3) [m, TARGET frame]: each to its nearest node and the nearest of
    that node's graph neighbours (kernels.deform.skin_kernel)."""
    wd = warp_device(device)
    owner = knn(graph.positions, 1, points, device=device)[0][:, 0].astype(np.int32)
    n = len(points)
    nodes = wp.empty((n, deform_kernels.K_NODES), dtype=wp.int32, device=wd)
    weights = wp.empty((n, deform_kernels.K_NODES), dtype=wp.float64, device=wd)
    if n:
        wp.launch(
            deform_kernels.skin_kernel,
            dim=n,
            inputs=[
                as_points(points, device),
                wp.array(owner, dtype=wp.int32, device=wd),
                as_points(graph.positions, device),
                wp.array(graph.offsets.astype(np.int32), dtype=wp.int32, device=wd),
                wp.array(graph.neighbours.astype(np.int32), dtype=wp.int32, device=wd),
                float(graph.sigma),
            ],
            outputs=[nodes, weights],
            device=wd,
        )
    return Skin(nodes, weights)


@dataclass(frozen=True, eq=False)
class NodeState:
    """Per-node rotations (J, 3, 3), translations (J, 3) [m] and log-scales (J,)."""

    rotations: np.ndarray
    translations: np.ndarray
    log_scales: np.ndarray

    @staticmethod
    def identity(count: int) -> "NodeState":
        return NodeState(np.tile(np.eye(3), (count, 1, 1)), np.zeros((count, 3)), np.zeros(count))

    def on_device(self, device: str) -> tuple["wp.array", "wp.array", "wp.array"]:
        wd = warp_device(device)
        return (
            wp.array(self.rotations, dtype=wp.mat33d, device=wd),
            wp.array(self.translations, dtype=wp.vec3d, device=wd),
            wp.array(self.log_scales, dtype=wp.float64, device=wd),
        )


def deform(graph: NodeGraph, state: NodeState, skin: Skin, points: "wp.array", device: str = "cpu") -> "wp.array":
    """D(points) for points bound by ``skin`` (vec3d array [m], TARGET frame)."""
    wd = warp_device(device)
    out = wp.empty(len(points), dtype=wp.vec3d, device=wd)
    if len(points):
        rotations, translations, log_scales = state.on_device(device)
        wp.launch(
            deform_kernels.deform_kernel,
            dim=len(points),
            inputs=[points, skin.nodes, skin.weights, as_points(graph.positions, device), rotations, translations,
                    log_scales],
            outputs=[out],
            device=wd,
        )
    return out


@dataclass(frozen=True, eq=False)
class DeformationField:
    """Growth from SOURCE (older capture) to TARGET (newer): p -> D(T p) (module doc).

    ``T`` 4x4 rigid SOURCE -> TARGET; ``graph`` and ``state`` the embedded deformation in the
    TARGET frame; ``beta`` [m^2] the bound on d^T d the solve was held to.
    """

    T: np.ndarray
    graph: NodeGraph
    state: NodeState
    beta: float

    def apply(self, points: np.ndarray, device: str = "cpu") -> np.ndarray:
        """(N, 3) points of SOURCE [m] moved into TARGET by T and the growth."""
        rigid = transform_points(self.T, np.asarray(points, dtype=np.float64).reshape(-1, 3))
        skin = bind(self.graph, rigid, device)
        return deform(self.graph, self.state, skin, as_points(rigid, device), device).numpy()

    def displacement(self, points: np.ndarray, device: str = "cpu") -> np.ndarray:
        """(N, 3) non-rigid part d = D(T p) - T p [m] of the given SOURCE points."""
        rigid = transform_points(self.T, np.asarray(points, dtype=np.float64).reshape(-1, 3))
        return self.apply(points, device) - rigid

    def save(self, path: str | os.PathLike) -> None:
        """Write ``path`` (.npz) atomically; :meth:`load` reads it back exactly."""
        from growsplat.io.atomic import atomic_path

        with atomic_path(path) as tmp, open(tmp, "wb") as f:
            np.savez(
                f,
                format=np.array(FIELD_FORMAT),
                transform=self.T,
                beta=np.float64(self.beta),
                node_positions=self.graph.positions,
                node_offsets=self.graph.offsets,
                node_neighbours=self.graph.neighbours,
                sigma=np.float64(self.graph.sigma),
                rotations=self.state.rotations,
                translations=self.state.translations,
                log_scales=self.state.log_scales,
            )

    @staticmethod
    def load(path: str | os.PathLike) -> "DeformationField":
        """A field written by :meth:`save`; FieldFileError naming the file otherwise."""
        try:
            with np.load(path, allow_pickle=False) as data:
                if str(data["format"]) != FIELD_FORMAT:
                    raise FieldFileError(f"{path}: not a growsplat deformation field (format {data['format']})")
                graph = NodeGraph(data["node_positions"], data["node_offsets"], data["node_neighbours"],
                                  float(data["sigma"]))
                state = NodeState(data["rotations"], data["translations"], data["log_scales"])
                return DeformationField(data["transform"], graph, state, float(data["beta"]))
        except FieldFileError:
            raise
        except (OSError, KeyError, ValueError) as exc:
            raise FieldFileError(f"{path}: cannot read a deformation field ({exc}); write it again with growsplat track") from exc
