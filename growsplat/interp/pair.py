"""One day pair: the older day's Gaussians carried along the field by the time fraction, their
appearance blended towards the newer day's (growsplat.interp, steps 2-4; the maths in
growsplat.kernels.interpolate)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from growsplat.deform.field import DeformationField, NodeGraph, bind
from growsplat.interp.config import InterpolateConfig, InterpolationError
from growsplat.interp.time_law import leaf_fraction
from growsplat.kernels import interpolate as kernels
from growsplat.register.knn import as_points, knn
from growsplat.splats import Splats
from growsplat.warp_runtime import init, warp_device

wp = init()


def _device_arrays(splats: Splats, device: str):
    s = splats.map(lambda t: t.detach().cpu())
    wd = warp_device(device)
    return (as_points(s.means.double().numpy(), device),
            wp.array(s.quats.double().numpy(), dtype=wp.vec4d, device=wd),
            as_points(s.log_scales.double().numpy(), device),
            wp.array(s.sh.reshape(len(s), -1).float().numpy(), dtype=wp.float32, device=wd),
            wp.array(s.logit_opacities.float().numpy(), dtype=wp.float32, device=wd))  # fmt: skip


@dataclass(eq=False)
class PairInterpolator:
    """The older day's splats on their way to the newer day's (growsplat.interp), everything that
    does not depend on the time computed once: the field's nodes, the two days' skins, the partners.

    ``older``, ``newer``: the two days' splats in one frame (W in a run); ``field`` from the older
    to the newer; ``older_organ``, ``newer_organ`` (N,), (M,) organ ids per Gaussian (None: all
    linear); ``curves`` leaf id -> LeafCurve, ``span_days`` (a, b) the two days [days on the
    curves' clock].
    """

    older: Splats
    newer: Splats
    field: DeformationField
    config: InterpolateConfig = InterpolateConfig()
    device: str = "cpu"
    older_organ: np.ndarray | None = None
    newer_organ: np.ndarray | None = None
    curves: dict | None = None
    span_days: tuple[float, float] = (0.0, 1.0)

    def __post_init__(self):
        if self.older.sh_degree != self.newer.sh_degree:
            raise InterpolationError(f"the two days' splats have SH degrees {self.older.sh_degree} and "
                                     f"{self.newer.sh_degree}; train both days with one recon.sh_degree")
        wd = warp_device(self.device)
        T = np.asarray(self.field.T, dtype=np.float64)
        graph, state = self.field.graph, self.field.state
        J = len(graph)
        pos, quat, shift = (wp.empty(J, dtype=t, device=wd) for t in (wp.vec3d, wp.quatd, wp.vec3d))
        wp.launch(kernels.source_nodes_kernel, dim=J,
                  inputs=[as_points(graph.positions, self.device), *state.on_device(self.device)[:2],
                          wp.mat33d(T[:3, :3]), wp.vec3d(*T[:3, 3])],
                  outputs=[pos, quat, shift], device=wd)  # fmt: skip
        self._nodes = (pos, quat, shift, wp.array(state.log_scales, dtype=wp.float64, device=wd))
        older_means = self.older.means.detach().cpu().double().numpy()
        newer_means = self.newer.means.detach().cpu().double().numpy()
        self._older = _device_arrays(self.older, self.device)
        self._newer = _device_arrays(self.newer, self.device)
        # The newer Gaussians are bound to the nodes where the field moved them (the older ones to
        # the nodes as they were): each goes back with the nodes around it on the newer day.
        self._older_skin = bind(NodeGraph(pos.numpy(), graph.offsets, graph.neighbours, graph.sigma), older_means,
                                self.device)  # fmt: skip
        self._newer_skin = bind(NodeGraph(pos.numpy() + shift.numpy(), graph.offsets, graph.neighbours, graph.sigma),
                                newer_means, self.device)  # fmt: skip
        leaves = sorted(self.curves or {})
        self._leaves = leaves
        self._older_slot = self._slots(self.older_organ, len(self.older))
        self._newer_slot = self._slots(self.newer_organ, len(self.newer))
        radius = self.config.match_radius * graph.sigma
        ends = self._move(np.ones(1 + len(leaves)), older=True)[0]
        self.partner = knn(newer_means, 1, ends, radius, self.device)[0][:, 0].astype(np.int32)
        self.newcomer = np.ones(len(self.newer), dtype=np.int32)
        self.newcomer[self.partner[self.partner >= 0]] = 0

    def _slots(self, organ: np.ndarray | None, n: int) -> "wp.array":
        slot = np.zeros(n, dtype=np.int32)
        if organ is not None and self._leaves:
            lookup = {leaf: i + 1 for i, leaf in enumerate(self._leaves)}
            slot = np.array([lookup.get(int(o), 0) for o in organ], dtype=np.int32)
        return wp.array(slot, dtype=wp.int32, device=warp_device(self.device))

    def fractions(self, tau: float) -> np.ndarray:
        """The table of time fractions each Gaussian reads its own from, at linear fraction ``tau``
        (0 on the older day, 1 on the newer): slot 0 linear, then one per leaf with a curve."""
        a, b = self.span_days
        t = a + tau * (b - a)
        per_leaf = [leaf_fraction(self.curves[leaf], t, a, b) for leaf in self._leaves]
        return np.array([tau, *per_leaf], dtype=np.float64)

    def _move(self, slot_tau: np.ndarray, older: bool):
        """Means, quaternions and log-scales of the older Gaussians carried forward to their
        fractions, or of the newer ones carried back (``older`` False)."""
        wd = warp_device(self.device)
        means, quats, log_scales = (self._older if older else self._newer)[:3]
        skin = self._older_skin if older else self._newer_skin
        n = len(means)
        out = (wp.empty(n, dtype=wp.vec3d, device=wd), wp.empty(n, dtype=wp.vec4d, device=wd),
               wp.empty(n, dtype=wp.vec3d, device=wd))  # fmt: skip
        if n:
            wp.launch(kernels.move_kernel, dim=n,
                      inputs=[means, quats, log_scales, self._older_slot if older else self._newer_slot,
                              wp.array(slot_tau, dtype=wp.float64, device=wd), 0.0 if older else 1.0, skin.nodes,
                              skin.weights, *self._nodes],
                      outputs=list(out), device=wd)  # fmt: skip
        return tuple(a.numpy() for a in out)

    def at(self, tau: float) -> Splats:
        """The interpolated splats at linear fraction ``tau`` (CPU tensors, float32): the moved older
        Gaussians (those with opacity left), then the newer ones fading in, carried back to tau."""
        return self.at_fractions(self.fractions(tau))

    def at_fractions(self, fractions: np.ndarray) -> Splats:
        """The interpolated splats for a table of :meth:`fractions` (any fraction per slot)."""
        wd = warp_device(self.device)
        slot_tau = wp.array(fractions, dtype=wp.float64, device=wd)
        means, quats, log_scales = self._move(fractions, older=True)
        back = self._move(fractions, older=False)
        sh, logits = self._older[3:]
        new_sh, new_logits = self._newer[3:]
        n, m = len(self.older), len(self.newer)
        out_sh = wp.empty(sh.shape, dtype=wp.float32, device=wd)
        out_logits, keep = wp.empty(n, dtype=wp.float32, device=wd), wp.empty(n, dtype=wp.int32, device=wd)
        fade_logits, fade_keep = wp.empty(m, dtype=wp.float32, device=wd), wp.empty(m, dtype=wp.int32, device=wd)
        if n:
            wp.launch(kernels.blend_kernel, dim=n,
                      inputs=[sh, logits, wp.array(self.partner, dtype=wp.int32, device=wd), new_sh, new_logits,
                              self._older_slot, slot_tau],
                      outputs=[out_sh, out_logits, keep], device=wd)  # fmt: skip
        if m:
            wp.launch(kernels.fade_in_kernel, dim=m,
                      inputs=[new_logits, wp.array(self.newcomer, dtype=wp.int32, device=wd), self._newer_slot,
                              slot_tau],
                      outputs=[fade_logits, fade_keep], device=wd)  # fmt: skip
        K = self.older.sh.shape[1]
        moved = Splats(torch.from_numpy(means).float(), torch.from_numpy(quats).float(),
                       torch.from_numpy(log_scales).float(), torch.from_numpy(out_logits.numpy()),
                       *_split_sh(torch.from_numpy(out_sh.numpy()).reshape(n, K, 3)))  # fmt: skip
        newer = self.newer.map(lambda t: t.detach().cpu().float())
        arriving = Splats(*(torch.from_numpy(a).float() for a in back), torch.from_numpy(fade_logits.numpy()),
                          newer.sh_dc, newer.sh_rest)  # fmt: skip
        return concatenate(moved.select(torch.from_numpy(keep.numpy() == 1)),
                           arriving.select(torch.from_numpy(fade_keep.numpy() == 1)))

    def counts(self) -> dict:
        """Partnered and unpartnered Gaussians of the two days."""
        return {"older_gaussians": len(self.older), "newer_gaussians": len(self.newer),
                "partnered": int((self.partner >= 0).sum()), "fading_out": int((self.partner < 0).sum()),
                "fading_in": int(self.newcomer.sum())}  # fmt: skip


def _split_sh(sh: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    return sh[:, 0].contiguous(), sh[:, 1:].contiguous()


def concatenate(*parts: Splats) -> Splats:
    """One set of Gaussians from several of one SH degree, in order."""
    return Splats(**{name: torch.cat([p.tensors()[name] for p in parts]) for name in parts[0].tensors()})


def organ_of(points: np.ndarray, organs_ply: Path, radius_m: float, device: str = "cpu") -> np.ndarray:
    """(N,) organ id of each point's nearest labelled point of ``organs_ply`` within ``radius_m``
    (growsplat.organs.UNASSIGNED beyond)."""
    from growsplat.io.cloud_io import read_labelled_cloud_ply
    from growsplat.organs import UNASSIGNED

    cloud, organ = read_labelled_cloud_ply(organs_ply)
    index = knn(cloud.points, 1, points, radius_m, device)[0][:, 0]
    return np.where(index >= 0, organ[np.maximum(index, 0)], UNASSIGNED).astype(np.int32)
