"""Converters for user data, each on a small fixture written here in that exact format (round trip)."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lerobot_hube import skeleton as sk
from lerobot_hube.datasets_cfg import converters as cv
from lerobot_hube.datasets_cfg.clips import DatasetError
from lerobot_hube.datasets_cfg.hpose_mini import load_hpose_mini

KP = ("pelvis", "neck", "head", "l_shoulder", "l_elbow", "l_wrist", "r_shoulder", "r_elbow", "r_wrist")


def _joints_from_hpose(poses):
    """Joint centres (z up, m) from HPose-mini keypoints, plus hips and an upper spine point."""
    pos = {k: poses[:, sk.KEYPOINT_INDEX[k], :3] for k in KP}
    left = sk.quat_rotate(poses[:, 0, 3:], np.array([0.0, 1.0, 0.0]))
    pos["l_hip"] = pos["pelvis"] + 0.09 * left - [0, 0, 0.05]
    pos["r_hip"] = pos["pelvis"] - 0.09 * left - [0, 0, 0.05]
    pos["spine"] = pos["pelvis"] + 0.7 * (pos["neck"] - pos["pelvis"])
    return pos


@pytest.fixture(scope="module")
def source():
    clip = next(c for c in load_hpose_mini() if c.clip_id == "hpose-mini/punch-0")
    return clip, _joints_from_hpose(clip.poses)


def _write_humanml3d(folder, joints, index, n, scale, captions, split="train", cid="000001"):
    (folder / "new_joints").mkdir(parents=True, exist_ok=True)
    (folder / "texts").mkdir(exist_ok=True)
    arr = np.zeros((len(joints["pelvis"]), n, 3))
    for k, i in index.items():
        arr[:, i] = joints[k] @ cv.HUMANML3D_TO_HPOSE / scale  # inverse of the reader's change of axes
    np.save(folder / "new_joints" / f"{cid}.npy", arr)
    (folder / "texts" / f"{cid}.txt").write_text("\n".join(captions) + "\n")
    (folder / f"{split}.txt").write_text(cid + "\n")
    return arr


def _check_positions(clip, joints):
    for k in KP:
        np.testing.assert_allclose(clip.poses[:, sk.KEYPOINT_INDEX[k], :3], joints[k], atol=1e-9)
    # upper-arm frame's z axis points from the elbow to the shoulder
    z = sk.quat_rotate(clip.poses[:, sk.KEYPOINT_INDEX["l_elbow"], 3:], np.array([0.0, 0.0, 1.0]))
    d = joints["l_shoulder"] - joints["l_elbow"]
    np.testing.assert_allclose(z, d / np.linalg.norm(d, axis=-1, keepdims=True), atol=1e-9)


def test_humanml3d_round_trip_with_captions_and_split(tmp_path, source):
    _, joints = source
    # the fixture is written at 20 fps (HumanML3D's rate); only the geometry matters here
    _write_humanml3d(tmp_path, joints, cv.SMPL22, 22, 1.0, [
        "a person throws a right punch#a/DET person/NOUN#0.0#0.0",
        "someone boxes#someone/PRON#0.0#0.0",
        "the person turns#the/DET#0.5#1.5",
    ], split="test")  # fmt: skip
    clips = cv.load("humanml3d", tmp_path, {})
    whole = next(c for c in clips if c.clip_id == "humanml3d/000001")
    assert whole.sentences == ("A person throws a right punch.", "Someone boxes.") and whole.split == "test"
    assert whole.fps == 20.0
    _check_positions(whole, joints)
    part = next(c for c in clips if c.clip_id == "humanml3d/000001#2")
    assert part.num_frames == 20 and part.sentences == ("The person turns.",)
    _check_positions(part, {k: v[10:30] for k, v in joints.items()})


def test_kit_ml_millimetres_and_integer_fps_build(tmp_path, source):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_hube.datasets_cfg.export import build_dataset

    _, joints = source
    _write_humanml3d(tmp_path / "kit", joints, cv.KIT21, 21, 1e-3, ["a person punches#x#0.0#0.0"])
    clips = cv.load("kit-ml", tmp_path / "kit", {})
    assert clips[0].fps == 12.5
    _check_positions(clips[0], joints)
    report = build_dataset(
        "kit-ml", root=tmp_path / "ds", bodies="human,g1", source_path=tmp_path / "kit", progress=False
    )
    assert report.episodes == 2
    ds = LeRobotDataset("local/hpose-kit-ml", root=tmp_path / "ds")
    assert ds.fps == 25 and ds.meta.total_episodes == 2
    assert set(ds.meta.tasks.index) == {"A person punches."}


def test_nan_gaps_filled_or_clip_dropped_and_reported(tmp_path, source):
    _, joints = source
    short = {k: v.copy() for k, v in joints.items()}
    short["l_wrist"][10:13] = np.nan  # 3 frames at 20 fps < 0.25 s
    _write_humanml3d(tmp_path / "a", short, cv.SMPL22, 22, 1.0, ["a person punches#x#0.0#0.0"])
    out = cv.load("humanml3d", tmp_path / "a", {})
    assert np.all(np.isfinite(out[0].poses))
    np.testing.assert_allclose(
        out[0].poses[11, sk.KEYPOINT_INDEX["l_wrist"], :3],
        0.5 * (joints["l_wrist"][9] + joints["l_wrist"][13]),
        atol=1e-9,
    )
    long = {k: v.copy() for k, v in joints.items()}
    long["r_elbow"][5:25] = np.nan  # 1 s gap: cuts the clip; frames 25-43 (0.9 s) are kept
    _write_humanml3d(tmp_path / "b", long, cv.SMPL22, 22, 1.0, ["x#x#0.0#0.0"], cid="000002")
    _write_humanml3d(tmp_path / "b", joints, cv.SMPL22, 22, 1.0, ["y#y#0.0#0.0"], cid="000003")
    gone = {k: v.copy() for k, v in joints.items()}
    gone["head"][2:41] = np.nan  # nothing of 0.5 s or more is left: the clip is dropped
    _write_humanml3d(tmp_path / "b", gone, cv.SMPL22, 22, 1.0, ["z#z#0.0#0.0"], cid="000004")
    out = cv.load("humanml3d", tmp_path / "b", {})
    assert [c.clip_id for c in out] == ["humanml3d/000002@1", "humanml3d/000003"]
    np.testing.assert_allclose(
        out[0].poses[:, sk.KEYPOINT_INDEX["r_elbow"], :3], joints["r_elbow"][25:], atol=1e-9
    )
    report = " | ".join(cv.LAST_REPORT)
    assert "000002: dropped frames 0-5" in report and "000004: dropped frames 0-2" in report
    assert "000004: 39 frames in NaN gaps" in report


def _bvh_text(frames):
    """A 7-joint arm-and-spine BVH in centimetres, y up, channel order Zrotation Xrotation Yrotation."""
    hier = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT LeftUpLeg
  {
    OFFSET 9 -5 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 -40 0
    }
  }
  JOINT RightUpLeg
  {
    OFFSET -9 -5 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 -40 0
    }
  }
  JOINT Spine
  {
    OFFSET 0 30 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT Neck
    {
      OFFSET 0 15 0
      CHANNELS 3 Zrotation Xrotation Yrotation
      JOINT Head
      {
        OFFSET 0 20 0
        CHANNELS 3 Zrotation Xrotation Yrotation
        End Site
        {
          OFFSET 0 5 0
        }
      }
      JOINT LeftArm
      {
        OFFSET 18 0 0
        CHANNELS 3 Zrotation Xrotation Yrotation
        JOINT LeftForeArm
        {
          OFFSET 0 -28 0
          CHANNELS 3 Zrotation Xrotation Yrotation
          JOINT LeftHand
          {
            OFFSET 0 -25 0
            CHANNELS 3 Zrotation Xrotation Yrotation
            End Site
            {
              OFFSET 0 -8 0
            }
          }
        }
      }
      JOINT RightArm
      {
        OFFSET -18 0 0
        CHANNELS 3 Zrotation Xrotation Yrotation
        JOINT RightForeArm
        {
          OFFSET 0 -28 0
          CHANNELS 3 Zrotation Xrotation Yrotation
          JOINT RightHand
          {
            OFFSET 0 -25 0
            CHANNELS 3 Zrotation Xrotation Yrotation
            End Site
            {
              OFFSET 0 -8 0
            }
          }
        }
      }
    }
  }
}
MOTION
"""
    lines = [" ".join(f"{v:.6f}" for v in row) for row in frames]
    return hier + f"Frames: {len(frames)}\nFrame Time: 0.033333\n" + "\n".join(lines) + "\n"


