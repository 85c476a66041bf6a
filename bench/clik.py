"""CLIK benchmark: our two-stage / single-stage damped least squares against mink and pin-pink.

Not a test. For each robot, the same random smooth joint trajectories (within the limits, 30 fps,
starting at rest; ``lerobot_hube.robots.clik.smooth_joint_trajectory``) are turned into 11-keypoint
targets by forward kinematics and solved frame by frame by:

* ``two_stage_warm``   TwoStageCLIK, warm start from the previous frame (the production setting)
* ``two_stage_cold``   TwoStageCLIK, every frame from the rest configuration
* ``single_stage_warm`` SingleStageCLIK (torso + arms at once), warm start
* ``mink_warm``        mink (MuJoCo kinematics, one QP per iteration, daqp), warm start
* ``pink_warm``        pin-pink (Pinocchio kinematics, one QP per iteration, daqp), warm start
* ``two_stage_cold_restarts`` (only with ``--methods``) cold, plus up to 8 random restarts per frame
* ``two_stage_solve_cold`` (only with ``--methods``) ``TwoStageCLIK.solve_cold`` on every frame: the
  robust first-pose solve (up to 32 random restarts, each arm keeping its best attempt)

Every method stops on the same rule: every keypoint within 1 mm and 0.01 rad, or stalled (a step
that lowers the weighted squared residual by less than 0.1%; our solvers also stop when their
linear model predicts such a step, before evaluating it, and after 4 rejected steps), or 60
iterations per stage; the peers see the same keypoint frames (MuJoCo sites / Pinocchio frames at the same
placements), the same weights and the same joint limits. Success is then checked for every method
alike by Pinocchio forward kinematics of the joint vector it returned. Timings are wall-clock per
frame (target conversion included), reported as median / p90 ms and as ratios against
``two_stage_warm`` measured in the same run; the methods take turns, so a load that
comes and goes on a shared machine affects them alike (per trajectory by default; ``--interleave
frame`` alternates every frame, which leaves every method's caches colder). With ``--repeat N`` every
trajectory is solved N times (from the same starts: the solvers are deterministic, but for the
restarts' random draws) and each frame is timed by its fastest solve, as ``timeit`` does: on a
machine shared with other work this filters out preemption and busy sibling hyperthreads.

    python bench/clik.py                      # G1, H1, TALOS, GR1; 300 frames each
    python bench/clik.py --robots g1 --frames 200 --json
    python bench/clik.py --noise-mm 5 --noise-rad 0.02   # unreachable targets (stop on stall)
    python bench/clik.py --frames 600 --trajectories 6 --repeat 3 --json   # steadier on a busy machine

Columns: median / p90 ms per frame, success (share of frames with every keypoint within 1 mm and
0.01 rad), mean steps per frame, mean keypoint position error (mm) and angle (rad) against the
targets, and the median as a multiple of ``two_stage_warm``'s.
"""

from __future__ import annotations

import argparse
import importlib.metadata
import json
import os
import platform
import sys
import time
import xml.etree.ElementTree as ET
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import pinocchio as pin

from lerobot_hube.robots.clik import (
    CLIKConfig,
    SingleStageCLIK,
    TwoStageCLIK,
    _stage_plans,
    log3_batch,
    quats_to_matrices,
    smooth_joint_trajectory,
)
from lerobot_hube.robots.model import RobotModel, load_robot
from lerobot_hube.skeleton import KEYPOINTS, quat_angle, quat_canonical, quat_from_axis_angle, quat_multiply

DEFAULT_ROBOTS = ("g1", "h1", "talos", "gr1")
METHODS = (
    "two_stage_warm",
    "two_stage_cold",
    "single_stage_warm",
    "mink_warm",
    "pink_warm",
    "two_stage_cold_restarts",
    "two_stage_solve_cold",
)
DEFAULT_METHODS = METHODS[:5]
BASELINE = "two_stage_warm"
MOVABLE = [k for k in KEYPOINTS if k != "pelvis"]  # the pelvis is the base: nothing can move it


def machine() -> dict:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    versions = {}
    for dist in ("numpy", "pin", "mujoco", "mink", "pin-pink", "qpsolvers", "daqp"):
        try:
            versions[dist] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            versions[dist] = None
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "affinity": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        "python": platform.python_version(),
        "platform": platform.platform(),
        "versions": versions,
    }


# -- the shared stopping rule for the peers ----------------------------------------------------------


