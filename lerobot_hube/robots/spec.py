"""Robot specs: one TOML data file per robot in ``robots/specs/``, read into :class:`RobotSpec`.

A spec says where the robot's model comes from (an installed PyPI distribution and a path inside
it), which model frame carries each HPose keypoint, the rest configuration in which every keypoint
orientation is the identity (the anatomical convention of ``lerobot_hube.skeleton``), and which
joints form the torso and arm groups of the two-stage CLIK. Everything numeric about the body (bone
lengths, rest keypoint positions, orientation offsets) is derived from the model by forward
kinematics, never typed in.

Spec file fields::

    name, title, licence, licence_url?, notes?
    supports     what is validated on this robot (tests): any of body, clik, mujoco, render
    base_rpy?    roll, pitch, yaw (rad) of the anatomical base frame (x forward, y left, z up) in the
                 root link's axes; default 0 (the root link is REP-103). iCub's root is x back, y right.
    [asset]      distribution   PyPI distribution that ships the model (error names it if missing)
                 root           folder inside the distribution (relative to its install location)
                 urdf           URDF path relative to ``root``
                 package_dirs   folders (relative to ``root``) that resolve ``package://`` mesh URIs
                 mjcf?          optional MJCF path relative to ``root`` for MuJoCo (else the URDF)
    [rest]       joint name -> value (rad); joints not listed are at 0
    [groups]     torso, left_arm, right_arm: joint names; every other joint is locked at rest
    [keypoints.<name>]  frame            model frame whose orientation the keypoint carries
                        position_frame?  model frame the position is attached to (default: frame)
                        offset?          keypoint position in position_frame's coordinates (m)
"""

from __future__ import annotations

import importlib.metadata
import tomllib
from dataclasses import dataclass, field
from functools import cache
from importlib.resources import files
from pathlib import Path

from lerobot_hube.skeleton import KEYPOINTS

SPEC_DIR = Path(str(files("lerobot_hube.robots") / "specs"))
ARM_GROUPS = ("left_arm", "right_arm")
# Short names users type for a robot family -> the spec file that stands for it.
ALIASES: dict[str, str] = {"gr1": "gr1t2"}
GROUPS = ("torso", *ARM_GROUPS)
# What a robot can be used for: body parameters (every robot), the two-stage CLIK, a MuJoCo scene,
# offscreen rendering. A spec lists those that are validated on it (the tests check them).
CAPABILITIES = ("body", "clik", "mujoco", "render")


class RobotError(Exception):
    """Base class for robot-room errors."""


class UnknownRobotError(RobotError, KeyError):
    def __str__(self) -> str:  # KeyError would print the repr of the message
        return str(self.args[0])


class RobotAssetMissingError(RobotError, ImportError):
    """The PyPI distribution that ships a robot's model is not installed."""


class RobotSpecError(RobotError, ValueError):
    """A spec file is malformed or disagrees with its model."""


class RobotUsageError(RobotError, ValueError):
    """A bad argument to the robots room (wrong array shape, bad image size or file type, ...)."""


@dataclass(frozen=True)
class KeypointSpec:
    frame: str
    position_frame: str
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class AssetSpec:
    distribution: str
    root: str
    urdf: str
    package_dirs: tuple[str, ...] = ()
    mjcf: str | None = None

    def root_path(self) -> Path:
        try:
            dist = importlib.metadata.distribution(self.distribution)
        except importlib.metadata.PackageNotFoundError as exc:
            raise RobotAssetMissingError(
                f"the model of this robot ships in the PyPI package '{self.distribution}', which is not "
                f"installed; install it with `uv pip install {self.distribution}` (or `make venv`)"
            ) from exc
        return Path(str(dist.locate_file(self.root)))

    def urdf_path(self) -> Path:
        path = self.root_path() / self.urdf
        if not path.is_file():
            raise RobotSpecError(
                f"URDF '{self.urdf}' not found in package '{self.distribution}' (looked at {path})"
            )
        return path

    def package_dir_paths(self) -> list[Path]:
        root = self.root_path()
        return [root / d for d in self.package_dirs] or [root]