BVH_MAP = {
    "pelvis": "Hips", "l_hip": "LeftUpLeg", "r_hip": "RightUpLeg", "spine": "Spine", "neck": "Neck", "head": "Head",
    "l_shoulder": "LeftArm", "l_elbow": "LeftForeArm", "l_wrist": "LeftHand",
    "r_shoulder": "RightArm", "r_elbow": "RightForeArm", "r_wrist": "RightHand",
}  # fmt: skip
# 6 root channels + 11 joints x 3 rotations
N_CH = 6 + 3 * 11


def test_bvh_forward_kinematics_against_scipy(tmp_path):
    rng = np.random.default_rng(0)
    frames = np.zeros((4, N_CH))
    frames[:, :3] = [[0, 90, 0]] * 4
    frames[1:, 3:] = rng.uniform(-40, 40, size=(3, N_CH - 3))
    (tmp_path / "take.bvh").write_text(_bvh_text(frames))
    src = {"type": "bvh", "joint_map": BVH_MAP, "scale": 0.01, "up": "y", "forward": "z"}
    (clip,) = cv.load("bvh", tmp_path, src)
    assert abs(clip.fps - 30.0) < 0.01
    # Rest frame (all zero): anatomical identity everywhere, BVH x (the model's left) -> HPose y.
    np.testing.assert_allclose(clip.poses[0, :, 3:], np.tile([0, 0, 0, 1.0], (11, 1)), atol=1e-9)
    np.testing.assert_allclose(
        clip.poses[0, sk.KEYPOINT_INDEX["l_shoulder"], :3], [0.0, 0.18, 1.35], atol=1e-9
    )
    # Independent FK of the left wrist with scipy (intrinsic ZXY = Rz Rx Ry) along Hips-Spine-Neck-LeftArm-LeftForeArm.
    order = [
        "Hips",
        "LeftUpLeg",
        "RightUpLeg",
        "Spine",
        "Neck",
        "Head",
        "LeftArm",
        "LeftForeArm",
        "LeftHand",
        "RightArm",
    ]
    col = {name: 6 + 3 * (i - 1) for i, name in enumerate(order) if i > 0}
    offsets = {
        "Spine": [0, 30, 0],
        "Neck": [0, 15, 0],
        "LeftArm": [18, 0, 0],
        "LeftForeArm": [0, -28, 0],
        "LeftHand": [0, -25, 0],
    }
    for t in range(1, 4):
        r = Rotation.from_euler("ZXY", frames[t, 3:6], degrees=True)
        p = np.array([0, 90, 0.0])
        for name in ("Spine", "Neck", "LeftArm", "LeftForeArm", "LeftHand"):
            p = p + r.apply(offsets[name])
            r = r * Rotation.from_euler("ZXY", frames[t, col[name] : col[name] + 3], degrees=True)
        expect = (
            np.array([p[2], p[0], p[1]]) * 0.01
        )  # BVH y up, z forward, x left -> HPose (x'=z, y'=x, z'=y)
        np.testing.assert_allclose(clip.poses[t, sk.KEYPOINT_INDEX["l_wrist"], :3], expect, atol=1e-9)