@dataclass
class StopRule:
    """Every keypoint within tolerance, or stalled, or out of iterations (as in our solvers)."""

    config: CLIKConfig
    w_pos: np.ndarray  # (K,) 1/m
    w_rot: np.ndarray  # (K,) 1/rad

    def errors(self, pos, rot, target_p, target_rt) -> tuple[np.ndarray, np.ndarray, float]:
        e_p = pos - target_p
        pe2 = (e_p * e_p).sum(axis=1)
        _, theta = log3_batch(rot @ target_rt)
        cost = float((self.w_pos**2 * pe2).sum() + (self.w_rot**2 * theta**2).sum())
        return pe2, theta, cost

    def run(self, step: Callable[[], None], measure: Callable[[], tuple], get_q, set_q) -> int:
        """Iterate ``step`` until the rule stops; leaves the best iterate set. Returns steps taken."""
        cfg = self.config
        tol_p2, tol_a = cfg.position_tolerance**2, cfg.angle_tolerance
        pe2, theta, cost = measure()
        best_q, best_cost = get_q(), cost
        stalled = steps = 0
        while steps < cfg.max_iterations:
            if pe2.max() <= tol_p2 and theta.max() <= tol_a:
                break
            step()
            steps += 1
            pe2, theta, new_cost = measure()
            stalled = stalled + 1 if best_cost - new_cost < cfg.stall_ratio * best_cost else 0
            if new_cost < best_cost:
                best_q, best_cost = get_q(), new_cost
            if stalled >= cfg.stall_patience:
                break
        if best_cost < cost or steps:
            set_q(best_q)
        return steps


def _weights(config: CLIKConfig, keypoints: list[str]) -> tuple[np.ndarray, np.ndarray]:
    return np.array([config.weights(k)[0] for k in keypoints]), np.array(
        [config.weights(k)[1] for k in keypoints]
    )


# -- mink: MuJoCo model from the same URDF ----------------------------------------------------------


def mujoco_ik_model(robot: RobotModel):
    """A MuJoCo model of ``robot`` for IK: the same URDF without visuals/collisions (kinematics only),
    only the torso and arm joints kept (the locked joints are at 0 at rest, so deleting them locks
    them at rest), and one site per keypoint frame (``hube_pos_<k>`` / ``hube_rot_<k>``) at the
    placement Pinocchio uses. Returns the model and the qpos address of each actuated joint in
    :meth:`RobotModel` coordinates."""
    import mujoco

    spec_r = robot.spec
    root = ET.parse(spec_r.asset.urdf_path()).getroot()
    for old in root.findall("mujoco"):
        root.remove(old)
    for link in root.findall("link"):
        for el in link.findall("visual") + link.findall("collision"):
            link.remove(el)
    mj = ET.SubElement(root, "mujoco")
    ET.SubElement(
        mj, "compiler", fusestatic="false", balanceinertia="true", boundmass="1e-4", boundinertia="1e-8"
    )
    spec = mujoco.MjSpec.from_string(ET.tostring(root, encoding="unicode"))
    actuated = set(spec_r.actuated_joints)
    for name, value in zip(
        robot.joint_names, robot.q_rest[[robot.joint_index(n) for n in robot.joint_names]], strict=True
    ):
        if name not in actuated and value != 0.0:
            raise RuntimeError(f"{spec_r.name}: locked joint {name} is not at 0 at rest; cannot delete it")
    for joint in list(spec.joints):
        if joint.name not in actuated:
            spec.delete(joint)
    model_p = robot.model
    for k in KEYPOINTS:
        ks = spec_r.keypoints[k]
        for kind, link, fid in (
            ("pos", ks.position_frame, robot.position_frame_ids[KEYPOINTS.index(k)]),
            ("rot", ks.frame, robot.rotation_frame_ids[KEYPOINTS.index(k)]),
        ):
            lf = model_p.frames[model_p.getFrameId(link)]
            kf = model_p.frames[fid]
            assert lf.parentJoint == kf.parentJoint
            off = lf.placement.inverse() * kf.placement
            body = spec.body(link)
            quat = pin.Quaternion(off.rotation).coeffs()  # xyzw
            body.add_site(
                name=f"hube_{kind}_{k}", pos=off.translation, quat=[quat[3], quat[0], quat[1], quat[2]]
            )
    model = spec.compile()
    qadr = np.array([model.jnt_qposadr[model.joint(n).id] for n in spec_r.actuated_joints], dtype=np.int64)
    return model, qadr


