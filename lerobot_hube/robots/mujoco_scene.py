"""A MuJoCo scene per robot, built at run time from the robot's URDF (the same file Pinocchio reads).

What the scene holds: the robot (every URDF link a body, visual meshes only), a floor, a light, a
``front`` camera framing the whole robot, and the robot's root placed so that it stands on the floor
at its rest configuration and faces +x (the anatomical base of its spec). There is no free joint:
legs are locked, so the root is fixed at standing height.

URDF -> MJCF, in memory (nothing written into the installed asset package):

* mesh paths are made absolute (``package://`` URIs resolved against the spec's ``package_dirs``);
* ``<collision>`` elements are dropped (the scene is kinematic: we render and read frames, we never
  simulate contacts), and so are COLLADA (``.dae``) visuals, which MuJoCo cannot read. A robot that
  loses visuals this way gets thin "stick" cylinders from each link to its child joints instead, so a
  render still shows its pose (``RobotScene.dropped_meshes`` lists what was dropped);
* ``<compiler discardvisual="false" fusestatic="false">`` keeps visuals and every fixed link (the
  keypoint frames live on some of them), ``balanceinertia``/``boundmass``/``boundinertia`` make
  MuJoCo accept the massless or degenerate links some URDFs have.

Joint values cross from Pinocchio to MuJoCo by joint NAME (MuJoCo's joint order differs from
Pinocchio's for TALOS and the Fourier robots): ``RobotScene.qpos_index[i]`` is the MuJoCo ``qpos``
address of Pinocchio coordinate ``i``.

Keypoints in MuJoCo: a URDF link's frame is its MuJoCo body frame, so keypoint ``k`` is at
``x_b + R_b o_k`` on the body ``b`` of its position frame, and its orientation is ``R_b' C_k`` on the
body ``b'`` of its orientation frame (``C_k`` the calibration of :mod:`lerobot_hube.robots.model`).
Expressed in the pelvis frame exactly as Pinocchio does, they agree with
``RobotModel.keypoint_poses`` to round-off.
"""

from __future__ import annotations

import os

# Offscreen rendering needs a GL backend chosen before MuJoCo is imported; EGL works headless (Mesa
# llvmpipe on CPU-only machines). Respect an explicit choice (e.g. MUJOCO_GL=glfw on a desktop).
os.environ.setdefault("MUJOCO_GL", "egl")

import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin

from lerobot_hube.robots.model import RobotModel, load_robot
from lerobot_hube.robots.spec import RobotError, RobotSpec, RobotUsageError
from lerobot_hube.skeleton import KEYPOINTS, NUM_KEYPOINTS, matrix_to_quat

READABLE_MESHES = (".stl", ".obj", ".msh")
STICK_RADIUS = 0.012  # m, the cylinders that stand in for dropped meshes


class MujocoSceneError(RobotError):
    """A robot's URDF could not be turned into a MuJoCo scene."""


def resolve_mesh_uri(uri: str, urdf_dir: Path, package_dirs: list[Path]) -> Path | None:
    """Absolute path of a URDF mesh ``filename``; ``None`` if no candidate file exists.

    ``package://PKG/sub/file`` is looked up as ``d/PKG/sub/file``, ``d/sub/file``, ... for each package
    dir ``d`` (dropping leading components until a file exists); other paths are relative to the URDF.
    """
    if uri.startswith("file://"):
        uri = uri[len("file://") :]
    if not uri.startswith("package://"):
        path = Path(uri) if Path(uri).is_absolute() else (urdf_dir / uri)
        return path.resolve() if path.is_file() else None
    parts = Path(uri[len("package://") :]).parts
    for d in package_dirs:
        for k in range(len(parts)):
            candidate = d.joinpath(*parts[k:])
            if candidate.is_file():
                return candidate.resolve()
    return None


def _rpy_aligning_z(v: np.ndarray) -> tuple[float, float, float]:
    """URDF rpy (rad) of a rotation taking the z axis onto direction ``v`` (cylinders lie along z)."""
    z = v / np.linalg.norm(v)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    rpy = pin.rpy.matrixToRpy(np.column_stack((x, y, z)))
    return float(rpy[0]), float(rpy[1]), float(rpy[2])


