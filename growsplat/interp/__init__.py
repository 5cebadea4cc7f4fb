"""The plant at any time between two registered days: the older day's Gaussians carried along the
newer day's growth field by the time fraction (the paper's future work, issue 15).

For a time t between two consecutive registered days a and b of a run (both splats in W, and b's
deformation.npz the field from a to b in W):

1. **Time fraction.** tau = (t - a) / (b - a) (linear law), or per leaf along its fitted logistic
   growth curve f (``leaves.csv``: length over the days): tau = (f(t) - f(a)) / (f(b) - f(a)), so
   the gap's growth comes when the curve says (early for a leaf past its fast phase). The stem, the
   unassigned Gaussians and leaves seen on fewer than three days keep the linear law. A Gaussian
   belongs to the organ of its nearest point in the day's organs.ply (within a node spacing).
2. **Motion.** Every older Gaussian moves along the field at its tau (growsplat.kernels.interpolate:
   nodes slerped from the identity, translations and log-scales scaled by tau; rotations turned by
   the field's local rotation, log-scales grown by its local log-scale). tau = 0 gives the older
   splats exactly; tau = 1 puts every mean where DeformationField.apply puts it.
3. **Correspondence.** Moved all the way (tau = 1), an older Gaussian's partner is the nearest newer
   Gaussian within ``match_radius`` node spacings (Warp kNN). A newer Gaussian that is no older
   Gaussian's partner has no counterpart: new tissue (a new leaf, a grown tip), or tissue that the
   older day covered with fewer Gaussians (a young leaf's few Gaussians spread over its grown
   blade; counting any moved older Gaussian nearby as its counterpart left such a blade in
   fragments: 12 dB below the newer day's own splats at tau = 1 on a generated plant).
4. **Appearance.** A partnered Gaussian blends its SH coefficients and opacity towards its
   partner's; an older Gaussian without one fades out (its opacity times 1 - tau: tissue the newer
   day does not show, hidden or lost); a newer Gaussian without a counterpart fades in (opacity
   times tau), carried back along the field to where its tissue was at tau (each node's map undone
   and redone to tau), so a growing organ fades in at its size of the moment. The higher SH bands
   are blended, not rotated by the local rotation: the blend ends on the partner's, which are
   already in the newer day's orientation.

Limits: a Gaussian's covariance follows the field's local rotation and isotropic growth only; the
anisotropic stretch of tissue between nodes that move apart is not applied to its shape. A time
exactly on an observed day gives that day's splats as trained.
"""

from growsplat.interp.config import TIME_LAWS, InterpolateConfig, InterpolationError
from growsplat.interp.pair import PairInterpolator, concatenate, organ_of
from growsplat.interp.run import RunSequence, Span, daily_plants, daily_times
from growsplat.interp.time_law import (
    TIME_FORMAT,
    LeafCurve,
    day_time,
    days_between,
    fit_logistic,
    label,
    leaf_fraction,
    parse_time,
    read_leaf_curves,
)

__all__ = [
    "TIME_FORMAT",
    "TIME_LAWS",
    "InterpolateConfig",
    "InterpolationError",
    "LeafCurve",
    "PairInterpolator",
    "RunSequence",
    "Span",
    "concatenate",
    "daily_plants",
    "daily_times",
    "day_time",
    "days_between",
    "fit_logistic",
    "label",
    "leaf_fraction",
    "organ_of",
    "parse_time",
    "read_leaf_curves",
]
