"""Two-stage / single-stage CLIK and the SE(3) target filter, on the real robot models (no mocks).

Round trips: smooth random joint trajectories within the limits -> forward kinematics -> keypoint
targets -> CLIK with warm start; the solution must reproduce every keypoint to 1 mm / 0.01 rad on
at least 98% of frames and never leave the joint limits.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from lerobot_hube.robots.clik import (
    ARM_KEYPOINTS,
    TORSO_KEYPOINTS,
    CLIKConfig,
    CLIKError,
    SingleStageCLIK,
    TwoStageCLIK,
    _stage_plans,
    log3_batch,
    quats_to_matrices,
    smooth_joint_trajectory,
)
from lerobot_hube.robots.model import load_robot
from lerobot_hube.robots.se3_filter import SE3Filter
from lerobot_hube.skeleton import (
    KEYPOINT_INDEX,
    PoseError,
    quat_angle,
    quat_canonical,
    quat_from_axis_angle,
    quat_multiply,
    quat_to_matrix,
)

ROBOTS = ("g1", "h1", "talos", "gr1")
# 30 fps; each trajectory ramps out of rest over 1.5 s (45 frames), then moves over the joint ranges:
# 2 x 75 = 150 frames of random motion per robot, 240 frames in all.
FRAMES = 240
TRAJECTORIES = 2


def _within_limits(robot, q: np.ndarray) -> bool:
    return bool(np.all(q >= robot.lower) and np.all(q <= robot.upper))


def _fk_errors(robot, q: np.ndarray, targets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-keypoint position (m) and angle (rad) errors of configuration q, independently of the solver."""
    poses = robot.keypoint_poses(q)
    return np.linalg.norm(poses[:, :3] - targets[:, :3], axis=1), quat_angle(poses[:, 3:], targets[:, 3:])


