"""HPose core: segment frames, bone scaling, resampling, the embedded HPose-mini data, annotators."""

import json
import threading
from http.server import BaseHTTPRequestHandler, HTTPServer

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from lerobot_hube import skeleton as sk
from lerobot_hube.datasets_cfg import frames as fr
from lerobot_hube.datasets_cfg.annotate import LLMAnnotator, annotate, template_sentences
from lerobot_hube.datasets_cfg.clips import DatasetError, resample_poses, to_episode_frame
from lerobot_hube.datasets_cfg.hpose_mini import DATA_DIR, load_hpose_mini, load_segments
from lerobot_hube.datasets_cfg.scaling import CHUNK_FRAMES, reference_lengths, scale_bones, scale_bones_loop

# A human rest pose (m): upright, facing +x, arms hanging, z up, y left.
REST_JOINTS = {
    "pelvis": [0.0, 0.0, 1.0], "l_hip": [0.0, 0.1, 0.95], "r_hip": [0.0, -0.1, 0.95],
    "spine": [0.0, 0.0, 1.3], "neck": [0.0, 0.0, 1.45], "head": [0.0, 0.0, 1.65],
    "l_shoulder": [0.0, 0.18, 1.45], "l_elbow": [0.0, 0.18, 1.17], "l_wrist": [0.0, 0.18, 0.92],
    "r_shoulder": [0.0, -0.18, 1.45], "r_elbow": [0.0, -0.18, 1.17], "r_wrist": [0.0, -0.18, 0.92],
}  # fmt: skip


def _rest(T=1):
    return {k: np.tile(np.array(v), (T, 1)) for k, v in REST_JOINTS.items()}


def test_rest_pose_frames_are_identity():
    poses = fr.keypoints_from_joint_positions(_rest(3))
    assert poses.shape == (3, 11, 7)
    np.testing.assert_allclose(poses[..., 3:], np.tile([0, 0, 0, 1.0], (3, 11, 1)), atol=1e-12)


def test_frames_follow_a_rigid_rotation_of_the_body():
    rot = Rotation.from_euler("zyx", [0.7, 0.2, -0.1])
    j = {k: rot.apply(v) for k, v in _rest(2).items()}
    poses = fr.keypoints_from_joint_positions(j)
    expect = np.tile(rot.as_quat(), (2, 11, 1))
    assert np.all(sk.quat_angle(poses[..., 3:], expect) < 1e-9)


def test_elbow_flexion_rotates_the_forearm_about_its_left_axis():
    j = _rest(1)
    j["l_wrist"] = j["l_elbow"] + [[0.25, 0.0, 0.0]]  # forearm forward: 90 deg flexion
    poses = fr.keypoints_from_joint_positions(j)
    q = poses[0, sk.KEYPOINT_INDEX["l_wrist"], 3:]
    # flexion lifts the forearm forward: a rotation of -90 deg about +y (z axis -> +x)
    np.testing.assert_allclose(Rotation.from_quat(q).as_rotvec(), [0, -np.pi / 2, 0], atol=1e-9)
    np.testing.assert_allclose(poses[0, sk.KEYPOINT_INDEX["l_elbow"], 3:], [0, 0, 0, 1], atol=1e-9)


def test_gram_schmidt_orthonormal_and_keeps_the_primary_axis():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(100, 3)), rng.normal(size=(100, 3))
    for pa, sa in (("z", "y"), ("y", "x"), ("x", "z"), ("z", "x")):
        r = fr.gram_schmidt(a, b, pa, sa)
        np.testing.assert_allclose(np.swapaxes(r, 1, 2) @ r, np.broadcast_to(np.eye(3), r.shape), atol=1e-12)
        np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-12)
        np.testing.assert_allclose(
            r[:, :, "xyz".index(pa)], a / np.linalg.norm(a, axis=1, keepdims=True), atol=1e-12
        )


def test_rest_calibration_makes_the_rest_pose_identity():
    raw = Rotation.random(5, random_state=1).as_matrix()
    calib = fr.calibration_from_rest(raw[0])
    np.testing.assert_allclose(fr.apply_calibration(raw[0], calib), np.eye(3), atol=1e-12)
    rel = fr.apply_calibration(raw, calib)
    # body-fixed: relative rotations between frames are unchanged
    np.testing.assert_allclose(rel[1] @ rel[0].T, raw[1] @ raw[0].T, atol=1e-12)


def _random_clip(T=50, seed=0):
    j = _rest(T)
    rng = np.random.default_rng(seed)
    for k in j:
        j[k] = j[k] + 0.03 * rng.normal(size=(T, 3))
    return fr.keypoints_from_joint_positions(j)