class MinkSolver:
    """mink one-stage IK with our stopping rule (warm start from the previous frame)."""

    def __init__(self, robot: RobotModel, config: CLIKConfig, lm_damping: float = 0.0, damping: float = 1e-6):
        import mink
        import mujoco

        self.mink, self.mujoco = mink, mujoco
        self.robot = robot
        self.model, self.qadr = mujoco_ik_model(robot)
        self.full_index = np.array([robot.joint_index(n) for n in robot.spec.actuated_joints], dtype=np.int64)
        self.cfg = mink.Configuration(self.model)
        self.reset()
        self.limits = [mink.ConfigurationLimit(self.model)]
        self.damping = damping
        self.tasks, self.pos_tasks, self.rot_tasks = [], [], []
        for k in MOVABLE:
            wp, wr = config.weights(k)
            t_p = mink.FrameTask(
                f"hube_pos_{k}", "site", position_cost=wp, orientation_cost=0.0, lm_damping=lm_damping
            )
            t_r = mink.FrameTask(
                f"hube_rot_{k}", "site", position_cost=0.0, orientation_cost=wr, lm_damping=lm_damping
            )
            self.pos_tasks.append(t_p)
            self.rot_tasks.append(t_r)
            self.tasks += [t_p, t_r]
        self.pos_sites = np.array([self.model.site(f"hube_pos_{k}").id for k in MOVABLE])
        self.rot_sites = np.array([self.model.site(f"hube_rot_{k}").id for k in MOVABLE])
        self.rule = StopRule(config, *_weights(config, MOVABLE))
        self.kp = [KEYPOINTS.index(k) for k in MOVABLE]
        self.pelvis = robot.pelvis_position

    def reset(self) -> None:
        """Back to the rest configuration (a new trajectory starts at rest)."""
        q0 = self.cfg.q.copy()
        q0[self.qadr] = self.robot.q_rest[self.full_index]
        self.cfg.update(q0)

    def check_against_pinocchio(self, q_full: np.ndarray) -> float:
        """Largest keypoint position difference (m) between MuJoCo sites and Pinocchio at ``q_full``."""
        q = self.cfg.q.copy()
        q[self.qadr] = q_full[self.full_index]
        self.cfg.update(q)
        data = self.robot.model.createData()
        pin.framesForwardKinematics(self.robot.model, data, q_full)
        worst = 0.0
        for i, k in enumerate(MOVABLE):
            j = KEYPOINTS.index(k)
            worst = max(
                worst,
                float(
                    np.linalg.norm(
                        self.cfg.data.site_xpos[self.pos_sites[i]]
                        - data.oMf[self.robot.position_frame_ids[j]].translation
                    )
                ),
            )
            r_mj = self.cfg.data.site_xmat[self.rot_sites[i]].reshape(3, 3)
            worst = max(
                worst, float(np.abs(r_mj - data.oMf[self.robot.rotation_frame_ids[j]].rotation).max())
            )
        return worst

    def solve(self, targets: np.ndarray) -> tuple[np.ndarray, int]:
        mink = self.mink
        t = targets[self.kp]
        p = t[:, :3] + self.pelvis
        wxyz = t[:, [6, 3, 4, 5]]
        for i in range(len(self.kp)):
            pose = mink.SE3(np.concatenate((wxyz[i], p[i])))
            self.pos_tasks[i].set_target(pose)
            self.rot_tasks[i].set_target(pose)
        target_rt = np.swapaxes(quats_to_matrices(t[:, 3:]), 1, 2)
        data = self.cfg.data

        def measure():
            pos = data.site_xpos[self.pos_sites]
            rot = data.site_xmat[self.rot_sites].reshape(-1, 3, 3)
            return self.rule.errors(pos, rot, p, target_rt)

        def step():
            v = mink.solve_ik(self.cfg, self.tasks, 1.0, "daqp", damping=self.damping, limits=self.limits)
            self.cfg.integrate_inplace(v, 1.0)

        steps = self.rule.run(step, measure, lambda: self.cfg.q.copy(), self.cfg.update)
        q = self.robot.q_rest.copy()
        q[self.full_index] = self.cfg.q[self.qadr]
        return q, steps


