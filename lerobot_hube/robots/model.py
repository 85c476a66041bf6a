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
        self._keypoint_kinematics = KeypointKinematics(self)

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

    def keypoint_poses(self, q: np.ndarray) -> np.ndarray:
        """The 11 keypoint poses (11, 7) [xyz m, qxyzw with w >= 0] in the pelvis frame at ``q`` (nq,).

        Joint forward kinematics, then one matmul for every keypoint (:class:`KeypointKinematics`):
        this is on the closed loop's hot path. Not thread-safe (one shared ``pin.Data``); build a
        ``KeypointKinematics(robot)`` per thread instead.
        """
        return self._keypoint_kinematics(q)

    def keypoint_trajectory(self, qs: np.ndarray) -> np.ndarray:
        """Keypoint poses (T, 11, 7) along a joint trajectory (T, nq)."""
        return np.stack([self._keypoint_kinematics(q) for q in np.atleast_2d(qs)])

    def body_parameters(self) -> BodyParameters:
        rest = self.keypoint_poses(self.q_rest)
        lengths = bone_lengths(rest)
        return BodyParameters(
            name=self.spec.name,
            bone_lengths={b.name: float(lengths[i]) for i, b in enumerate(BONES)},
            bone_types={b.name: b.type for b in BONES},
            rest_keypoints=rest,
        )


def joint_placement_views(model: pin.Model, data: pin.Data) -> list[np.ndarray]:
    """Numpy views whose concatenation is every joint placement of ``data.oMi`` then a 1:
    (12 njoints + 1,), joint j's rotation column-major at 12 j, its translation at 12 j + 9.

    The bindings expose ``data.oMi`` by reference as one contiguous array of SE3 (12 doubles each),
    so a single strided view reads them all after each kinematics call, with no Python call per
    joint. The layout is checked here against the per-joint values (after a kinematics call at a
    non-trivial configuration); if it ever differs, one view per rotation and translation is used
    instead (the same values, slower).
    """
    oMi = data.oMi
    per_joint = [v for j in range(model.njoints) for v in (oMi[j].rotation.T.reshape(9), oMi[j].translation)]
    pin.forwardKinematics(model, data, pin.neutral(model) + 0.1)
    want = np.concatenate([*(np.array(v) for v in per_joint), [1.0]])
    whole = np.lib.stride_tricks.as_strided(per_joint[0], shape=(12 * model.njoints,), strides=(8,), writeable=False)
    for views in ([whole, np.ones(1)], [*per_joint, np.ones(1)]):
        if np.array_equal(np.concatenate(views), want):
            return views
    raise RuntimeError("pinocchio bindings no longer return data.oMi by reference")