def _add_sticks(root: ET.Element) -> None:
    """Give every link a thin cylinder to each child joint and a small sphere at its origin."""
    for link in root.findall("link"):
        _add_visual(link, "0 0 0", "0 0 0", ET.Element("sphere", radius=f"{1.6 * STICK_RADIUS}"))
    links = {link.get("name"): link for link in root.findall("link")}
    for joint in root.findall("joint"):
        parent = joint.find("parent")
        origin = joint.find("origin")
        if parent is None or origin is None or parent.get("link") not in links:
            continue
        xyz = np.array([float(v) for v in origin.get("xyz", "0 0 0").split()])
        length = float(np.linalg.norm(xyz))
        if length < 1e-3:
            continue
        rpy = _rpy_aligning_z(xyz)
        mid = " ".join(f"{v:.6f}" for v in xyz / 2)
        cyl = ET.Element("cylinder", radius=f"{STICK_RADIUS}", length=f"{length:.6f}")
        _add_visual(links[parent.get("link")], mid, " ".join(f"{a:.6f}" for a in rpy), cyl)


def _add_visual(link: ET.Element, xyz: str, rpy: str, geometry_child: ET.Element) -> None:
    vis = ET.SubElement(link, "visual")
    ET.SubElement(vis, "origin", xyz=xyz, rpy=rpy)
    ET.SubElement(vis, "geometry").append(geometry_child)
    mat = ET.SubElement(vis, "material", name="hube_stick")
    ET.SubElement(mat, "color", rgba="0.55 0.6 0.7 1")


def urdf_for_mujoco(spec: RobotSpec) -> tuple[str, list[str]]:
    """The robot's URDF rewritten for MuJoCo's importer, and the mesh files it had to drop."""
    urdf = spec.asset.urdf_path()
    package_dirs = spec.asset.package_dir_paths()
    try:
        root = ET.parse(urdf).getroot()
    except ET.ParseError as exc:
        raise MujocoSceneError(f"{spec.name}: {urdf.name} is not valid XML: {exc}") from exc
    for old in root.findall("mujoco"):  # some URDFs carry their own (relative) meshdir: replaced below
        root.remove(old)
    dropped: list[str] = []
    for link in root.findall("link"):
        for col in link.findall("collision"):
            link.remove(col)
        for vis in link.findall("visual"):
            mesh = vis.find("geometry/mesh")
            if mesh is None:
                continue
            uri = mesh.get("filename", "")
            path = resolve_mesh_uri(uri, urdf.parent, package_dirs)
            if path is None or path.suffix.lower() not in READABLE_MESHES:
                dropped.append(Path(uri).name)
                link.remove(vis)
            else:
                mesh.set("filename", str(path))
    if dropped:
        _add_sticks(root)
    mj = ET.SubElement(root, "mujoco")
    ET.SubElement(
        mj,
        "compiler",
        discardvisual="false",
        fusestatic="false",
        strippath="false",
        balanceinertia="true",
        boundmass="1e-4",
        boundinertia="1e-8",
    )
    return ET.tostring(root, encoding="unicode"), dropped


def _root_link_name(urdf_xml: str) -> str:
    root = ET.fromstring(urdf_xml)
    children = {j.find("child").get("link") for j in root.findall("joint") if j.find("child") is not None}
    roots = [link.get("name") for link in root.findall("link") if link.get("name") not in children]
    if len(roots) != 1:
        raise MujocoSceneError(f"URDF must have exactly one root link, found {roots}")
    return roots[0]


def _add_environment(spec: mujoco.MjSpec) -> None:
    """Floor, sky, light and the ``front`` camera (placed later, once the robot's size is known)."""
    spec.add_texture(
        name="hube_sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX, builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
        rgb1=[0.78, 0.84, 0.92], rgb2=[0.35, 0.42, 0.52], width=64, height=64,
    )  # fmt: skip
    spec.add_texture(
        name="hube_floor", type=mujoco.mjtTexture.mjTEXTURE_2D, builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        rgb1=[0.82, 0.82, 0.8], rgb2=[0.62, 0.62, 0.6], width=256, height=256,
    )  # fmt: skip
    mat = spec.add_material(name="hube_floor", texrepeat=[16, 16], reflectance=0.0)
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "hube_floor"
    world = spec.worldbody
    world.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[10, 10, 0.05], material="hube_floor")
    # Directional lights: a spot light leaves the far floor black.
    directional = mujoco.mjtLightType.mjLIGHT_DIRECTIONAL
    world.add_light(
        name="key",
        type=directional,
        pos=[1.5, 1.0, 4.0],
        dir=[-0.35, -0.25, -1.0],
        castshadow=False,
        diffuse=[0.7, 0.7, 0.7],
        ambient=[0.25, 0.25, 0.25],
    )
    world.add_light(
        name="fill",
        type=directional,
        pos=[-2.0, -1.0, 3.0],
        dir=[0.5, 0.25, -1.0],
        castshadow=False,
        diffuse=[0.3, 0.3, 0.3],
    )
    world.add_camera(name="front", pos=[3.0, 0.0, 1.0])


