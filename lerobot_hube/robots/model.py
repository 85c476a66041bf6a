"""A robot's Pinocchio model with the 11 HPose keypoints attached, and its body parameters.

Keypoint frames. For keypoint ``k`` the spec names an orientation frame ``F_k`` and a position frame
``P_k`` with an offset ``o_k`` (m, in ``P_k``'s coordinates). Two operational frames are added to
the model: ``hube_pos_<k>`` on ``P_k`` at ``o_k`` and ``hube_rot_<k>`` on ``F_k`` rotated by the
calibration ``C_k = R_F(q_rest)^T R_B`` so that its orientation is ``R_B`` (the anatomical base
orientation) in the rest configuration. Keypoint poses are reported in the *pelvis frame*: origin at
the pelvis keypoint, axes ``R_B`` (z up, x forward, y left), so that at rest every keypoint
orientation is the identity, exactly as for a human in HPose::

    p_k(q) = R_B^T (p_P(q) + R_P(q) o_k - p_pelvis)
    R_k(q) = R_B^T R_F(q) C_k

The pelvis keypoint must be rigidly attached to the model root (legs are locked; the pelvis is
the base), so the pelvis frame does not move with ``q``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np
import pinocchio as pin

from lerobot_hube.robots.spec import GROUPS, RobotSpec, RobotSpecError, canonical_name, load_spec
from lerobot_hube.skeleton import (
    BONES,
    KEYPOINTS,
    NUM_KEYPOINTS,
    BoneType,
    bone_lengths,
    quat_canonical,
)


@dataclass(frozen=True)
class BodyParameters:
    """A body's shape as HPose needs it: bone lengths (m) and rest keypoint poses (pelvis frame)."""

    name: str
    bone_lengths: dict[str, float]
    bone_types: dict[str, BoneType]
    rest_keypoints: np.ndarray  # (11, 7)

    def as_dict(self) -> dict:
        return {
            "name": self.name,
            "bones": [
                {
                    "bone": name,
                    "type": str(self.bone_types[name]),
                    "length_m": round(self.bone_lengths[name], 6),
                }
                for name in self.bone_lengths
            ],
            "rest_keypoints": {
                k: [round(float(v), 6) for v in self.rest_keypoints[i]] for i, k in enumerate(KEYPOINTS)
            },
        }