def test_bvh_bad_input_names_the_file(tmp_path):
    (tmp_path / "bad.bvh").write_text("this is not a bvh file")
    with pytest.raises(DatasetError, match=r"bad\.bvh: not a BVH file"):
        cv.load("bvh", tmp_path / "bad.bvh", {"joint_map": BVH_MAP})
    (tmp_path / "short.bvh").write_text(_bvh_text(np.zeros((2, N_CH)))[:-20])
    with pytest.raises(DatasetError, match=r"short\.bvh"):
        cv.load("bvh", tmp_path / "short.bvh", {"joint_map": BVH_MAP})
    (tmp_path / "ok.bvh").write_text(_bvh_text(np.zeros((2, N_CH))))
    with pytest.raises(DatasetError, match="not in the file"):
        cv.load("bvh", tmp_path / "ok.bvh", {"joint_map": {**BVH_MAP, "head": "Skull"}})


MARKERS = {  # joint -> two markers 2 cm either side of the joint centre along y (file frame)
    "pelvis": ("LASI", "RASI"), "l_hip": ("LHA", "LHB"), "r_hip": ("RHA", "RHB"), "neck": ("C7", "CLAV"),
    "head": ("LFHD", "RFHD"), "l_shoulder": ("LSHA", "LSHB"), "l_elbow": ("LELB", "LIEL"), "l_wrist": ("LWRA", "LWRB"),
    "r_shoulder": ("RSHA", "RSHB"), "r_elbow": ("RELB", "RIEL"), "r_wrist": ("RWRA", "RWRB"),
}  # fmt: skip


