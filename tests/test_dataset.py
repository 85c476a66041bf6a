"""`hube dataset build --recipe hpose-mini` end to end: the real LeRobot writer, reloaded with LeRobotDataset.

The dataset is built once per test session (through the CLI entry point, in-process) into a temp
folder; every check reads that one build.
"""

import itertools
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from lerobot_hube import skeleton as sk
from lerobot_hube.cli import main as hube_main
from lerobot_hube.datasets_cfg.clips import DatasetError
from lerobot_hube.datasets_cfg.export import build_dataset, read_build_info, read_provenance
from lerobot_hube.datasets_cfg.scaling import robot_body
from lerobot_hube.robots.spec import robot_names

REPO_ID = "local/hpose-mini"


@pytest.fixture(scope="session")
def built(tmp_path_factory):
    root = tmp_path_factory.mktemp("hpose") / "hpose-mini"
    rc = hube_main(["dataset", "build", "--recipe", "hpose-mini", "--root", str(root), "--no-progress"])
    assert rc == 0
    return root


@pytest.fixture(scope="session")
def loaded(built):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset(REPO_ID, root=built)
    table = ds.hf_dataset.with_format("numpy")
    cols = {
        k: np.asarray(table[k])
        for k in (
            "observation.state",
            "observation.goal",
            "action",
            "episode_index",
            "frame_index",
            "task_index",
        )
    }
    return ds, cols, read_provenance(built)


def test_features_and_shapes_exactly_as_designed(loaded):
    ds, cols, prov = loaded
    f = ds.meta.features
    names = sk.state_feature_names()
    assert f["observation.state"]["dtype"] == "float32" and tuple(f["observation.state"]["shape"]) == (77,)
    assert f["observation.state"]["names"] == names
    assert (
        f["action"]["dtype"] == "float32"
        and tuple(f["action"]["shape"]) == (77,)
        and f["action"]["names"] == names
    )
    assert f["observation.goal"]["dtype"] == "float32" and tuple(f["observation.goal"]["shape"]) == (21,)
    assert f["observation.goal"]["names"] == sk.goal_feature_names()
    assert set(f) == {
        "observation.state",
        "observation.goal",
        "action",
        "timestamp",
        "frame_index",
        "episode_index",
        "index",
        "task_index",
    }
    assert isinstance(ds.fps, int) and ds.fps == 30
    assert ds.meta.total_episodes == len(prov) and ds.meta.total_frames == len(cols["action"])
    item = ds[0]
    assert tuple(item["observation.state"].shape) == (77,) and isinstance(item["task"], str)


def test_tasks_bodies_and_provenance(loaded, built):
    ds, cols, prov = loaded
    tasks = set(ds.meta.tasks.index)
    assert len(tasks) >= 40
    assert all(
        t[0].isupper() and t.endswith(".") and len(t.split()) >= 8 for t in tasks
    )  # sentences, not labels
    bodies = {r["body"] for r in prov}
    loadable = [n for n in robot_names() if _loads(n)]
    assert bodies == {"human", *loadable}
    if len(loadable) >= 9:
        assert len(bodies) >= 10
    for r in prov:
        assert {"source", "clip_id", "base_label", "body", "licence", "split", "task"} <= set(r)
        assert r["licence"] and r["source"] in ("deepmimic", "dart-c3d")
    # one episode per (segment, body); a segment belongs to exactly one split
    assert len({(r["clip_id"], r["body"]) for r in prov}) == len(prov)
    split_of = {}
    for r in prov:
        assert split_of.setdefault(r["clip_id"], r["split"]) == r["split"]
    assert set(split_of.values()) == {"train", "val", "test"}
    # the task stored by LeRobot is the provenance's sentence
    task_by_index = {int(i): t for t, i in zip(ds.meta.tasks.index, ds.meta.tasks["task_index"], strict=True)}
    first = {int(e): int(t) for e, t in zip(cols["episode_index"], cols["task_index"], strict=True)}
    assert all(task_by_index[first[r["episode_index"]]] == r["task"] for r in prov)
    info = read_build_info(built)
    assert info["recipe"] == "hpose-mini" and info["fps"] == 30