def test_bone_scaling_sets_fixed_lengths_and_keeps_directions_and_orientations():
    poses = _random_clip()
    target = np.array([0.5, 0.1, 0.12, 0.2, 0.18, 0.0, 0.12, 0.2, 0.18, 0.0])
    out = scale_bones(poses, target)
    lengths = sk.bone_lengths(out)
    for i, b in enumerate(sk.BONES):
        if b.type is sk.BoneType.FIXED:
            np.testing.assert_allclose(lengths[:, i], target[i], atol=1e-12)
        elif b.type is sk.BoneType.ZERO:
            np.testing.assert_allclose(lengths[:, i], 0.0, atol=1e-12)
        else:  # floating: scaled by target / clip median
            ref = reference_lengths(poses)[i]
            np.testing.assert_allclose(
                lengths[:, i], sk.bone_lengths(poses)[:, i] * target[i] / ref, rtol=1e-12
            )
    v0, v1 = sk.bone_vectors(poses), sk.bone_vectors(out)
    nz = [i for i, b in enumerate(sk.BONES) if b.type is not sk.BoneType.ZERO]
    unit = lambda v: v / np.linalg.norm(v, axis=-1, keepdims=True)  # noqa: E731
    np.testing.assert_allclose(unit(v1[:, nz]), unit(v0[:, nz]), atol=1e-12)
    np.testing.assert_array_equal(out[..., 3:], poses[..., 3:])
    np.testing.assert_array_equal(out[:, 0], poses[:, 0])
    np.testing.assert_allclose(out, scale_bones_loop(poses, target, reference_lengths(poses)), atol=1e-12)


def test_bone_scaling_across_blocks_batches_and_out_buffers():
    """Several cache blocks (and a ragged last one), leading batch axes, ``out=`` (also in place)."""
    poses = np.concatenate([_random_clip(T=CHUNK_FRAMES + 4, seed=s) for s in range(2)])[
        : 2 * CHUNK_FRAMES + 7
    ]
    target = np.array([0.45, 0.12, 0.1, 0.25, 0.21, 0.0, 0.1, 0.25, 0.21, 0.0])
    ref = reference_lengths(poses)
    expect = scale_bones_loop(poses, target, ref)
    np.testing.assert_allclose(scale_bones(poses, target, ref), expect, atol=1e-12)
    batched = scale_bones(poses[:-3].reshape(3, -1, 11, 7), target, ref)  # 2052 = 3 x 684 frames
    np.testing.assert_allclose(batched.reshape(-1, 11, 7), expect[:-3], atol=1e-12)
    buf = np.full_like(poses, np.nan)
    assert scale_bones(poses, target, ref, out=buf) is buf
    np.testing.assert_allclose(buf, expect, atol=1e-12)
    inplace = poses.copy()
    scale_bones(inplace, target, ref, out=inplace)
    np.testing.assert_allclose(inplace, expect, atol=1e-12)
    with pytest.raises(ValueError, match="out must be a C-contiguous float64"):
        scale_bones(poses, target, ref, out=np.empty((len(poses), 11, 7), dtype=np.float32))
    # a zero-length source bone stays zero; a NaN in one keypoint stays in that keypoint's subtree
    odd = poses[:3].copy()
    odd[0, sk.KEYPOINT_INDEX["l_elbow"], :3] = odd[0, sk.KEYPOINT_INDEX["l_shoulder"], :3]
    odd[1, sk.KEYPOINT_INDEX["r_hand"], :3] = np.nan  # a zero bone's child: overwritten by its parent
    odd[2, sk.KEYPOINT_INDEX["l_wrist"], :3] = np.nan
    np.testing.assert_allclose(scale_bones(odd, target, ref), scale_bones_loop(odd, target, ref), atol=1e-12)


def test_resample_matches_scipy_slerp_and_linear_positions():
    rng = np.random.default_rng(3)
    T = 12
    times = np.cumsum(rng.uniform(0.02, 0.05, size=T))
    rots = Rotation.random(T * 11, random_state=4)
    poses = np.concatenate((rng.normal(size=(T, 11, 3)), rots.as_quat().reshape(T, 11, 4)), axis=-1)
    out = resample_poses(poses, times, 30)
    t_new = times[0] + np.arange(out.shape[0]) / 30
    assert t_new[-1] <= times[-1] + 1e-12
    for k in (0, 5, 10):
        ref = Slerp(times, Rotation.from_quat(poses[:, k, 3:]))(t_new).as_quat()
        assert np.max(sk.quat_angle(out[:, k, 3:], ref)) < 1e-7
        np.testing.assert_allclose(
            out[:, k, :3],
            np.stack([np.interp(t_new, times, poses[:, k, d]) for d in range(3)], -1),
            atol=1e-12,
        )
    np.testing.assert_allclose(np.linalg.norm(out[..., 3:], axis=-1), 1.0, atol=1e-12)


def test_episode_frame_starts_at_origin_facing_x():
    rot = Rotation.from_euler("z", 1.1)
    j = {k: rot.apply(v) + np.array([2.0, -1.0, 0.0]) for k, v in _rest(3).items()}
    ep = to_episode_frame(fr.keypoints_from_joint_positions(j))
    np.testing.assert_allclose(ep[0, 0, :3], 0.0, atol=1e-12)
    np.testing.assert_allclose(ep[0, :, 3:], np.tile([0, 0, 0, 1.0], (11, 1)), atol=1e-9)