class PinkSolver:
    """pin-pink one-stage IK on our reduced Pinocchio model (torso + arms), our stopping rule."""

    def __init__(self, robot: RobotModel, config: CLIKConfig, lm_damping: float = 0.0, damping: float = 1e-6):
        import pink
        from pink.tasks import FrameTask

        self.pink = pink
        self.robot = robot
        (stage,) = _stage_plans(robot.spec.name, "single_stage")
        self.model = stage.model
        self.full_index = stage.full_index
        self.cfg = pink.Configuration(self.model, self.model.createData(), robot.q_rest[self.full_index])
        self.damping = damping
        self.tasks, self.pos_tasks, self.rot_tasks = [], [], []
        for k in MOVABLE:
            wp, wr = config.weights(k)
            t_p = FrameTask(f"hube_pos_{k}", position_cost=wp, orientation_cost=0.0, lm_damping=lm_damping)
            t_r = FrameTask(f"hube_rot_{k}", position_cost=0.0, orientation_cost=wr, lm_damping=lm_damping)
            self.pos_tasks.append(t_p)
            self.rot_tasks.append(t_r)
            self.tasks += [t_p, t_r]
        self.pos_ids = [self.model.getFrameId(f"hube_pos_{k}") for k in MOVABLE]
        self.rot_ids = [self.model.getFrameId(f"hube_rot_{k}") for k in MOVABLE]
        self.rule = StopRule(config, *_weights(config, MOVABLE))
        self.kp = [KEYPOINTS.index(k) for k in MOVABLE]
        self.pelvis = robot.pelvis_position

    def reset(self) -> None:
        self.cfg.update(self.robot.q_rest[self.full_index])

    def solve(self, targets: np.ndarray) -> tuple[np.ndarray, int]:
        pink = self.pink
        t = targets[self.kp]
        p = t[:, :3] + self.pelvis
        rots = quats_to_matrices(t[:, 3:])
        for i in range(len(self.kp)):
            pose = pin.SE3(rots[i], p[i])
            self.pos_tasks[i].set_target(pose)
            self.rot_tasks[i].set_target(pose)
        target_rt = np.swapaxes(rots, 1, 2)
        cfg = self.cfg

        def measure():
            oMf = cfg.data.oMf
            pos = np.array([oMf[f].translation for f in self.pos_ids])
            rot = np.array([oMf[f].rotation for f in self.rot_ids])
            return self.rule.errors(pos, rot, p, target_rt)

        def step():
            v = pink.solve_ik(cfg, self.tasks, 1.0, solver="daqp", damping=self.damping, safety_break=False)
            cfg.update(cfg.integrate(v, 1.0))

        steps = self.rule.run(step, measure, lambda: cfg.q.copy(), cfg.update)
        q = self.robot.q_rest.copy()
        q[self.full_index] = cfg.q
        return q, steps


# -- driver -----------------------------------------------------------------------------------------


def _check(robot: RobotModel, q: np.ndarray, target: np.ndarray, cfg: CLIKConfig) -> tuple[bool, float, float]:
    """Success (every keypoint within tolerance), mean position error (m) and mean angle (rad)."""
    poses = robot.keypoint_poses(q)
    pe = np.linalg.norm(poses[:, :3] - target[:, :3], axis=1)
    ang = quat_angle(poses[:, 3:], target[:, 3:])
    ok = bool(pe.max() <= cfg.position_tolerance and ang.max() <= cfg.angle_tolerance)
    return ok, float(pe.mean()), float(ang.mean())


def perturb(targets: np.ndarray, rng: np.random.Generator, pos_sigma: float, rot_sigma: float) -> np.ndarray:
    """Unreachable targets, as a policy generates them: every keypoint but the pelvis moved by
    N(0, pos_sigma^2) m per axis and turned by |N(0, rot_sigma^2)| rad about a random axis."""
    out = targets.copy()
    t, k = targets.shape[0], targets.shape[1] - 1
    out[:, 1:, :3] += rng.normal(scale=pos_sigma, size=(t, k, 3))
    turn = quat_from_axis_angle(rng.normal(size=(t, k, 3)), np.abs(rng.normal(scale=rot_sigma, size=(t, k))))
    out[:, 1:, 3:] = quat_canonical(quat_multiply(turn, out[:, 1:, 3:]))
    return out