class KeypointKinematics:
    """``robot.keypoint_poses(q)`` (11, 7) in a few numpy calls, for the closed loop's hot path.

    A keypoint on joint ``j`` with fixed placement ``(R_o, t_o)`` has, in the pelvis frame
    (base rotation ``R_B``, pelvis position ``p_pel``), position ``R_B^T (R_j t_o + p_j - p_pel)`` and
    rotation ``R_B^T R_j R_o``: both *linear* in the entries of the joint placement ``(R_j, p_j)``.
    ``data.oMi`` is one contiguous array of SE3 (rotation column-major, then translation: 12 doubles
    per joint) that the bindings expose by reference, so one strided view reads every placement
    (the trick of ``clik._Kinematics``; checked at construction, with a per-joint fallback) and one
    matmul ``[x, 1] @ A`` gives all 11 positions and rotation matrices. The quaternions follow
    Eigen's ``Quaternion(R)`` (trace branch, vectorised; a row with trace <= 0 goes through
    ``pin.Quaternion``), sign-canonical. Same values as :meth:`RobotModel.keypoint_poses` to
    round-off (the products are summed in another order). Not thread-safe: one per thread.
    """

    def __init__(self, robot: RobotModel):
        model = robot.model
        self.model = model
        self.data = model.createData()
        n = model.njoints
        self._views = joint_placement_views(model, self.data)
        # A (12 n + 1, 33 + 99): x[12 j + 3 c + a] = R_j[a, c], x[12 j + 9 + a] = p_j[a], x[-1] = 1.
        frames = model.frames
        rb, pel = robot.base_rotation, robot.pelvis_position
        amap = np.zeros((12 * n + 1, NUM_KEYPOINTS * 12))
        for k, (fp, fr) in enumerate(zip(robot.position_frame_ids, robot.rotation_frame_ids, strict=True)):
            jp, t_o = frames[fp].parentJoint, frames[fp].placement.translation
            cols = 3 * k + np.arange(3)  # position b of keypoint k
            for a in range(3):
                for c in range(3):
                    amap[12 * jp + 3 * c + a, cols] += rb[a] * t_o[c]
                amap[12 * jp + 9 + a, cols] += rb[a]
            amap[-1, cols] = -(pel @ rb)
            jr, r_o = frames[fr].parentJoint, frames[fr].placement.rotation
            base = 3 * NUM_KEYPOINTS + 9 * k  # rotation entry (r, s) of keypoint k at base + 3 r + s
            for a in range(3):
                for c in range(3):
                    amap[12 * jr + 3 * c + a, base : base + 9] += np.outer(rb[a], r_o[c]).ravel()
        self._A = amap

    def _placements(self) -> np.ndarray:
        return np.concatenate(self._views)

    def __call__(self, q: np.ndarray) -> np.ndarray:
        """Keypoint poses (11, 7) [xyz m, qxyzw with w >= 0] in the pelvis frame at ``q`` (nq,)."""
        pin.forwardKinematics(self.model, self.data, np.asarray(q, dtype=np.float64))
        y = self._placements() @ self._A
        m = y[3 * NUM_KEYPOINTS :].reshape(NUM_KEYPOINTS, 9)  # row-major rotation matrices
        out = np.empty((NUM_KEYPOINTS, 7))
        out[:, :3] = y[: 3 * NUM_KEYPOINTS].reshape(NUM_KEYPOINTS, 3)
        # Eigen's Quaternion(R), trace > 0: w = sqrt(t + 1) / 2, (x, y, z) = (R21 - R12, ...) / (4 w).
        trace = m[:, 0] + m[:, 4] + m[:, 8]
        root = np.sqrt(np.maximum(trace, 0.0) + 1.0)
        out[:, 6] = 0.5 * root
        out[:, 3:6] = (m[:, _QUAT_PLUS] - m[:, _QUAT_MINUS]) * (0.5 / root)[:, None]
        if min(trace.tolist()) <= 0.0:  # rotations beyond 120 degrees: Eigen's other branch
            rows = np.flatnonzero(trace <= 0.0)
            mr = m[rows]
            # i = the largest diagonal entry (first on ties, as Eigen), j = i+1, k = i+2 (mod 3):
            # q_i = sqrt(R_ii - R_jj - R_kk + 1) / 2, then w, q_j, q_k from R_kj - R_jk, R_ji + R_ij,
            # R_ki + R_ik over 4 q_i.
            branch = np.argmax(mr[:, _DIAGONAL], axis=1)
            g = mr[np.arange(len(rows))[:, None], _BRANCH_GATHER[branch]]
            root = np.sqrt(g[:, 0] - g[:, 1] - g[:, 2] + 1.0)
            f = (0.5 / root)[:, None]
            quat = np.empty((len(rows), 4))
            quat[np.arange(len(rows))[:, None], _BRANCH_SLOTS[branch]] = np.column_stack(
                (0.5 * root, (g[:, 3] - g[:, 4]) * f[:, 0], (g[:, 5:8:2] + g[:, 6:9:2]) * f)
            )
            out[rows, 3:] = quat_canonical(quat)
        return out


_QUAT_PLUS = np.array([7, 2, 3])  # R21, R02, R10 of a row-major (9,) rotation
_QUAT_MINUS = np.array([5, 6, 1])  # R12, R20, R01
_DIAGONAL = np.array([0, 4, 8])


def _branch_tables() -> tuple[np.ndarray, np.ndarray]:
    """Per Eigen branch i: flat indices of (ii, jj, kk, kj, jk, ji, ij, ki, ik) and the xyzw slots
    of (q_i, w, q_j, q_k)."""
    gather, slots = [], []
    for i in range(3):
        j, k = (i + 1) % 3, (i + 2) % 3
        pairs = [(i, i), (j, j), (k, k), (k, j), (j, k), (j, i), (i, j), (k, i), (i, k)]
        gather.append([3 * a + b for a, b in pairs])
        slots.append([i, 3, j, k])
    return np.array(gather), np.array(slots)


_BRANCH_GATHER, _BRANCH_SLOTS = _branch_tables()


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
