"""The closed loop on a robot: robot joints -> FK keypoints -> policy(state, goal, situation) ->
two-stage CLIK -> new joints, and the baselines run through the same loop.

Frames. The robot's legs are locked, so its pelvis is fixed and every robot pose lives in its pelvis
frame. A human reference clip moves its pelvis (steps, turns, squats): each reference frame is
therefore expressed relative to its own pelvis (``pelvis_local``), which is what the robot can
follow. At step ``t`` the goal is the reference's head and hands ``lookahead`` frames ahead,
``g_t = EE(ref[t + k])``; the policy (trained with hindsight goals ``s_{t+k}``) proposes the full
pose ``s_hat`` that reaches it; the CLIK turns ``s_hat`` into joints ``q_{t+1}``; the robot's own
forward kinematics ``FK(q_{t+1})`` is the next state and is scored against ``ref[t + k]``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from lerobot_hube.robots.clik import TwoStageCLIK
from lerobot_hube.robots.model import RobotModel, load_robot
from lerobot_hube.skeleton import (
    END_EFFECTOR_INDICES,
    KEYPOINT_INDEX,
    NUM_KEYPOINTS,
    pose_inverse_transform,
    validate_poses,
)

# (state (11, 7), goal (3, 7), situation) -> proposed pose (11, 7); all in the robot's pelvis frame.
PoseProposer = Callable[[np.ndarray, np.ndarray, str], np.ndarray]


def pelvis_local(poses: np.ndarray) -> np.ndarray:
    """Each frame of ``poses`` (T, 11, 7) relative to its own pelvis pose (pelvis becomes identity)."""
    poses = validate_poses(poses, what="reference clip")
    return pose_inverse_transform(poses[:, KEYPOINT_INDEX["pelvis"]], poses)


@dataclass
class Rollout:
    """One clip executed on one robot. Arrays are per step ``t = 0 .. steps-1``."""

    method: str
    robot: str
    clip_id: str
    task: str
    reference: np.ndarray  # (steps, 11, 7) ref[t + k], the pose to reach at step t
    proposed: np.ndarray  # (steps, 11, 7) the proposer's output (what the CLIK was asked for)
    executed: np.ndarray  # (steps, 11, 7) FK of the CLIK's joints: what the robot did
    joints: np.ndarray  # (steps + 1, nq) q_0 .. q_steps
    proposer_ms: np.ndarray  # (steps,)
    clik_ms: np.ndarray  # (steps,)
    step_ms: np.ndarray  # (steps,) the whole closed-loop step (FK + proposer + CLIK)
    clik_converged: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))


def start_configuration(solver: TwoStageCLIK, first: np.ndarray) -> np.ndarray:
    """Joints that put the robot in the reference's first pose: a cold solve from rest with seeded
    random restarts (``solve_cold``: a plain cold solve falls into local minima on 20-60% of poses)."""
    solver.reset()
    q = solver.solve_cold(first, seed=0).q
    solver.reset()
    return q


def run_closed_loop(
    proposer: PoseProposer,
    robot: str | RobotModel,
    reference: np.ndarray,
    task: str,
    *,
    lookahead: int = 1,
    method: str = "hube",
    clip_id: str = "",
    solver: TwoStageCLIK | None = None,
) -> Rollout:
    """Run the closed loop along ``reference`` (T, 11, 7): pelvis-local poses on the robot's body.

    The robot starts in the reference's first pose; ``T - lookahead`` steps follow.
    """
    robot = robot if isinstance(robot, RobotModel) else load_robot(robot)
    reference = validate_poses(reference, what="reference clip")
    if reference.ndim != 3 or len(reference) <= lookahead:
        raise ValueError(f"reference clip needs more than lookahead={lookahead} frames, got shape {reference.shape}")
    if lookahead < 1:
        raise ValueError(f"lookahead must be >= 1 frame, got {lookahead}")
    solver = solver or TwoStageCLIK(robot)
    q = start_configuration(solver, reference[0])
    steps = len(reference) - lookahead
    proposed = np.empty((steps, NUM_KEYPOINTS, 7))
    executed = np.empty((steps, NUM_KEYPOINTS, 7))
    joints = np.empty((steps + 1, robot.nq))
    joints[0] = q
    t_prop, t_clik, t_step = np.empty(steps), np.empty(steps), np.empty(steps)
    converged = np.empty(steps, dtype=bool)
    state = robot.keypoint_poses(q)
    ee = list(END_EFFECTOR_INDICES)
    for t in range(steps):
        t0 = time.perf_counter()
        goal = reference[t + lookahead, ee]
        proposal = proposer(state, goal, task)
        t1 = time.perf_counter()
        result = solver.solve(proposal, q_init=q)
        t2 = time.perf_counter()
        q = result.q
        state = robot.keypoint_poses(q)
        t3 = time.perf_counter()
        proposed[t], executed[t], joints[t + 1], converged[t] = proposal, state, q, result.converged
        t_prop[t], t_clik[t], t_step[t] = (t1 - t0) * 1e3, (t2 - t1) * 1e3, (t3 - t0) * 1e3
    return Rollout(
        method=method,
        robot=robot.spec.name,
        clip_id=clip_id,
        task=task,
        reference=reference[lookahead:],
        proposed=proposed,
        executed=executed,
        joints=joints,
        proposer_ms=t_prop,
        clik_ms=t_clik,
        step_ms=t_step,
        clik_converged=converged,
    )


# -- baselines (the same loop, another proposer) -----------------------------------------------------


def hold_pose(state: np.ndarray, goal: np.ndarray, task: str) -> np.ndarray:
    """Baseline "hold the current pose": never moves."""
    return state


def goal_only_ik(state: np.ndarray, goal: np.ndarray, task: str) -> np.ndarray:
    """Baseline "IK to the goal": the end-effectors jump to the goal, every other keypoint is asked
    to stay where it is (what a plain retargeting IK does without a model of human posture)."""
    out = np.array(state, copy=True)
    out[list(END_EFFECTOR_INDICES)] = goal
    return out


def reference_oracle(reference: np.ndarray, lookahead: int) -> PoseProposer:
    """The ground-truth row: propose the reference pose itself (the CLIK's own error floor)."""
    it = iter(reference[lookahead:])

    def propose(state: np.ndarray, goal: np.ndarray, task: str) -> np.ndarray:
        return next(it)

    return propose


def policy_proposer(policy) -> PoseProposer:
    """Wrap a loaded HubePolicy as a proposer for one robot at a time.

    The situation sentence is constant along a clip, so its embedding is computed once per sentence by
    the checkpoint's own preprocessor; each step then calls the network directly on (state, goal,
    embedding). That is what ``predict_poses`` computes (HuBE keeps LeRobot's normalisers at IDENTITY,
    checked by its config), without running the processor pipelines every step.
    """
    import torch

    from lerobot_hube.policies.hube import OBS_GOAL, OBS_SITUATION_EMBEDDING

    embeddings: dict[str, object] = {}
    device = next(policy.parameters()).device

    on_cpu = device.type == "cpu"
    net = policy.model

    def propose(state: np.ndarray, goal: np.ndarray, task: str) -> np.ndarray:
        if policy.config.use_situation and task not in embeddings:
            st = torch.as_tensor(np.reshape(state, (1, -1)), dtype=torch.float32, device=device)
            gl = torch.as_tensor(np.reshape(goal, (1, -1)), dtype=torch.float32, device=device)
            pre, _ = policy.processors()
            embeddings[task] = pre({"observation.state": st, OBS_GOAL: gl, "task": [task]})[OBS_SITUATION_EMBEDDING]
        with torch.inference_mode():  # the output leaves torch right away: no autograd state at all
            if on_cpu:  # the frame maths in numpy, the network in torch (HubeNet.step_numpy)
                return net.step_numpy(state, goal, embeddings.get(task))
            st = torch.as_tensor(np.reshape(state, (1, -1)), dtype=torch.float32, device=device)
            gl = torch.as_tensor(np.reshape(goal, (1, -1)), dtype=torch.float32, device=device)
            world, _, _ = net(st, gl, embeddings.get(task))
        return world[0].double().cpu().numpy()

    return propose


def rollout_methods(
    policy,
    robot: str | RobotModel,
    reference: np.ndarray,
    task: str,
    *,
    lookahead: int,
    clip_id: str = "",
    methods: Sequence[str] = ("hube", "hold", "goal_ik", "ground_truth"),
) -> dict[str, Rollout]:
    """The policy and the baselines on the same clip, robot and solver settings."""
    robot = robot if isinstance(robot, RobotModel) else load_robot(robot)
    solver = TwoStageCLIK(robot)
    proposers: dict[str, PoseProposer] = {
        "hold": hold_pose,
        "goal_ik": goal_only_ik,
        "ground_truth": reference_oracle(reference, lookahead),
    }
    if policy is not None:
        proposers["hube"] = policy_proposer(policy)
    return {
        m: run_closed_loop(
            proposers[m], robot, reference, task, lookahead=lookahead, method=m, clip_id=clip_id, solver=solver
        )
        for m in methods
        if m in proposers
    }
