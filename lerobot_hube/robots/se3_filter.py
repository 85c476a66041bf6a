"""SE(3) interpolation filter on incoming keypoint targets (the paper smooths poses before the CLIK).

Per keypoint ``k`` the filter keeps a pose ``M_k`` and moves it a fraction ``alpha`` of the way
towards each new target ``T_k`` along the SE(3) geodesic (Pinocchio's ``SE3.Interpolate``)::

    M_k <- M_k exp(alpha log(M_k^-1 T_k))

This is first-order exponential smoothing on the group: rotation and translation are blended
together (a screw motion), no quaternion sign or Euler-angle artefacts. ``alpha`` in (0, 1] is the
smoothing factor: ``1`` passes targets through unchanged; smaller values smooth more. At a frame
period ``dt`` (s) the filter's time constant is ``tau = -dt / ln(1 - alpha)`` (``alpha = 0.5`` at
30 fps: 48 ms) and a target moving at constant speed is followed with a lag of ``(1 - alpha) / alpha``
frames (one frame at ``alpha = 0.5``). :meth:`SE3Filter.alpha_for_time_constant` converts.

The first call after construction or :meth:`SE3Filter.reset` returns the targets unchanged.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from lerobot_hube.skeleton import NUM_KEYPOINTS, PoseError, canonicalize_poses, validate_poses


class SE3Filter:
    """Exponential smoothing of ``(K, 7)`` pose targets (xyz m, quaternion xyzw) on SE(3), per keypoint."""

    def __init__(self, alpha: float = 0.5, num_keypoints: int = NUM_KEYPOINTS):
        if not 0.0 < alpha <= 1.0 or not math.isfinite(alpha):
            raise ValueError(f"SE3Filter: alpha must be in (0, 1] (1 = no smoothing), got {alpha}")
        self.alpha = float(alpha)
        self.num_keypoints = num_keypoints
        self._state: list[pin.SE3] | None = None

    @staticmethod
    def alpha_for_time_constant(tau: float, dt: float) -> float:
        """Smoothing factor giving time constant ``tau`` (s) at frame period ``dt`` (s)."""
        if tau <= 0.0:
            return 1.0
        return 1.0 - math.exp(-dt / tau)

    def reset(self) -> None:
        """Forget the filtered state: the next call passes its targets through."""
        self._state = None

    def __call__(self, poses: np.ndarray) -> np.ndarray:
        """Filter one frame of targets ``(K, 7)`` (or flat ``(7K,)``); returns the smoothed ``(K, 7)``.

        Raises :class:`lerobot_hube.skeleton.PoseError` on a wrong shape, NaN or non-unit quaternions.
        """
        arr = validate_poses(poses, self.num_keypoints, what="SE3Filter targets")
        if arr.size != self.num_keypoints * 7:
            raise PoseError(
                f"SE3Filter targets: expected one frame ({self.num_keypoints}, 7), got {np.shape(poses)}; "
                "filter a sequence frame by frame"
            )
        arr = canonicalize_poses(arr.reshape(self.num_keypoints, 7))  # exactly unit quaternions for Pinocchio
        targets = [pin.XYZQUATToSE3(row) for row in arr]
        if self._state is None or self.alpha == 1.0:
            self._state = targets
            return arr
        interp = pin.SE3.Interpolate
        a = self.alpha
        self._state = [interp(m, t, a) for m, t in zip(self._state, targets, strict=True)]
        return canonicalize_poses(np.array([pin.SE3ToXYZQUAT(m) for m in self._state]))