def _write_c3d(path, joints, rate=100.0, gaps=()):
    import c3d

    labels = [m for pair in MARKERS.values() for m in pair]
    writer = c3d.Writer(point_rate=rate)
    frames = []
    for t in range(len(joints["pelvis"])):
        pts = np.zeros((len(labels), 5), dtype=np.float32)
        for i, m in enumerate(labels):
            k = next(k for k, v in MARKERS.items() if m in v)
            sign = 1.0 if MARKERS[k][0] == m else -1.0
            p_z_up = joints[k][t] + sign * np.array([0.0, 0.02, 0.0])
            pts[i, :3] = np.array([p_z_up[0], p_z_up[2], -p_z_up[1]]) * 1000.0  # z up -> y up, mm
            pts[i, 3] = -1.0 if (m, t) in gaps else 0.0
        frames.append((pts, np.zeros((0, 0), dtype=np.float32)))
    writer.add_frames(frames)
    writer.set_point_labels(labels)
    with open(path, "wb") as fh:
        writer.write(fh)


def test_c3d_marker_map_round_trip_with_gap_filling(tmp_path, source):
    _, joints = source
    _write_c3d(tmp_path / "take.c3d", joints, gaps={("LWRA", t) for t in (20, 21)})
    src = {"marker_map": {k: list(v) for k, v in MARKERS.items()}, "up": "y", "forward": "x"}
    (out,) = cv.load("c3d", tmp_path, src)
    assert out.fps == 100.0
    keep = np.ones(len(joints["pelvis"]), dtype=bool)
    keep[[20, 21]] = False
    for k in KP:  # float32 mm storage: 1e-4 m
        np.testing.assert_allclose(out.poses[keep, sk.KEYPOINT_INDEX[k], :3], joints[k][keep], atol=1e-4)
    # the lost marker's frames are filled linearly between its neighbours 19 and 22
    w = joints["l_wrist"]
    np.testing.assert_allclose(
        out.poses[[20, 21], sk.KEYPOINT_INDEX["l_wrist"], :3],
        [w[19] + (w[22] - w[19]) / 3, w[19] + 2 * (w[22] - w[19]) / 3],
        atol=1e-4,
    )
    (tmp_path / "junk.c3d").write_bytes(b"\x00" * 300)
    with pytest.raises(DatasetError, match=r"junk\.c3d"):
        cv.load("c3d", tmp_path / "junk.c3d", src)
    with pytest.raises(DatasetError, match="not in the file"):
        cv.load("c3d", tmp_path / "take.c3d", {"marker_map": {**src["marker_map"], "head": ["NOPE"]}})


def test_amass_and_motionx_formats_are_checked(tmp_path):
    np.savez(tmp_path / "wrong.npz", poses=np.zeros((5, 72)), trans=np.zeros((5, 3)), mocap_framerate=120.0)
    with pytest.raises(DatasetError, match=r"wrong\.npz: 'poses' must be \(T, 156\)"):
        cv.read_amass_npz(tmp_path / "wrong.npz")
    np.savez(tmp_path / "nope.npz", x=np.zeros(3))
    with pytest.raises(DatasetError, match=r"nope\.npz: not an AMASS file"):
        cv.read_amass_npz(tmp_path / "nope.npz")
    np.savez(
        tmp_path / "ok.npz",
        poses=np.zeros((5, 156)),
        trans=np.zeros((5, 3)),
        mocap_framerate=120.0,
        betas=np.zeros(16),
    )
    assert cv.read_amass_npz(tmp_path / "ok.npz")["poses"].shape == (5, 156)
    with pytest.raises(DatasetError, match=r"smplx|body model"):
        cv.load("amass", tmp_path / "ok.npz", {"body_models": str(tmp_path / "models")})
    np.save(tmp_path / "m.npy", np.zeros((5, 300)))
    with pytest.raises(DatasetError, match=r"m\.npy: Motion-X motions are \(T, 322\)"):
        cv.read_motionx(tmp_path / "m.npy")
    assert cv.read_motionx(_save(tmp_path / "ok.npy", np.zeros((5, 322)))).shape == (5, 322)
    with pytest.raises(DatasetError, match="unknown source type"):
        cv.load("fbx", tmp_path, {})


def _save(path, arr):
    np.save(path, arr)
    return path


def test_humanml3d_wrong_shapes_and_texts(tmp_path):
    (tmp_path / "new_joints").mkdir()
    np.save(tmp_path / "new_joints" / "x.npy", np.zeros((10, 17, 3)))
    with pytest.raises(DatasetError, match=r"x\.npy: expected joints of shape \(T, 22, 3\)"):
        cv.load("humanml3d", tmp_path, {})
    (tmp_path / "t.txt").write_text("no hashes here\n")
    with pytest.raises(DatasetError, match=r"t\.txt line 1"):
        cv.parse_text_file(tmp_path / "t.txt")
    with pytest.raises(DatasetError, match="no new_joints"):
        cv.load("humanml3d", tmp_path / "t.txt", {})