@pytest.mark.parametrize("name", ROBOTS)
@pytest.mark.parametrize("solver_cls", [TwoStageCLIK, SingleStageCLIK])
def test_round_trip_along_smooth_trajectories(name: str, solver_cls) -> None:
    robot = load_robot(name)
    rng = np.random.default_rng(7)
    qs = np.concatenate(
        [smooth_joint_trajectory(robot, FRAMES // TRAJECTORIES, rng) for _ in range(TRAJECTORIES)]
    )
    assert all(_within_limits(robot, q) for q in qs)
    targets = robot.keypoint_trajectory(qs)
    solver = solver_cls(robot)
    ok = 0
    for i, target in enumerate(targets):
        if i % (FRAMES // TRAJECTORIES) == 0:
            solver.reset()  # a new trajectory starts at rest
        res = solver.solve(target)
        assert _within_limits(robot, res.q), "joint limits violated"
        pe, ang = _fk_errors(robot, res.q, target)
        # The residuals the solver reports are the real ones.
        np.testing.assert_allclose(res.position_error, pe, atol=1e-9)
        np.testing.assert_allclose(res.angle_error, ang, atol=1e-6)
        assert res.converged == bool(pe.max() <= 1e-3 and ang.max() <= 1e-2)
        ok += res.converged
        # Locked joints (legs, grippers) never move.
        moving = np.concatenate([robot.group_indices(g) for g in ("torso", "left_arm", "right_arm")])
        locked = np.setdiff1d(np.arange(robot.nq), moving)
        np.testing.assert_array_equal(res.q[locked], robot.q_rest[locked])
    assert ok >= 0.98 * FRAMES, f"{name}: only {ok}/{FRAMES} frames within 1 mm / 0.01 rad"


@pytest.mark.parametrize("name", ROBOTS)
def test_residual_jacobians_match_finite_differences(name: str) -> None:
    robot = load_robot(name)
    rng = np.random.default_rng(3)
    qs = smooth_joint_trajectory(robot, 90, rng)
    solver = TwoStageCLIK(robot)
    single = SingleStageCLIK(robot)
    # Targets from a nearby configuration: residuals are non-zero (up to a few tenths of a rad).
    q, q_target = qs[60], qs[64]
    p_w, rt_w = solver.world_targets(robot.keypoint_poses(q_target))
    for stage in (*solver.stages, *single.stages):
        if stage is solver.stages[1]:
            tp, trt = solver.arm_targets(p_w, rt_w, q)  # through the torso motion of q
        else:
            tp, trt = stage.stage_targets(p_w, rt_w)
        x = q[stage.full_index]
        analytic = stage.residual_jacobian(x, tp, trt)
        eps = 1e-6
        numeric = np.empty_like(analytic)
        for i in range(stage.nv):
            dx = np.zeros(stage.nv)
            dx[i] = eps
            numeric[:, i] = (stage.evaluate(x + dx, tp, trt)[0] - stage.evaluate(x - dx, tp, trt)[0]) / (
                2 * eps
            )
        np.testing.assert_allclose(analytic, numeric, atol=1e-6, rtol=1e-5)
        # The solver's orientation rows (J_w) differ from the exact ones by O(|e_R|) only:
        # |Jl^-1(e) - I| <= |e| (spectral norm, |e| < pi/2).
        r, jac = stage.evaluate(x, tp, trt)
        k = len(stage.keypoints)
        for i in range(k):
            rows = slice(3 * k + 3 * i, 3 * k + 3 * i + 3)
            theta = np.linalg.norm(r[rows])
            assert theta < np.pi / 2
            assert (
                np.linalg.norm(jac[rows] - analytic[rows], 2) <= theta * np.linalg.norm(jac[rows], 2) + 1e-12
            )


def test_frame_jacobians_match_finite_differences_of_frame_placements() -> None:
    """The LOCAL_WORLD_ALIGNED frame Jacobians the solver reads: d p / dq and the world angular velocity."""
    robot = load_robot("g1")
    (stage,) = SingleStageCLIK(robot).stages
    model = stage.model
    data = model.createData()
    rng = np.random.default_rng(0)
    q = smooth_joint_trajectory(robot, 60, rng)[-1][stage.full_index]
    for k in ("l_hand", "r_elbow", "head"):
        for kind in ("pos", "rot"):
            fid = model.getFrameId(f"hube_{kind}_{k}")
            pin.computeJointJacobians(model, data, q)
            jac = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
            pin.framesForwardKinematics(model, data, q)
            m0 = data.oMf[fid].copy()
            for i in range(stage.nv):
                dq = np.zeros(stage.nv)
                dq[i] = 1e-7
                pin.framesForwardKinematics(model, data, q + dq)
                m1 = data.oMf[fid]
                np.testing.assert_allclose((m1.translation - m0.translation) / 1e-7, jac[:3, i], atol=1e-5)
                np.testing.assert_allclose(
                    pin.log3(m1.rotation @ m0.rotation.T) / 1e-7, jac[3:, i], atol=1e-5
                )


@pytest.mark.parametrize("name", ROBOTS)
def test_kinematics_views_follow_pinocchio_data(name: str) -> None:
    """The solver reads joint placements and the joint Jacobian through numpy views of pin.Data:
    after every computeJointJacobians they must hold what Pinocchio's own accessors return."""
    robot = load_robot(name)
    rng = np.random.default_rng(1)
    for stage in TwoStageCLIK(robot).stages + SingleStageCLIK(robot).stages:
        kin = stage.kin
        for q_full in smooth_joint_trajectory(robot, 80, rng)[40::20]:
            q = q_full[stage.full_index]
            kin.compute(q)
            x = kin.placements()
            for j in range(stage.model.njoints):
                m = kin.data.oMi[j]
                np.testing.assert_array_equal(x[12 * j : 12 * j + 9].reshape(3, 3).T, m.rotation)
                np.testing.assert_array_equal(x[12 * j + 9 : 12 * j + 12], m.translation)
            assert x[-1] == 1.0
            want = pin.computeJointJacobians(stage.model, stage.model.createData(), q)
            np.testing.assert_array_equal(kin.J, np.reshape(want, (6, stage.nv)))


def test_reduced_models_built_once_and_keep_keypoint_frames() -> None:
    a, b = TwoStageCLIK("g1"), TwoStageCLIK("g1")
    plans = _stage_plans("g1", "two_stage")
    assert _stage_plans("g1", "two_stage") is plans  # cached, not rebuilt
    for s_a, s_b, plan in zip(a.stages, b.stages, plans, strict=True):
        assert s_a.model is plan.model and s_b.model is plan.model  # shared reduced model
        assert s_a.data is not s_b.data  # but each solver has its own data
    torso, arms = plans
    robot = load_robot("g1")
    assert torso.nv == len(robot.spec.groups["torso"])
    assert arms.nv == len(robot.spec.groups["left_arm"]) + len(robot.spec.groups["right_arm"])
    for stage, kps in ((torso, TORSO_KEYPOINTS), (arms, ARM_KEYPOINTS)):
        for k in kps:
            assert stage.model.existFrame(f"hube_pos_{k}") and stage.model.existFrame(f"hube_rot_{k}")


def test_general_anchor_path_matches_single_anchor_shortcut() -> None:
    """Stage 2's target mapping through the torso: the per-anchor path gives the same solutions as
    the one-anchor shortcut the four robots use."""
    robot = load_robot("gr1")
    targets = robot.keypoint_trajectory(smooth_joint_trajectory(robot, 70, np.random.default_rng(9)))
    fast, general = TwoStageCLIK(robot), TwoStageCLIK(robot)
    assert fast.stages[1]._single_anchor is not None
    general.stages[1]._single_anchor = None  # this solver's own copy of the stage
    for t in targets:
        a, b = fast.solve(t), general.solve(t)
        np.testing.assert_allclose(a.q, b.q, atol=1e-12)
        assert a.converged


def test_warm_start_takes_fewer_steps_than_cold() -> None:
    robot = load_robot("g1")
    qs = smooth_joint_trajectory(robot, 80, np.random.default_rng(11))
    targets = robot.keypoint_trajectory(qs)
    warm, cold = TwoStageCLIK(robot), TwoStageCLIK(robot, warm_start=False)
    warm_steps = [warm.solve(t).iterations for t in targets]
    cold_steps = [cold.solve(t).iterations for t in targets[40:]]
    assert np.mean(warm_steps[40:]) < 0.5 * np.mean(cold_steps)
    assert max(warm_steps[40:]) <= 6
    # Passing the previous solution back as q_init is the same as the implicit warm start.
    a, b = TwoStageCLIK(robot), TwoStageCLIK(robot)
    qa = qb = None
    for t in targets[:50]:
        ra, rb = a.solve(t), b.solve(t, q_init=qb)
        np.testing.assert_array_equal(ra.q, rb.q)
        qa, qb = ra.q, rb.q.copy()
    assert qa is not None


def test_stage_one_moves_only_the_torso() -> None:
    """Changing only arm targets leaves the torso where it was; the arms follow."""
    robot = load_robot("talos")
    solver = TwoStageCLIK(robot)
    q = smooth_joint_trajectory(robot, 60, np.random.default_rng(5))[-1]
    base = solver.solve(robot.keypoint_poses(q), q_init=q)
    assert base.converged
    q2 = q.copy()
    q2[robot.group_indices("left_arm")] += 0.05
    res = solver.solve(robot.keypoint_poses(q2))
    torso = robot.group_indices("torso")
    np.testing.assert_array_equal(res.q[torso], base.q[torso])
    assert res.converged


def test_targets_with_joints_on_their_limits_are_reached() -> None:
    """Targets whose configuration has joints exactly on a limit: the projected step must not stall."""
    robot = load_robot("g1")
    q_true = smooth_joint_trajectory(robot, 60, np.random.default_rng(8))[-1]
    for group, bound in (("left_arm", robot.upper), ("right_arm", robot.lower)):
        idx = robot.group_indices(group)[[0, 3, 5]]  # shoulder pitch, elbow, wrist pitch
        q_true[idx] = bound[idx]
    start = q_true.copy()
    moving = np.concatenate([robot.group_indices(g) for g in ("torso", "left_arm", "right_arm")])
    start[moving] = np.clip(
        q_true[moving] + 0.15 * np.sign(robot.q_rest[moving] - q_true[moving] + 1e-9),
        robot.lower[moving],
        robot.upper[moving],
    )
    for solver in (TwoStageCLIK(robot), SingleStageCLIK(robot)):
        res = solver.solve(robot.keypoint_poses(q_true), q_init=start)
        assert _within_limits(robot, res.q)
        assert res.converged, (res.max_position_error, res.max_angle_error)


def test_random_restarts_never_make_a_cold_solve_worse() -> None:
    robot = load_robot("g1")
    targets = robot.keypoint_trajectory(smooth_joint_trajectory(robot, 120, np.random.default_rng(0)))[60:]
    plain = TwoStageCLIK(robot, warm_start=False)
    restarting = TwoStageCLIK(robot, CLIKConfig(restarts=6, seed=1), warm_start=False)
    failed = [t for t in targets if not plain.solve(t).converged][:3]
    assert failed, "expected some cold solves far from rest to end in a local minimum"
    improved = 0
    for t in failed:
        a, b = plain.solve(t), restarting.solve(t)
        assert _within_limits(robot, b.q)
        score = lambda r: max(r.max_position_error / 1e-3, r.max_angle_error / 1e-2)  # noqa: E731
        assert score(b) <= score(a) + 1e-12
        assert b.iterations > a.iterations
        improved += b.converged
    assert improved >= 1


@pytest.mark.parametrize("name", ROBOTS)
def test_solve_cold_reaches_first_poses_far_from_rest(name: str) -> None:
    """The first pose of a sequence, far from rest and with no previous solution: ``solve_cold``
    converges where a cold solve from rest ends in a local minimum, stays within the limits, reports
    the real residuals, and leaves the solver warm-started on its answer."""
    robot = load_robot(name)
    rng = np.random.default_rng(6)  # from rest, 1 (G1), 11 (H1), 1 (TALOS), 8 (GR1) of these 18 converge
    # Poses 2-5 s into random trajectories (the ramp out of rest takes 1.5 s).
    targets = np.concatenate(
        [robot.keypoint_trajectory(smooth_joint_trajectory(robot, 150, rng))[60::15] for _ in range(3)]
    )
    plain = TwoStageCLIK(robot, warm_start=False)
    solver = TwoStageCLIK(robot)
    from_rest = 0
    for t in targets:
        first = plain.solve(t)
        from_rest += first.converged
        res = solver.solve_cold(t)
        assert res.converged, (res.max_position_error, res.max_angle_error)
        assert _within_limits(robot, res.q)
        assert res.iterations >= first.iterations  # the first try is the cold solve from rest
        pe, ang = _fk_errors(robot, res.q, t)
        np.testing.assert_allclose(res.position_error, pe, atol=1e-9)
        np.testing.assert_allclose(res.angle_error, ang, atol=1e-6)
        again = solver.solve(t)  # warm from the cold answer: already there
        assert again.converged and again.iterations <= 2
        np.testing.assert_allclose(again.q, res.q, atol=1e-2)
    assert from_rest < len(targets), "expected some of these poses to defeat a cold solve from rest"


def test_solve_cold_is_seeded_and_never_worse_than_a_cold_solve() -> None:
    robot = load_robot("g1")
    targets = robot.keypoint_trajectory(smooth_joint_trajectory(robot, 150, np.random.default_rng(5)))[60::20]
    for solver_cls in (TwoStageCLIK, SingleStageCLIK):
        a, b = solver_cls(robot), solver_cls(robot)
        plain = solver_cls(robot, warm_start=False)
        score = lambda r: max(r.max_position_error / 1e-3, r.max_angle_error / 1e-2)  # noqa: E731
        for t in targets:
            ra, rb = a.solve_cold(t, tries=4, seed=3), b.solve_cold(t, tries=4, seed=3)
            np.testing.assert_array_equal(ra.q, rb.q)  # same seed, same answer
            assert _within_limits(robot, ra.q)
            assert score(ra) <= score(plain.solve(t)) + 1e-12


# -- bad input ------------------------------------------------------------------------------------


@pytest.mark.parametrize("solver_cls", [TwoStageCLIK, SingleStageCLIK])
def test_bad_targets_raise_pose_error(solver_cls) -> None:
    robot = load_robot("g1")
    solver = solver_cls(robot)
    good = robot.keypoint_poses(robot.q_rest)
    assert solver.solve(good.ravel()).converged  # flat (77,) is accepted
    bad_nan = good.copy()
    bad_nan[4, 1] = np.nan
    bad_quat = good.copy()
    bad_quat[6, 3:] *= 1.5
    for bad in (good[:10], good[:, :6], np.stack([good, good]), bad_nan, bad_quat, np.zeros((11, 7))):
        with pytest.raises(PoseError):
            solver.solve(bad)
    with pytest.raises(CLIKError, match="q_init"):
        solver.solve(good, q_init=np.zeros(3))
    with pytest.raises(CLIKError, match="non-finite"):
        solver.solve(good, q_init=np.full(robot.nq, np.nan))


@pytest.mark.parametrize("name", ROBOTS)
def test_unreachable_targets_return_best_solution_with_residuals(name: str) -> None:
    robot = load_robot(name)
    solver = TwoStageCLIK(robot)
    cfg = solver.config
    rest = robot.keypoint_poses(robot.q_rest)
    far = rest.copy()
    far[KEYPOINT_INDEX["l_hand"], :3] += [2.0, 1.0, 0.5]  # 2.3 m away: out of reach
    far[KEYPOINT_INDEX["r_wrist"], 3:] = quat_from_axis_angle([0.0, 0.0, 1.0], 3.0)
    res = solver.solve(far)
    assert not res.converged
    assert _within_limits(robot, res.q) and np.all(np.isfinite(res.q))
    pe, ang = _fk_errors(robot, res.q, far)
    np.testing.assert_allclose(res.position_error, pe, atol=1e-9)
    np.testing.assert_allclose(res.angle_error, ang, atol=1e-6)
    assert res.position_error[KEYPOINT_INDEX["l_hand"]] > 1.0
    # The arm reaches towards the target: the hand ends closer than it started.
    assert res.position_error[KEYPOINT_INDEX["l_hand"]] < np.linalg.norm(far[6, :3] - rest[6, :3]) - 0.1
    # It stops on stalled improvement, not by running every iteration.
    assert res.iterations < 2 * cfg.max_iterations
    # Random garbage (random positions within 3 m, random orientations): never an exception.
    rng = np.random.default_rng(1)
    for _ in range(5):
        junk = np.concatenate([rng.uniform(-3, 3, (11, 3)), rng.normal(size=(11, 4))], axis=1)
        junk[:, 3:] /= np.linalg.norm(junk[:, 3:], axis=1, keepdims=True)
        res = solver.solve(junk)
        assert _within_limits(robot, res.q)
        assert np.all(np.isfinite(res.position_error)) and np.all(np.isfinite(res.angle_error))


def test_noisy_unreachable_trajectory_stops_on_stall_near_the_noise_floor() -> None:
    """Generated poses are never exactly reachable: 5 mm / 0.02 rad of noise on every keypoint. The
    solver must settle near the noise level and stop on the stall rule within a few steps."""
    robot = load_robot("g1")
    rng = np.random.default_rng(12)
    clean = robot.keypoint_trajectory(smooth_joint_trajectory(robot, 90, rng))
    noisy = clean.copy()
    noisy[:, 1:, :3] += rng.normal(scale=0.005, size=(90, 10, 3))
    noisy[:, 1:, 3:] = quat_canonical(
        quat_multiply(
            quat_from_axis_angle(rng.normal(size=(90, 10, 3)), np.full((90, 10), 0.02)), noisy[:, 1:, 3:]
        )
    )
    for solver in (TwoStageCLIK(robot), SingleStageCLIK(robot)):
        steps, errs = [], []
        for t in noisy:
            res = solver.solve(t)
            assert _within_limits(robot, res.q)
            steps.append(res.iterations)
            errs.append(res.position_error[1:].mean())
        assert np.mean(errs[45:]) < 0.012  # the noise itself is ~8 mm per keypoint on average
        assert np.mean(steps[45:]) <= 6


def test_tolerances_are_configurable() -> None:
    robot = load_robot("g1")
    q = smooth_joint_trajectory(robot, 60, np.random.default_rng(2))[-1]
    target = robot.keypoint_poses(q)
    loose = TwoStageCLIK(robot, CLIKConfig(position_tolerance=0.02, angle_tolerance=0.2), warm_start=False)
    tight = TwoStageCLIK(robot, CLIKConfig(position_tolerance=1e-6, angle_tolerance=1e-5), warm_start=False)
    a, b = loose.solve(target, q_init=robot.q_rest), tight.solve(target, q_init=robot.q_rest)
    assert a.iterations < b.iterations
    if b.converged:
        assert b.max_position_error <= 1e-6 and b.max_angle_error <= 1e-5


# -- maths helpers --------------------------------------------------------------------------------


def test_log3_batch_and_quaternion_matrices_match_pinocchio() -> None:
    rng = np.random.default_rng(4)
    vecs = rng.normal(size=(200, 3))
    vecs *= (rng.uniform(0, np.pi, 200) / np.linalg.norm(vecs, axis=1))[:, None]
    vecs[0] = 0.0
    vecs[1] = [0.0, 0.0, np.pi - 1e-9]  # near pi: the fallback path
    rots = np.stack([pin.exp3(v) for v in vecs])
    out, theta = log3_batch(rots)
    for o, r in zip(out, rots, strict=True):
        np.testing.assert_allclose(o, pin.log3(r), atol=1e-7)
    np.testing.assert_allclose(theta, np.linalg.norm(vecs, axis=1), atol=1e-7)
    quats = rng.normal(size=(50, 4))
    quats /= np.linalg.norm(quats, axis=1, keepdims=True)
    np.testing.assert_allclose(quats_to_matrices(quats), quat_to_matrix(quats), atol=1e-12)


# -- SE(3) filter ---------------------------------------------------------------------------------


def _random_poses(rng: np.random.Generator, k: int = 11) -> np.ndarray:
    q = rng.normal(size=(k, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 3] < 0] *= -1
    return np.concatenate([rng.uniform(-0.5, 0.5, (k, 3)), q], axis=1)


def test_se3_filter_matches_pinocchio_interpolate_and_converges() -> None:
    rng = np.random.default_rng(0)
    a, b = _random_poses(rng), _random_poses(rng)
    f = SE3Filter(alpha=0.3)
    np.testing.assert_allclose(f(a), a, atol=1e-12)  # first call passes through
    out = f(b)
    for i in range(11):
        want = pin.SE3ToXYZQUAT(pin.SE3.Interpolate(pin.XYZQUATToSE3(a[i]), pin.XYZQUATToSE3(b[i]), 0.3))
        want[3:] *= np.sign(want[6]) or 1.0
        np.testing.assert_allclose(out[i], want, atol=1e-12)
    assert np.all(out[:, 6] >= 0) and np.allclose(np.linalg.norm(out[:, 3:], axis=1), 1.0)
    # A constant target is approached geometrically: the SE(3) distance shrinks by (1 - alpha) per call.
    d_prev = None
    for _ in range(30):
        out = f(b)
        d = max(
            np.linalg.norm(pin.log6(pin.XYZQUATToSE3(o).inverse() * pin.XYZQUATToSE3(t)).vector)
            for o, t in zip(out, b, strict=True)
        )
        if d_prev is not None and d_prev > 1e-9:
            assert d <= 0.7 * d_prev + 1e-12
        d_prev = d
    assert d_prev < 1e-4


def test_se3_filter_alpha_one_passes_through_and_bad_input() -> None:
    rng = np.random.default_rng(1)
    f = SE3Filter(alpha=1.0)
    for _ in range(3):
        p = _random_poses(rng)
        np.testing.assert_allclose(f(p), p, atol=1e-12)
    f = SE3Filter(alpha=0.5)
    f(_random_poses(rng))
    f.reset()
    p = _random_poses(rng)
    np.testing.assert_allclose(f(p), p, atol=1e-12)
    for alpha in (0.0, -0.1, 1.5, float("nan")):
        with pytest.raises(ValueError, match="alpha"):
            SE3Filter(alpha=alpha)
    bad = p.copy()
    bad[0, 0] = np.inf
    for x in (bad, p[:5], np.stack([p, p])):
        with pytest.raises(PoseError):
            f(x)
    assert abs(SE3Filter.alpha_for_time_constant(0.048, 1 / 30) - 0.5) < 0.01