def bench_robot(name: str, frames: int, trajectories: int, seed: int, methods: list[str], args) -> dict:
    robot = load_robot(name)
    cfg = CLIKConfig()
    rng = np.random.default_rng(seed)
    per = max(frames // trajectories, 2)
    trajs = [robot.keypoint_trajectory(smooth_joint_trajectory(robot, per, rng)) for _ in range(trajectories)]
    if args.noise_mm > 0 or args.noise_rad > 0:
        trajs = [perturb(t, rng, args.noise_mm * 1e-3, args.noise_rad) for t in trajs]
    solvers: dict[str, object] = {}
    for m in methods:
        if m == "two_stage_warm":
            solvers[m] = TwoStageCLIK(robot, cfg)
        elif m == "two_stage_cold":
            solvers[m] = TwoStageCLIK(robot, cfg, warm_start=False)
        elif m == "two_stage_cold_restarts":
            solvers[m] = TwoStageCLIK(robot, replace(cfg, restarts=8), warm_start=False)
        elif m == "two_stage_solve_cold":
            solvers[m] = TwoStageCLIK(robot, cfg)
        elif m == "single_stage_warm":
            solvers[m] = SingleStageCLIK(robot, cfg)
        elif m == "mink_warm":
            solvers[m] = MinkSolver(robot, cfg, lm_damping=args.peer_lm_damping, damping=args.peer_damping)
            q_test = smooth_joint_trajectory(robot, 60, np.random.default_rng(0))[-1]
            gap = solvers[m].check_against_pinocchio(q_test)
            if gap > 1e-6:
                raise RuntimeError(
                    f"{name}: MuJoCo sites disagree with Pinocchio keypoint frames by {gap:.2e}"
                )
        elif m == "pink_warm":
            solvers[m] = PinkSolver(robot, cfg, lm_damping=args.peer_lm_damping, damping=args.peer_damping)
    # Methods take turns, in an order that rotates, so that a machine shared with other work slows
    # every method alike: per trajectory (default; each method runs a whole trajectory with warm
    # caches, as a solver in a loop of its own would) or per frame (--interleave frame: every frame
    # is solved by each method in turn, caches shared as in a closed loop with other work).
    names = list(solvers)
    times: dict[str, list[float]] = {m: [] for m in names}
    ok = dict.fromkeys(names, 0)
    err_p: dict[str, list[float]] = {m: [] for m in names}
    err_a: dict[str, list[float]] = {m: [] for m in names}
    steps: dict[str, list[int]] = {m: [] for m in names}
    violations = dict.fromkeys(names, 0)
    worst = dict.fromkeys(names, 0.0)  # largest joint-limit excess (rad)

    def run(m: str, target: np.ndarray, record: bool) -> None:
        solver = solvers[m]
        t0 = time.perf_counter()
        if m == "two_stage_solve_cold":
            res = solver.solve_cold(target)
            q, n = res.q, res.iterations
        elif m.startswith(("two", "single")):
            res = solver.solve(target)
            q, n = res.q, res.iterations
        else:
            q, n = solver.solve(target)
        times[m].append(time.perf_counter() - t0)
        if not record:  # a repeat: the same frame from the same start, only the time is new
            return
        good, mean_p, mean_a = _check(robot, q, target, cfg)
        ok[m] += good
        err_p[m].append(mean_p)
        err_a[m].append(mean_a)
        steps[m].append(n)
        over = max(float(np.max(robot.lower - q)), float(np.max(q - robot.upper)))
        violations[m] += int(over > 0.0)
        worst[m] = max(worst[m], over)

    repeats = []
    for rep in range(args.repeat):
        times = {m: [] for m in names}
        turn = 0
        for traj in trajs:
            for solver in solvers.values():
                solver.reset()  # every trajectory starts at rest
            if args.interleave == "frame":
                for target in traj:
                    for m in names[turn % len(names) :] + names[: turn % len(names)]:
                        run(m, target, rep == 0)
                    turn += 1
            else:
                for m in names[turn % len(names) :] + names[: turn % len(names)]:
                    for target in traj:
                        run(m, target, rep == 0)
                turn += 1
        repeats.append(times)
    # With --repeat N every frame is solved N times from the same start (the solvers are
    # deterministic): its time is the fastest of the N, which filters out the other work on a
    # shared machine (preemption, a busy sibling hyperthread) as timeit does.
    times = {m: list(np.min([r[m] for r in repeats], axis=0)) for m in names}
    out: dict[str, dict] = {}
    for m in names:
        ms = np.array(times[m]) * 1e3
        out[m] = {
            "median_ms": float(np.median(ms)),
            "p90_ms": float(np.percentile(ms, 90)),
            "success": ok[m] / len(ms),
            "mean_position_error_mm": 1e3 * float(np.mean(err_p[m])),
            "mean_angle_error_rad": float(np.mean(err_a[m])),
            "mean_iterations": float(np.mean(steps[m])),
            "limit_violations": violations[m],
            "max_limit_violation_rad": worst[m],
            "frames": len(ms),
        }
    if BASELINE in out:
        base = out[BASELINE]["median_ms"]
        for m in out:
            out[m]["median_vs_two_stage_warm"] = out[m]["median_ms"] / base
    return {"robot": name, "nq": robot.nq, "dofs": len(robot.spec.actuated_joints), "methods": out}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--robots", default=",".join(DEFAULT_ROBOTS), help="comma-separated robot names")
    parser.add_argument(
        "--frames", type=int, default=300, help="frames per robot (split over --trajectories)"
    )
    parser.add_argument(
        "--trajectories",
        type=int,
        default=3,
        help="independent trajectories per robot, each starting at rest",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--noise-mm",
        type=float,
        default=0.0,
        help="perturb targets (position sigma, mm) to make them unreachable, as generated poses are",
    )
    parser.add_argument("--noise-rad", type=float, default=0.0, help="orientation perturbation sigma (rad)")
    parser.add_argument(
        "--interleave",
        choices=("trajectory", "frame"),
        default="trajectory",
        help="methods take turns per trajectory (warm caches) or per frame (shared caches)",
    )
    parser.add_argument(
        "--methods", default=",".join(DEFAULT_METHODS), help=f"comma-separated subset of {','.join(METHODS)}"
    )
    parser.add_argument(
        "--repeat",
        type=int,
        default=1,
        help="solve every trajectory this many times and time each frame by its fastest solve",
    )
    parser.add_argument("--peer-lm-damping", type=float, default=0.0, help="mink/pink FrameTask lm_damping")
    parser.add_argument("--peer-damping", type=float, default=1e-6, help="mink/pink solve_ik damping")
    parser.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    args = parser.parse_args(argv)
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        parser.error(f"unknown methods {unknown}; choose from {', '.join(METHODS)}")
    for m, dist in (("mink_warm", "mink"), ("pink_warm", "pin-pink")):
        if m in methods:
            try:
                importlib.metadata.version(dist)
            except importlib.metadata.PackageNotFoundError:
                print(
                    f"note: {dist} is not installed (uv pip install '.[dev]'); skipping {m}", file=sys.stderr
                )
                methods.remove(m)
    info = machine()
    print(
        f"machine: {info['cpu']}, {info['cores']} cores (affinity {info['affinity']}), Python {info['python']}"
    )
    print("versions: " + ", ".join(f"{k} {v}" for k, v in info["versions"].items()))
    cfg = CLIKConfig()
    print(
        f"stopping rule: every keypoint within {cfg.position_tolerance * 1e3:g} mm and {cfg.angle_tolerance:g} rad, "
        f"or stalled (a step lowering the weighted squared residual by < {cfg.stall_ratio:g} of it), "
        f"or {cfg.max_iterations} iterations"
    )
    results = []
    for name in [r.strip() for r in args.robots.split(",") if r.strip()]:
        r = bench_robot(name, args.frames, args.trajectories, args.seed, methods, args)
        results.append(r)
        print(f"\n{name} ({r['dofs']} dofs solved, {r['methods'][methods[0]]['frames']} frames)")
        print(
            f"  {'method':<24} {'median ms':>9} {'p90 ms':>8} {'success':>8} {'iters':>6} {'err mm':>7} {'err rad':>8} {'x two_stage_warm':>17}"
        )
        for m, s in r["methods"].items():
            ratio = s.get("median_vs_two_stage_warm")
            print(
                f"  {m:<24} {s['median_ms']:9.3f} {s['p90_ms']:8.3f} {100 * s['success']:7.1f}% {s['mean_iterations']:6.2f} "
                f"{s['mean_position_error_mm']:7.3f} {s['mean_angle_error_rad']:8.4f} "
                f"{'' if ratio is None else f'{ratio:16.2f}x'}"
                + (
                    f"  limits exceeded on {s['limit_violations']} frames (max {s['max_limit_violation_rad']:.1e} rad)"
                    if s["limit_violations"]
                    else ""
                )
            )
    if args.json:
        print(
            json.dumps(
                {
                    "machine": info,
                    "frames": args.frames,
                    "trajectories": args.trajectories,
                    "interleave": args.interleave,
                    "repeat": args.repeat,
                    "seed": args.seed,
                    "results": results,
                }
            )
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