def _loads(name):
    try:
        robot_body(name)
        return True
    except Exception:
        return False


def _episode(cols, e):
    sel = cols["episode_index"] == e
    return (cols["observation.state"][sel].reshape(-1, 11, 7).astype(np.float64),
            cols["action"][sel].reshape(-1, 11, 7).astype(np.float64),
            cols["observation.goal"][sel].reshape(-1, 3, 7).astype(np.float64))  # fmt: skip


def test_quaternions_unit_and_goal_is_next_end_effectors(loaded):
    _, cols, prov = loaded
    for key in ("observation.state", "action", "observation.goal"):
        q = cols[key].reshape(len(cols[key]), -1, 7)[..., 3:].astype(np.float64)
        assert np.max(np.abs(np.linalg.norm(q, axis=-1) - 1.0)) < 1e-6, key
        assert np.all(q[..., 3] >= 0.0)
    for e in range(0, len(prov), 7):
        state, action, goal = _episode(cols, e)
        np.testing.assert_array_equal(goal, action[:, list(sk.END_EFFECTOR_INDICES)])
        np.testing.assert_array_equal(action[:-1], state[1:])  # action = s_{t+1}
        np.testing.assert_allclose(state[0, 0, :3], 0.0, atol=1e-6)  # episode frame: pelvis at the origin


def test_human_bones_anatomical_and_robot_bones_exact(loaded):
    _, cols, prov = loaded
    idx = {b.name: i for i, b in enumerate(sk.BONES)}
    human = {r["clip_id"]: r["episode_index"] for r in prov if r["body"] == "human"}
    for e in human.values():
        lengths = sk.bone_lengths(_episode(cols, e)[0])
        for side in "lr":
            assert np.all(
                (lengths[:, idx[f"{side}_shoulder->{side}_elbow"]] > 0.2)
                & (lengths[:, idx[f"{side}_shoulder->{side}_elbow"]] < 0.4)
            )
    robots = {}
    for r in prov:
        if r["body"] == "human":
            continue
        if r["body"] not in robots:
            robots[r["body"]] = robot_body(r["body"]).lengths
        target = robots[r["body"]]
        state = _episode(cols, r["episode_index"])[0]
        ref = _episode(cols, human[r["clip_id"]])[0]
        lengths, v_robot, v_human = sk.bone_lengths(state), sk.bone_vectors(state), sk.bone_vectors(ref)
        for i, b in enumerate(sk.BONES):
            if b.type is sk.BoneType.FIXED:
                assert np.max(np.abs(lengths[:, i] - target[i])) < 1e-6, (r["body"], b.name)
            if b.type is not sk.BoneType.ZERO:
                u = v_robot[:, i] / np.linalg.norm(v_robot[:, i], axis=-1, keepdims=True)
                w = v_human[:, i] / np.linalg.norm(v_human[:, i], axis=-1, keepdims=True)
                assert np.max(np.linalg.norm(u - w, axis=-1)) < 1e-5, (r["body"], b.name)
            else:
                assert np.max(lengths[:, i]) < 1e-6
        np.testing.assert_allclose(state[..., 3:], ref[..., 3:], atol=1e-7)  # orientations carried unchanged


def test_show_writes_png_and_gif(built, tmp_path):
    png, gif = tmp_path / "ep.png", tmp_path / "ep.gif"
    for episode, out in (("1", png), ("0", gif)):
        args = ["dataset", "show", "--repo-id", REPO_ID, "--root", str(built), "--episode", episode, "--out", str(out)]
        assert hube_main(args) == 0
    import imageio.v2 as imageio

    img = imageio.imread(png)
    assert img.shape[0] > 200 and img.shape[1] > 600 and img.std() > 5
    assert len(imageio.mimread(gif)) > 5