class RobotModel:
    """Pinocchio model of one robot (fixed base at its root link), keypoint frames and joint groups."""

    def __init__(self, spec: RobotSpec):
        self.spec = spec
        urdf = spec.asset.urdf_path()
        try:
            self.model: pin.Model = pin.buildModelFromUrdf(str(urdf))
        except Exception as exc:  # Pinocchio raises plain RuntimeError/ValueError on bad files
            raise RobotSpecError(f"{spec.name}: Pinocchio could not read {urdf.name}: {exc}") from exc
        for j in range(1, self.model.njoints):
            if self.model.joints[j].nq != 1:
                raise RobotSpecError(
                    f"{spec.name}: joint '{self.model.names[j]}' has {self.model.joints[j].nq} position "
                    "coordinates; only 1-dof joints are supported"
                )
        self.joint_names: tuple[str, ...] = tuple(self.model.names[1:])
        self._joint_q = {n: self.model.joints[self.model.getJointId(n)].idx_q for n in self.joint_names}
        for group in GROUPS:
            for j in spec.groups[group]:
                if j not in self._joint_q:
                    raise RobotSpecError(f"{spec.name}: joint '{j}' of group '{group}' is not in the model")
        for j in spec.rest:
            if j not in self._joint_q:
                raise RobotSpecError(f"{spec.name}: rest joint '{j}' is not in the model")
        self.q_rest = self.q_from_dict(spec.rest)
        self.lower = self.model.lowerPositionLimit.copy()
        self.upper = self.model.upperPositionLimit.copy()
        bad = [
            n
            for n in spec.rest
            if not self.lower[self._joint_q[n]] - 1e-9 <= spec.rest[n] <= self.upper[self._joint_q[n]] + 1e-9
        ]
        if bad:
            raise RobotSpecError(f"{spec.name}: rest values outside the joint limits for {bad}")
        # R_B: the anatomical base axes (x forward, y left, z up) in the root link's coordinates.
        self.base_rotation = pin.rpy.rpyToMatrix(*spec.base_rpy)
        self._add_keypoint_frames()
        self.data = self.model.createData()

    # -- joints ------------------------------------------------------------------------------------
    @property
    def nq(self) -> int:
        return self.model.nq

    def joint_index(self, name: str) -> int:
        """Index of joint ``name`` in ``q``."""
        try:
            return self._joint_q[name]
        except KeyError:
            raise RobotSpecError(f"{self.spec.name}: no joint named '{name}'") from None

    def q_from_dict(self, values: dict[str, float], base: np.ndarray | None = None) -> np.ndarray:
        q = pin.neutral(self.model) if base is None else np.array(base, dtype=np.float64, copy=True)
        for name, v in values.items():
            q[self.joint_index(name)] = v
        return q

    def q_to_dict(self, q: np.ndarray) -> dict[str, float]:
        return {n: float(q[self._joint_q[n]]) for n in self.joint_names}

    def group_indices(self, group: str) -> np.ndarray:
        return np.array([self._joint_q[j] for j in self.spec.groups[group]], dtype=np.int64)

    # -- keypoints ---------------------------------------------------------------------------------
    def _frame_id(self, name: str, what: str) -> int:
        if not self.model.existFrame(name):
            raise RobotSpecError(f"{self.spec.name}: {what} frame '{name}' is not in the model")
        return self.model.getFrameId(name)

    def _add_keypoint_frames(self) -> None:
        model = self.model
        data = model.createData()
        pin.framesForwardKinematics(model, data, self.q_rest)
        pos_ids, rot_ids = [], []
        for k in KEYPOINTS:
            ks = self.spec.keypoints[k]
            pf = model.frames[self._frame_id(ks.position_frame, f"keypoint '{k}' position")]
            rf_id = self._frame_id(ks.frame, f"keypoint '{k}' orientation")
            rf = model.frames[rf_id]
            pos_place = pf.placement * pin.SE3(np.eye(3), np.asarray(ks.offset))
            calibration = data.oMf[rf_id].rotation.T @ self.base_rotation
            rot_place = rf.placement * pin.SE3(calibration, np.zeros(3))
            pos_ids.append(
                model.addFrame(pin.Frame(f"hube_pos_{k}", pf.parentJoint, pos_place, pin.FrameType.OP_FRAME))
            )
            rot_ids.append(
                model.addFrame(pin.Frame(f"hube_rot_{k}", rf.parentJoint, rot_place, pin.FrameType.OP_FRAME))
            )
        self.position_frame_ids = tuple(pos_ids)
        self.rotation_frame_ids = tuple(rot_ids)
        pelvis = KEYPOINTS.index("pelvis")
        if model.frames[pos_ids[pelvis]].parentJoint != 0 or model.frames[rot_ids[pelvis]].parentJoint != 0:
            raise RobotSpecError(
                f"{self.spec.name}: the pelvis keypoint must be rigidly attached to the model root"
            )
        data = model.createData()
        pin.framesForwardKinematics(model, data, self.q_rest)
        self.pelvis_position = data.oMf[pos_ids[pelvis]].translation.copy()
        # Keypoint frame = parent joint placement * fixed frame placement: the tables for that product.
        frames = model.frames
        pos_joints = [frames[f].parentJoint for f in pos_ids]
        rot_joints = [frames[f].parentJoint for f in rot_ids]
        self._kp_joints = sorted(set(pos_joints) | set(rot_joints))
        slot = {j: i for i, j in enumerate(self._kp_joints)}
        self._kp_pos_slot = np.array([slot[j] for j in pos_joints])
        self._kp_rot_slot = np.array([slot[j] for j in rot_joints])
        self._kp_pos_local = np.array([np.append(frames[f].placement.translation, 1.0) for f in pos_ids])
        self._kp_rot_local = np.array([frames[f].placement.rotation for f in rot_ids])

    def keypoint_poses(self, q: np.ndarray, data: pin.Data | None = None) -> np.ndarray:
        """The 11 keypoint poses (11, 7) [xyz, qxyzw] in the pelvis frame for configuration ``q``.

        Runs ``forwardKinematics`` (joint placements only) on ``data`` (default: the model's own) and
        composes the fixed keypoint-frame placements in numpy: this is on the closed loop's hot
        path, where one Python call per frame placement would cost more than the kinematics.
        """
        data = self.data if data is None else data
        pin.forwardKinematics(self.model, data, np.asarray(q, dtype=np.float64))
        return self.keypoint_poses_from_data(data)

    def keypoint_poses_from_data(self, data: pin.Data) -> np.ndarray:
        """Keypoint poses from joint placements (``data.oMi``) already computed in ``data``."""
        placements = np.array([data.oMi[j].homogeneous for j in self._kp_joints])  # (U, 4, 4)
        pos = np.einsum("kij,kj->ki", placements[self._kp_pos_slot], self._kp_pos_local)[:, :3]
        rot = placements[self._kp_rot_slot, :3, :3] @ self._kp_rot_local
        out = np.empty((NUM_KEYPOINTS, 7))
        rb = self.base_rotation
        out[:, :3] = (pos - self.pelvis_position) @ rb  # R_B^T (p - p_pelvis), row-wise
        rot = rb.T @ rot
        out[:, 3:] = quat_canonical(np.array([pin.Quaternion(r).coeffs() for r in rot]))
        return out

    def keypoint_trajectory(self, qs: np.ndarray) -> np.ndarray:
        """Keypoint poses (T, 11, 7) along a joint trajectory (T, nq)."""
        data = self.model.createData()
        return np.stack([self.keypoint_poses(q, data) for q in np.atleast_2d(qs)])

    def body_parameters(self) -> BodyParameters:
        rest = self.keypoint_poses(self.q_rest)
        lengths = bone_lengths(rest)
        return BodyParameters(
            name=self.spec.name,
            bone_lengths={b.name: float(lengths[i]) for i, b in enumerate(BONES)},
            bone_types={b.name: b.type for b in BONES},
            rest_keypoints=rest,
        )


def load_robot(name: str) -> RobotModel:
    """The :class:`RobotModel` of robot ``name`` (cached: built once per process; aliases such as
    ``gr1`` give the same object as their target)."""
    return _load_robot(canonical_name(name))


@cache
def _load_robot(name: str) -> RobotModel:
    return RobotModel(load_spec(name))


def body_parameters(name: str) -> BodyParameters:
    """Bone lengths and rest keypoints of robot ``name``, from forward kinematics of its model."""
    return load_robot(name).body_parameters()