@dataclass
class RobotScene:
    """MuJoCo model + data of one robot standing in the scene; joint values set by name."""

    robot: RobotModel
    model: mujoco.MjModel
    data: mujoco.MjData
    qpos_index: np.ndarray  # (nq,) MuJoCo qpos address of each Pinocchio coordinate
    root_body: int
    dropped_meshes: tuple[str, ...] = ()
    height: float = 0.0  # m, top of the robot above the floor at rest
    _pos_bodies: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    _pos_offsets: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    _rot_bodies: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    _rot_offsets: np.ndarray = field(default_factory=lambda: np.zeros((0, 3, 3)))

    @property
    def name(self) -> str:
        return self.robot.spec.name

    # -- joints ------------------------------------------------------------------------------------
    def set_q(self, q: np.ndarray) -> None:
        """Set the robot to Pinocchio configuration ``q`` (``RobotModel`` order) and run kinematics."""
        q = np.asarray(q, dtype=np.float64)
        if q.shape != (self.robot.nq,):
            raise RobotUsageError(
                f"{self.name}: q must have shape ({self.robot.nq},) in RobotModel.joint_names order, got {q.shape}"
            )
        self.data.qpos[self.qpos_index] = q
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)  # camera and light poses (kinematics leaves them stale)

    def set_joint_values(self, values: dict[str, float]) -> None:
        """Set joints by name (others keep the rest configuration) and run kinematics."""
        self.set_q(self.robot.q_from_dict(values, base=self.robot.q_rest))

    # -- frames ------------------------------------------------------------------------------------
    def root_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """World position (3,) and rotation (3, 3) of the URDF root link (Pinocchio's world frame)."""
        return self.data.xpos[self.root_body].copy(), self.data.xmat[self.root_body].reshape(3, 3).copy()

    def pelvis_to_world(self, points: np.ndarray) -> np.ndarray:
        """Map points (..., 3) from the robot's pelvis frame (HPose coordinates) to MuJoCo world."""
        p_root, r_root = self.root_pose()
        rb = self.robot.base_rotation
        local = np.asarray(points, dtype=np.float64) @ rb.T + self.robot.pelvis_position
        return local @ r_root.T + p_root

    def keypoint_poses(self) -> np.ndarray:
        """The 11 keypoint poses (11, 7) [xyz, qxyzw] in the pelvis frame, read from MuJoCo's bodies.

        Uses the current ``data`` (call :meth:`set_q` first)."""
        p_root, r_root = self.root_pose()
        rb = self.robot.base_rotation
        xpos = self.data.xpos
        xmat = self.data.xmat.reshape(-1, 3, 3)
        world = xpos[self._pos_bodies] + np.einsum("kij,kj->ki", xmat[self._pos_bodies], self._pos_offsets)
        local = (world - p_root) @ r_root  # R_root^T (x - p_root), row-wise
        out = np.empty((NUM_KEYPOINTS, 7))
        out[:, :3] = (local - self.robot.pelvis_position) @ rb
        rot = rb.T @ r_root.T @ xmat[self._rot_bodies] @ self._rot_offsets
        out[:, 3:] = matrix_to_quat(rot)
        return out


def _link_offsets(robot: RobotModel, frame_ids: tuple[int, ...], link_names: list[str]) -> list[pin.SE3]:
    """Placement of each keypoint frame relative to the named link frame (both on the same joint)."""
    model = robot.model
    out = []
    for fid, link in zip(frame_ids, link_names, strict=True):
        lf = model.frames[model.getFrameId(link)]
        kf = model.frames[fid]
        if lf.parentJoint != kf.parentJoint:
            raise MujocoSceneError(
                f"{robot.spec.name}: keypoint frame and link '{link}' are on different joints"
            )
        out.append(lf.placement.inverse() * kf.placement)
    return out


def _robot_extent(model: mujoco.MjModel, data: mujoco.MjData) -> tuple[float, float]:
    """Lowest and highest world z (m) of the robot's visible geometry at the current kinematics."""
    lo, hi = np.inf, -np.inf
    for g in range(model.ngeom):
        if model.geom_bodyid[g] == 0:
            continue  # the floor
        pos = data.geom_xpos[g]
        if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:
            m = model.geom_dataid[g]
            verts = model.mesh_vert[model.mesh_vertadr[m] : model.mesh_vertadr[m] + model.mesh_vertnum[m]]
            z = verts @ data.geom_xmat[g].reshape(3, 3)[2] + pos[2]
            lo, hi = min(lo, float(z.min())), max(hi, float(z.max()))
        else:
            r = float(model.geom_rbound[g])
            lo, hi = min(lo, pos[2] - r), max(hi, pos[2] + r)
    return lo, hi