def test_failed_build_keeps_the_existing_dataset(built, tmp_path):
    root = tmp_path / "copy"
    shutil.copytree(built, root)
    before = sorted(p.relative_to(root) for p in root.rglob("*"))
    with pytest.raises(Exception, match="unknown robot"):
        build_dataset("hpose-mini", root=root, bodies="human,no_such_robot", progress=False)
    assert sorted(p.relative_to(root) for p in root.rglob("*")) == before
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".copy")]  # temp folder cleaned up
    with pytest.raises(DatasetError, match="unknown recipe"):
        build_dataset("no-such-recipe", root=root, progress=False)


def test_cli_errors_are_one_line(capsys):
    assert (
        hube_main(["dataset", "build", "--recipe", "humanml3d", "--root", "/nonexistent/x", "--no-progress"])
        == 2
    )
    err = capsys.readouterr().err
    assert "hube: error:" in err and "--source" in err


def test_push_to_hub_uploads_a_folder_that_reloads(built, tmp_path, monkeypatch):
    """HfApi replaced where LeRobot imports it (lerobot.datasets.lerobot_dataset) and the card's upload
    (huggingface_hub.repocard.upload_file / RepoCard.validate): the only replaced parts; the
    upload is copied into a local "hub" folder that is then reloaded with LeRobotDataset."""
    import huggingface_hub.repocard as repocard
    import lerobot.datasets.lerobot_dataset as lds
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    hub = tmp_path / "hub"
    calls = []

    class FakeHfApi:
        def __init__(self, *a, **k):
            pass

        def create_repo(self, repo_id, **kw):
            calls.append(("create_repo", repo_id, kw.get("repo_type")))

        def upload_folder(self, repo_id, folder_path, ignore_patterns=None, **kw):
            calls.append(("upload_folder", repo_id))
            shutil.copytree(
                folder_path,
                hub / repo_id,
                ignore=shutil.ignore_patterns(*[p.rstrip("/") for p in ignore_patterns or []]),
            )

        def delete_tag(self, *a, **k):
            pass

        def create_tag(self, repo_id, tag, **kw):
            calls.append(("create_tag", repo_id, tag))

    def fake_upload_file(path_or_fileobj, path_in_repo, repo_id, **kw):
        (hub / repo_id / path_in_repo).write_bytes(
            path_or_fileobj if isinstance(path_or_fileobj, bytes) else Path(path_or_fileobj).read_bytes()
        )
        return "ok"

    monkeypatch.setattr(lds, "HfApi", FakeHfApi)
    monkeypatch.setattr(repocard, "upload_file", fake_upload_file)
    monkeypatch.setattr(repocard.RepoCard, "validate", lambda self, repo_type=None: None)
    # No --root: the build goes to LeRobot's own $HF_LEROBOT_HOME/<repo_id> (pointed at tmp here).
    import lerobot.datasets.dataset_metadata as dm
    import lerobot.utils.constants as constants

    monkeypatch.setattr(constants, "HF_LEROBOT_HOME", tmp_path / "home")
    monkeypatch.setattr(dm, "HF_LEROBOT_HOME", tmp_path / "home")
    rc = hube_main(["dataset", "build", "--recipe", "hpose-mini", "--bodies", "human",
                    "--push-to-hub", "--repo-id", "someone/hpose-mini", "--no-progress"])  # fmt: skip
    assert rc == 0
    assert (
        LeRobotDataset("someone/hpose-mini").root == tmp_path / "home" / "someone/hpose-mini"
    )  # found with no root
    assert ("upload_folder", "someone/hpose-mini") in calls
    card = (hub / "someone/hpose-mini" / "README.md").read_text()
    assert "license: other" in card and "MIT" in card and "BSD-2-Clause" in card and "zlib" in card
    ds = LeRobotDataset("someone/hpose-mini", root=hub / "someone/hpose-mini")
    assert ds.meta.total_episodes == 26 and len(read_provenance(hub / "someone/hpose-mini")) == 26
    assert json.loads((hub / "someone/hpose-mini/meta/info.json").read_text())["fps"] == 30