@dataclass(frozen=True)
class RobotSpec:
    name: str
    title: str
    licence: str
    asset: AssetSpec
    keypoints: dict[str, KeypointSpec]
    groups: dict[str, tuple[str, ...]]
    rest: dict[str, float] = field(default_factory=dict)
    licence_url: str | None = None
    notes: str = ""
    base_rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    supports: tuple[str, ...] = ("body",)
    path: Path | None = None

    @property
    def actuated_joints(self) -> tuple[str, ...]:
        """Torso then arm joints: the joints the CLIK moves."""
        return tuple(j for g in GROUPS for j in self.groups.get(g, ()))


def _parse(path: Path) -> RobotSpec:
    try:
        raw = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise RobotSpecError(f"{path.name}: not valid TOML ({exc})") from exc
    where = path.name
    try:
        asset = AssetSpec(
            distribution=raw["asset"]["distribution"],
            root=raw["asset"].get("root", ""),
            urdf=raw["asset"]["urdf"],
            package_dirs=tuple(raw["asset"].get("package_dirs", ())),
            mjcf=raw["asset"].get("mjcf"),
        )
        kp_raw = raw["keypoints"]
        groups = {g: tuple(raw["groups"].get(g, ())) for g in GROUPS}
        name = raw["name"]
    except KeyError as exc:
        raise RobotSpecError(f"{where}: missing required field {exc}") from exc
    missing = [k for k in KEYPOINTS if k not in kp_raw]
    extra = [k for k in kp_raw if k not in KEYPOINTS]
    if missing or extra:
        raise RobotSpecError(
            f"{where}: keypoints must be exactly {list(KEYPOINTS)}; missing {missing}, unknown {extra}"
        )
    keypoints = {}
    for k in KEYPOINTS:
        entry = kp_raw[k]
        offset = tuple(float(v) for v in entry.get("offset", (0.0, 0.0, 0.0)))
        if len(offset) != 3:
            raise RobotSpecError(f"{where}: keypoints.{k}.offset must be 3 numbers (metres), got {offset}")
        keypoints[k] = KeypointSpec(
            frame=entry["frame"], position_frame=entry.get("position_frame", entry["frame"]), offset=offset
        )  # type: ignore[arg-type]
    base_rpy = tuple(float(v) for v in raw.get("base_rpy", (0.0, 0.0, 0.0)))
    if len(base_rpy) != 3:
        raise RobotSpecError(f"{where}: base_rpy must be 3 angles (rad): roll, pitch, yaw; got {base_rpy}")
    supports = tuple(raw.get("supports", ("body",)))
    unknown = [c for c in supports if c not in CAPABILITIES]
    if unknown or "body" not in supports:
        raise RobotSpecError(
            f"{where}: supports must include 'body' and only name {list(CAPABILITIES)}; got {list(supports)}"
        )
    if name != path.stem:
        raise RobotSpecError(f"{where}: name '{name}' must match the file name '{path.stem}'")
    return RobotSpec(
        name=name,
        title=raw.get("title", name),
        licence=raw.get("licence", "unknown"),
        licence_url=raw.get("licence_url"),
        notes=raw.get("notes", ""),
        asset=asset,
        keypoints=keypoints,
        groups=groups,
        rest={str(k): float(v) for k, v in raw.get("rest", {}).items()},
        base_rpy=base_rpy,  # type: ignore[arg-type]
        supports=supports,
        path=path,
    )


def robot_names() -> list[str]:
    """Names of every robot with a spec file, sorted."""
    return sorted(p.stem for p in SPEC_DIR.glob("*.toml"))


def canonical_name(name: str) -> str:
    """The spec name for ``name`` (case-insensitive; aliases such as ``gr1`` -> ``gr1t2`` resolved)."""
    key = name.strip().lower()
    return ALIASES.get(key, key)


@cache
def load_spec(name: str) -> RobotSpec:
    """The spec of robot ``name``; :class:`UnknownRobotError` lists the known names."""
    path = SPEC_DIR / f"{canonical_name(name)}.toml"
    if not path.is_file():
        aliases = ", ".join(f"{a} = {t}" for a, t in ALIASES.items())
        raise UnknownRobotError(
            f"unknown robot '{name}'; known robots: {', '.join(robot_names())} (aliases: {aliases})"
        )
    return _parse(path)