def place_camera(
    model: mujoco.MjModel,
    name: str,
    lookat: np.ndarray,
    distance: float,
    azimuth_deg: float,
    elevation_deg: float,
) -> None:
    """Point fixed camera ``name`` at ``lookat`` from ``distance`` m, azimuth from +x (deg, towards +y), elevation (deg)."""
    az, el = np.radians(azimuth_deg), np.radians(elevation_deg)
    pos = np.asarray(lookat) + distance * np.array(
        [np.cos(az) * np.cos(el), np.sin(az) * np.cos(el), np.sin(el)]
    )
    fwd = (np.asarray(lookat) - pos) / distance
    x = np.cross(fwd, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(x, fwd)
    # MuJoCo cameras look along their -z axis with +y up.
    cam = model.camera(name).id
    model.cam_pos[cam] = pos
    model.cam_quat[cam] = matrix_to_quat(np.column_stack((x, y, -fwd)))[[3, 0, 1, 2]]  # wxyz


def build_scene(robot: str | RobotModel) -> RobotScene:
    """Build the MuJoCo scene of ``robot`` (a name or a loaded :class:`RobotModel`) at its rest pose."""
    robot = load_robot(robot) if isinstance(robot, str) else robot
    xml, dropped = urdf_for_mujoco(robot.spec)
    try:
        spec = mujoco.MjSpec.from_string(xml)
        for mesh in spec.meshes:
            # Visual meshes give no inertia here (URDF <inertial> does); "shell" accepts open or flat ones.
            mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL
        _add_environment(spec)
        model = spec.compile()
    except Exception as exc:  # MuJoCo raises ValueError with its own message
        raise MujocoSceneError(f"{robot.spec.name}: MuJoCo could not build the scene: {exc}") from exc
    model.vis.quality.offsamples = 0  # no multisampling: ~10x faster software (llvmpipe) rendering
    model.vis.quality.shadowsize = 0
    data = mujoco.MjData(model)

    qpos_index = np.empty(robot.nq, dtype=np.int64)
    for name in robot.joint_names:
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        if jid < 0:
            raise MujocoSceneError(f"{robot.spec.name}: joint '{name}' is missing from the MuJoCo model")
        qpos_index[robot.joint_index(name)] = model.jnt_qposadr[jid]
    root_name = _root_link_name(xml)
    root_body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, root_name)
    if root_body < 0:
        raise MujocoSceneError(f"{robot.spec.name}: root link '{root_name}' is not a MuJoCo body")

    def body_ids(links: list[str]) -> np.ndarray:
        ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n) for n in links]
        missing = [n for n, i in zip(links, ids, strict=True) if i < 0]
        if missing:
            raise MujocoSceneError(f"{robot.spec.name}: keypoint links {missing} are not MuJoCo bodies")
        return np.array(ids, dtype=np.int64)

    pos_links = [robot.spec.keypoints[k].position_frame for k in KEYPOINTS]
    rot_links = [robot.spec.keypoints[k].frame for k in KEYPOINTS]
    pos_off = _link_offsets(robot, robot.position_frame_ids, pos_links)
    rot_off = _link_offsets(robot, robot.rotation_frame_ids, rot_links)
    scene = RobotScene(
        robot=robot,
        model=model,
        data=data,
        qpos_index=qpos_index,
        root_body=root_body,
        dropped_meshes=tuple(sorted(set(dropped))),
        _pos_bodies=body_ids(pos_links),
        _pos_offsets=np.array([o.translation for o in pos_off]),
        _rot_bodies=body_ids(rot_links),
        _rot_offsets=np.array([o.rotation for o in rot_off]),
    )
    # Stand the robot on the floor facing +x: the root body turned by R_B^T, then lifted so that
    # its lowest point at rest touches z = 0.
    model.body_quat[root_body] = matrix_to_quat(robot.base_rotation.T)[[3, 0, 1, 2]]
    model.body_pos[root_body] = 0.0
    scene.set_q(robot.q_rest)
    lo, hi = _robot_extent(model, data)
    model.body_pos[root_body] = [0.0, 0.0, -lo]
    scene.height = hi - lo
    scene.set_q(robot.q_rest)
    place_camera(
        model, "front", np.array([0.0, 0.0, 0.5 * scene.height]), 1.55 * scene.height + 0.25, 25.0, 8.0
    )
    scene.set_q(robot.q_rest)
    return scene