def test_split_shards_contiguous_balanced_and_non_empty():
    from lerobot_hube.datasets_cfg.export import split_shards

    assert split_shards([5, 5, 5, 5], 2) == [(0, 2), (2, 4)]
    assert split_shards([100, 1, 1, 1], 3) == [(0, 1), (1, 2), (2, 4)]  # every shard gets an episode
    assert split_shards([1, 1, 1, 100], 2) == [(0, 3), (3, 4)]
    assert split_shards([3], 4) == [(0, 1)]
    runs = split_shards(list(range(1, 40)), 5)
    assert runs[0][0] == 0 and runs[-1][1] == 39 and all(a[1] == b[0] for a, b in itertools.pairwise(runs))


def test_two_worker_build_equals_one_worker_build(tmp_path):
    """`--workers 2`: shards written in two processes and merged by LeRobot's aggregate_datasets give the
    same dataset as the one-process build: frames, indices, tasks, episode metadata and provenance."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_hube.datasets_cfg.export import RECIPE_DIR

    # A small recipe: the packaged hpose-mini restricted to its val and test segments, two bodies.
    text = (RECIPE_DIR / "hpose-mini.toml").read_text()
    assert 'splits = ["train", "val", "test"]' in text
    recipe = tmp_path / "recipes" / "hpose-mini-small.toml"
    recipe.parent.mkdir()
    recipe.write_text(text.replace('splits = ["train", "val", "test"]', 'splits = ["val", "test"]'))
    out = tmp_path / "out"
    one = build_dataset(recipe, root=out / "one", bodies="human,g1", progress=False)
    rc = hube_main(["dataset", "build", "--recipe", str(recipe), "--root", str(out / "two"),
                    "--bodies", "human,g1", "--workers", "2", "--no-progress"])  # fmt: skip
    assert rc == 0 and one.workers == 1 and one.episodes >= 8
    assert sorted(p.name for p in out.iterdir()) == ["one", "two"]  # no shard or temp folder left
    d1, d2 = (LeRobotDataset(REPO_ID, root=out / n) for n in ("one", "two"))
    t1, t2 = d1.hf_dataset.with_format("numpy"), d2.hf_dataset.with_format("numpy")
    assert t1.column_names == t2.column_names
    for k in t1.column_names:
        np.testing.assert_array_equal(np.asarray(t1[k]), np.asarray(t2[k]), err_msg=k)
    assert d1.meta.tasks.equals(d2.meta.tasks)
    assert d1.meta.total_episodes == d2.meta.total_episodes == one.episodes
    e1, e2 = d1.meta.episodes, d2.meta.episodes
    for c in ("episode_index", "tasks", "length", "dataset_from_index", "dataset_to_index"):
        assert list(e1[c]) == list(e2[c]), c
    for key in ("observation.state", "action"):
        for stat in ("mean", "std", "min", "max"):
            np.testing.assert_allclose(d2.meta.stats[key][stat], d1.meta.stats[key][stat], atol=1e-9)
    assert read_provenance(out / "one") == read_provenance(out / "two")
    assert read_build_info(out / "one") == read_build_info(out / "two")
    assert (
        d2.meta.robot_type == "hpose" and d2[len(d2) - 1]["task"] == read_provenance(out / "two")[-1]["task"]
    )
    with pytest.raises(DatasetError, match="workers must be a positive integer"):
        build_dataset("hpose-mini", root=tmp_path / "bad", bodies="human", workers=0, progress=False)
    with pytest.raises(SystemExit):  # argparse: "--workers: expected a positive integer"
        hube_main(["dataset", "build", "--workers", "0"])