def test_hpose_mini_data_is_small_real_and_anatomical():
    size = sum(p.stat().st_size for p in DATA_DIR.iterdir())
    assert size <= 2_000_000
    assert (DATA_DIR / "PROVENANCE.md").is_file()
    segments = load_segments()
    sentences = [t for s in segments for t in s["sentences"]]
    assert len(set(sentences)) >= 40
    assert all(2 <= len(s["sentences"]) <= 3 for s in segments)
    assert {s["split"] for s in segments} == {"train", "val", "test"}
    assert len({s["id"] for s in segments}) == len(segments)
    clips = load_hpose_mini()
    assert len(clips) == len(segments)
    idx = {b.name: i for i, b in enumerate(sk.BONES)}
    for c in clips:
        lengths = np.median(sk.bone_lengths(c.poses), axis=0)
        for side in "lr":
            # measured on these subjects: upper arm 0.27-0.32 m, forearm 0.22-0.28 m (issue: 0.2-0.4 m)
            assert 0.26 <= lengths[idx[f"{side}_shoulder->{side}_elbow"]] <= 0.32, c.clip_id
            assert 0.21 <= lengths[idx[f"{side}_elbow->{side}_wrist"]] <= 0.28, c.clip_id
        sw = np.median(np.linalg.norm(c.poses[:, 3, :3] - c.poses[:, 7, :3], axis=-1))
        assert 0.34 <= sw <= 0.40, c.clip_id
        np.testing.assert_allclose(np.linalg.norm(c.poses[..., 3:], axis=-1), 1.0, atol=1e-9)
        assert {"deepmimic", "dart-c3d"} >= {c.source}
    # DeepMimic's humanoid (URDF offsets / 4): upper arm 1.099152/4, forearm 1.035788/4
    punch = next(c for c in clips if c.source == "deepmimic")
    np.testing.assert_allclose(
        sk.bone_lengths(punch.poses)[:, idx["l_shoulder->l_elbow"]], 1.099152 / 4, atol=1e-5
    )
    np.testing.assert_allclose(
        sk.bone_lengths(punch.poses)[:, idx["l_elbow->l_wrist"]], 1.035788 / 4, atol=1e-5
    )


def test_template_annotator():
    s = template_sentences("wave")
    assert len(s) == 3 and all(t.startswith("You wave") or "wave" in t for t in s)
    clips = load_hpose_mini(splits=("test",))
    out = annotate(clips, {"type": "template"})
    assert all("you" in t.lower() for c in out for t in c.sentences)
    with pytest.raises(DatasetError, match="unknown annotator"):
        annotate(clips, {"type": "nope"})


def test_llm_annotator_against_a_loopback_server(tmp_path):
    """A real HTTP server on 127.0.0.1 speaking the OpenAI chat-completions format."""
    seen = []

    class Handler(BaseHTTPRequestHandler):
        def do_POST(self):
            body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
            seen.append((self.path, self.headers.get("Authorization"), body))
            prompt = body["messages"][0]["content"]
            answer = json.dumps(
                [f"You do the {len(seen)}th thing.", "You answer a friend.", "You wave at a bus."]
            )
            assert "Key frame 1" in prompt and "Key frame 2" in prompt
            out = json.dumps({"choices": [{"message": {"role": "assistant", "content": answer}}]}).encode()
            self.send_response(200)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(out)))
            self.end_headers()
            self.wfile.write(out)

        def log_message(self, *args):
            pass

    server = HTTPServer(("127.0.0.1", 0), Handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        cfg = {"type": "llm", "base_url": f"http://127.0.0.1:{server.server_port}/v1", "model": "test-model",
               "api_key": "sk-test", "cache_dir": str(tmp_path)}  # fmt: skip
        clips = load_hpose_mini(splits=("test",))[:2]
        out = annotate(clips, cfg)
        assert len(seen) == 2
        assert seen[0][0] == "/v1/chat/completions" and seen[0][1] == "Bearer sk-test"
        assert (
            seen[0][2]["model"] == "test-model"
            and clips[0].base_label in seen[0][2]["messages"][0]["content"]
        )
        assert out[0].sentences[0] == "You do the 1th thing." and len(out[1].sentences) == 3
        again = annotate(clips, cfg)  # cached per clip: no new request
        assert len(seen) == 2 and again[1].sentences == out[1].sentences
    finally:
        server.shutdown()
        server.server_close()
    with pytest.raises(DatasetError, match="request to"):  # nothing listens there any more
        LLMAnnotator(
            f"http://127.0.0.1:{server.server_port}/v1", "m", cache_dir=tmp_path / "x", timeout_s=5
        ).sentences(clips[0])
