"""Demonstration collection and the dataset loader, on 1 s procedural scenarios with Pure Pursuit."""
from __future__ import annotations

import json
import re

import numpy as np
import pytest
from conftest import demo_scenarios

from f1tenth_h2h.envs.core import start_poses
from f1tenth_h2h.evaluation.head_to_head import evaluate
from f1tenth_h2h.scenarios import Scenario
from f1tenth_h2h.sim.simulator import SimConfig
from f1tenth_h2h.track.lookup import load_track
from f1tenth_h2h.training import DatasetError, DemonstrationDataset, collect_demonstrations
from f1tenth_h2h.training import demonstrations as demos
from f1tenth_h2h.training.dataset import STEP_KEYS, atomic_write, read_shard

TRACK = "procedural:3"
STEPS = 40  # 1 s at 40 Hz


def _scenarios() -> list[Scenario]:
    """Three clean runs and one where the ego rams a crawling opponent on its line."""
    return demo_scenarios(3, 20.0)


def _collect(path, **kw):
    kw = {"expert": "pure_pursuit", "workers": 1, "chunk_size": 2, "progress": False, **kw}
    return collect_demonstrations(_scenarios(), path, **kw)


def _arrays(path) -> dict:
    return {f.name: read_shard(f) for f in sorted(path.glob("shard_*.npz"))}


@pytest.fixture(scope="module")
def dataset_dir(tmp_path_factory):
    """Overrides the conftest's dataset: four episodes in shards of two, which these tests count."""
    return _collect(tmp_path_factory.mktemp("demos") / "ds")


def test_recorded_steps_match_the_scenarios(dataset_dir):
    ds = DemonstrationDataset(dataset_dir)
    track = load_track(TRACK)
    assert len(ds) == 4 and ds.complete
    s = ds.summary()
    assert (s["collision"], s["overtake"] + s["follow"]) == (1, 3)
    for i, (sc, rec) in enumerate(zip(_scenarios(), ds.outcomes())):
        ep = ds.episode(i)
        t = len(ep["time"])
        assert rec["scenario_id"] == sc.scenario_id and rec["steps"] == t
        assert t == STEPS if rec["outcome"] != "collision" else 0 < t < STEPS
        assert ep["scan"].shape == (t, 180) and 0 < ep["scan"].min() and ep["scan"].max() <= 10.0
        np.testing.assert_allclose(ep["time"], np.arange(t) * 0.025, atol=1e-6)
        np.testing.assert_allclose(ep["pose"][0], start_poses(track, sc), atol=1e-4)  # step 0 = the start
        assert ep["speed"][0] == 0.0 and np.array_equal(ep["speed"], ep["car_speed"][:, 0])
        assert np.all(ep["action"][:, 1] > 0) and np.all(np.abs(ep["action"][:, 0]) <= 0.4189 + 1e-6)
    assert ds.outcomes()[3]["collision_kind"] == "car"


def test_recording_does_not_change_the_episodes(dataset_dir):
    """The per-step hook only reads: outcomes equal a plain evaluation of the same chunks."""
    ref = evaluate("pure_pursuit", _scenarios(), batch_size=2, progress=False, sim_config=SimConfig(beam_stride=8))
    got = DemonstrationDataset(dataset_dir).outcomes()
    for r, g in zip(ref.records, got):
        assert {k: g[k] for k in r} == r


def test_two_workers_give_identical_data(dataset_dir, tmp_path):
    other = _collect(tmp_path / "w2", workers=2)
    a, b = _arrays(dataset_dir), _arrays(other)
    assert a.keys() == b.keys() == {"shard_00000.npz", "shard_00001.npz"}
    for name in a:
        for key in (*STEP_KEYS, "offsets"):
            assert np.array_equal(a[name][key], b[name][key]), (name, key)
    assert DemonstrationDataset(dataset_dir).outcomes() == DemonstrationDataset(other).outcomes()


def test_resume_after_interruption_redoes_only_missing_shards(dataset_dir, tmp_path, monkeypatch):
    calls = []
    real = demos.collect_shard

    def interrupted(out, shard, *args):
        calls.append(shard)
        if shard == 1 and len(calls) == 2:
            raise KeyboardInterrupt  # the user hits Ctrl-C during the second shard
        return real(out, shard, *args)

    monkeypatch.setattr(demos, "collect_shard", interrupted)
    path = tmp_path / "ds"
    with pytest.raises(KeyboardInterrupt):
        _collect(path)
    index = json.loads((path / "index.json").read_text())
    assert not index["complete"] and [s["shard"] for s in index["shards"]] == ["shard_00000.npz"]
    assert sorted(p.name for p in path.iterdir()) == ["README.md", "index.json", "shard_00000.npz"]
    with pytest.warns(UserWarning, match="incomplete"):
        assert len(DemonstrationDataset(path)) == 2
    _collect(path)
    assert calls == [0, 1, 1]
    for name, arrays in _arrays(dataset_dir).items():
        again = read_shard(path / name)
        assert all(np.array_equal(arrays[k], again[k]) for k in STEP_KEYS)
    # a lost index entry: the shard on disk is complete (written atomically), so it is adopted, not redone
    index = json.loads((path / "index.json").read_text())
    index["shards"], index["episodes"] = index["shards"][:1], index["episodes"][:2]
    (path / "index.json").write_text(json.dumps(index))
    (path / "shard_00000.npz").unlink()
    _collect(path)
    assert calls == [0, 1, 1, 0]
    assert DemonstrationDataset(path).outcomes() == DemonstrationDataset(dataset_dir).outcomes()


def test_other_config_in_same_folder_is_refused(dataset_dir):
    with pytest.raises(DatasetError, match=re.escape("beam_stride: 8 on disk vs 4 now")):
        _collect(dataset_dir, beam_stride=4)
    with pytest.raises(DatasetError, match="scenario list"):
        collect_demonstrations(_scenarios()[:3], dataset_dir, expert="pure_pursuit", workers=1, chunk_size=2,
                               progress=False)


def test_collided_tail_keeps_collided_episodes_without_their_last_seconds(dataset_dir):
    ds = DemonstrationDataset(dataset_dir)
    t = ds.outcomes()[3]["steps"]  # the collided episode
    assert ds.kept(collided_tail=0.1) == [0, 1, 2, 3]
    assert ds.kept(collided_tail=t * 0.025) == [0, 1, 2]  # no step would be left
    _, _, mask = ds.as_padded_arrays(collided_tail=0.1)
    assert mask.sum(axis=1).tolist() == [STEPS] * 3 + [t - 4]  # 0.1 s = 4 control steps
    assert DemonstrationDataset(dataset_dir).as_padded_arrays(drop_collisions=False, collided_tail=0.1)[2].sum() \
        == 3 * STEPS + t  # keeping every episode whole wins


def test_near_opponent_weights_mark_the_steps_close_to_the_other_car(dataset_dir):
    ds = DemonstrationDataset(dataset_dir)
    w = ds.near_opponent_weights(2.5, 4.0, drop_collisions=False)
    _, _, mask = ds.as_padded_arrays(drop_collisions=False)
    assert w.shape == mask.shape and set(np.unique(w)) == {1.0, 4.0}
    for row in range(len(ds)):
        pose = ds.episode(row)["pose"]
        near = np.hypot(*(pose[:, 0, :2] - pose[:, 1, :2]).T) < 2.5
        np.testing.assert_array_equal(w[row, :len(near)] == 4.0, near)
    assert w[3, 0] == 4.0 and w[0, 0] == 1.0  # the ram starts 1.5 m behind, the others 4 m


def test_near_opponent_sides_say_where_the_other_car_is(dataset_dir):
    """+1 with the other car on the ego's left (its frame), −1 on the right, 0 when far or dead ahead."""
    ds = DemonstrationDataset(dataset_dir)
    side = ds.near_opponent_sides(2.5, drop_collisions=False)
    weights = ds.near_opponent_weights(2.5, 4.0, drop_collisions=False)
    assert side.shape == weights.shape and set(np.unique(side)) <= {-1.0, 0.0, 1.0}
    assert side.any() and not side[weights == 1.0].any()  # only near steps have a side
    for row in range(len(ds)):
        pose = ds.episode(row)["pose"]
        rel = pose[:, 1, :2] - pose[:, 0, :2]
        lateral = -np.sin(pose[:, 0, 2]) * rel[:, 0] + np.cos(pose[:, 0, 2]) * rel[:, 1]
        marked = side[row, :len(pose)] != 0
        np.testing.assert_array_equal(np.sign(lateral[marked]), side[row, :len(pose)][marked])
        assert (np.abs(lateral[marked]) > 0.1).all()
    assert ds.near_opponent_sides(0.01, drop_collisions=False).sum() == 0


def test_sequences_and_padded_arrays_drop_collisions(dataset_dir):
    ds = DemonstrationDataset(dataset_dir)
    assert ds.kept() == [0, 1, 2] and ds.kept(drop_collisions=False) == [0, 1, 2, 3]
    assert [len(e["time"]) for e in ds.sequences()] == [STEPS] * 3
    lengths = [len(e["time"]) for e in ds.sequences(drop_collisions=False)]
    x, y, mask = ds.as_padded_arrays(drop_collisions=False)
    assert x.shape == (4, STEPS, 181) and y.shape == (4, STEPS, 2) and x.dtype == np.float32
    assert mask.sum(axis=1).tolist() == lengths
    ep = ds.episode(3)
    t = lengths[3]
    np.testing.assert_array_equal(x[3, :t, :180], ep["scan"])
    np.testing.assert_array_equal(x[3, :t, 180], ep["speed"])
    np.testing.assert_array_equal(y[3, :t], ep["action"])
    assert not x[3, t:].any() and not y[3, t:].any()
    assert ds.as_padded_arrays()[0].shape == (3, STEPS, 181)
    with pytest.raises(IndexError, match="episode 4 out of range"):
        ds.episode(4)


def test_index_and_readme_describe_the_dataset(dataset_dir):
    index = json.loads((dataset_dir / "index.json").read_text())
    assert index["format"] == "f1tenth_h2h.demonstrations" and index["version"] == 1
    assert index["config"]["expert"] == "pure_pursuit" and index["config"]["n_beams"] == 180
    assert index["config"]["sim_config"]["beam_stride"] == 8 and index["config"]["scan_dtype"] == "float16"
    assert [s["scenario_ids"] for s in index["shards"]] == [["t/0", "t/1"], ["t/2", "t/3"]]
    assert [s["sim_seed"] for s in index["shards"]] == [0, 2]
    ep = index["episodes"][3]
    assert (ep["outcome"], ep["alpha_opp"], ep["duration"], ep["shard"]) == ("collision", 0.02, 1.0, "shard_00001.npz")
    readme = (dataset_dir / "README.md").read_text()
    assert "expert: `pure_pursuit`" in readme and "collision 1" in readme and "float16" in readme
    assert DemonstrationDataset(dataset_dir).size_bytes == sum(p.stat().st_size for p in dataset_dir.iterdir())


def test_atomic_write_leaves_no_partial_file(tmp_path):
    target = tmp_path / "x.bin"

    def failing(f):
        f.write(b"half")
        raise RuntimeError("disk on fire")

    with pytest.raises(RuntimeError, match="disk on fire"):
        atomic_write(target, failing)
    assert list(tmp_path.iterdir()) == []
    atomic_write(target, lambda f: f.write(b"old"))
    with pytest.raises(RuntimeError):
        atomic_write(target, failing)
    assert target.read_bytes() == b"old" and list(tmp_path.iterdir()) == [target]


def test_not_a_dataset_is_a_clear_error(tmp_path):
    with pytest.raises(DatasetError, match="no index.json"):
        DemonstrationDataset(tmp_path)
    (tmp_path / "index.json").write_text(json.dumps({"format": "something else"}))
    with pytest.raises(DatasetError, match="format is 'something else'"):
        DemonstrationDataset(tmp_path)


def test_recipe_collects_a_scenario_set_file(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    from f1tenth_h2h.scenarios import save_scenario_set

    lengths = {TRACK: float(load_track(TRACK).length)}
    set_file = save_scenario_set(_scenarios()[:2], tmp_path / "tiny_v1.json", track_lengths=lengths)
    recipe = Path(__file__).resolve().parents[1] / "recipes" / "collect_demos.py"
    out = tmp_path / "demos"
    res = subprocess.run([sys.executable, str(recipe), "--set", str(set_file), "--out", str(out), "--workers", "1",
                          "--expert", "pure_pursuit"], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    ds = DemonstrationDataset(out)
    assert len(ds) == 2 and ds.config["scenario_set"] == "tiny_v1" and "'episodes': 2" in res.stdout


def test_noise_repeats_drive_off_the_clean_path_with_clean_labels(tmp_path):
    """DART: the repeats are pushed off the expert's path, yet each label is the expert's own action."""
    noise = demos.ActionNoise(steer_std=0.15, speed_std=0.5, tau=0.2)
    path = _collect(tmp_path / "dart", noise=noise, noise_repeats=1)
    ds = DemonstrationDataset(path)
    ids = [e["scenario_id"] for e in ds.outcomes()]
    assert len(ds) == 8 and ids[4:] == [f"t/{i}:dart1" for i in range(4)]
    assert [demos.is_noisy(i) for i in ids] == [False] * 4 + [True] * 4
    assert ds.config["noise_repeats"] == 1 and ds.config["noise"]["steer_std"] == 0.15
    clean, noisy = ds.episode(0), ds.episode(4)
    n = min(len(clean["time"]), len(noisy["time"]))
    assert np.abs(noisy["pose"][:n, :2] - clean["pose"][:n, :2]).max() > 0.05  # the car went elsewhere
    # labels: what Pure Pursuit itself commands from the states the noisy car visited
    from f1tenth_h2h.agents import make_agent
    from f1tenth_h2h.sim.simulator import SimConfig as _Cfg

    cfg = _Cfg()
    pp = make_agent("pure_pursuit", track=load_track(TRACK), lidar=cfg.lidar, line="center")
    for t in (5, 20, n - 1):
        obs = {"pose": noisy["pose"][t], "speed": noisy["car_speed"][t, :1], "scan": noisy["scan"][t]}
        np.testing.assert_allclose(noisy["action"][t], pp.act(obs), atol=1e-4)


def test_action_noise_is_refused_when_malformed(tmp_path):
    with pytest.raises(ValueError, match="steer_std"):
        demos.ActionNoise(steer_std=-1.0)
    with pytest.raises(ValueError, match="tau"):
        demos.ActionNoise(tau=0.0)
    with pytest.raises(ValueError, match="needs noise"):
        _collect(tmp_path / "x", noise_repeats=2)


def test_learner_driving_records_only_the_repeats_with_expert_labels(tmp_path):
    """DAgger: an (untrained) learner drives, Pure Pursuit labels every step and takes over on disagreement."""
    torch = pytest.importorskip("torch")
    from f1tenth_h2h.policies.checkpoint import save_policy
    from f1tenth_h2h.policies.network import End2RaceNet, NetworkConfig
    from f1tenth_h2h.training.dataset import CombinedDataset

    torch.manual_seed(0)
    learner = save_policy(tmp_path / "learner.ckpt", End2RaceNet(NetworkConfig(hidden=16)))
    # gaps no action reaches: the learner always drives
    driving = demos.LearnerDriving(str(learner), steer_gap=10.0, speed_gap=100.0, hold=4)
    path = _collect(tmp_path / "dagger", noise=driving, noise_repeats=1, clean=False)
    ds = DemonstrationDataset(path)
    assert [e["scenario_id"] for e in ds.outcomes()] == [f"t/{i}:dart1" for i in range(4)]
    assert ds.config["noise"]["kind"] == "LearnerDriving" and len(ds.config["noise"]["policy_sha256"]) == 64
    plain = DemonstrationDataset(_collect(tmp_path / "plain"))
    a, b = plain.episode(0), ds.episode(0)
    n = min(len(a["time"]), len(b["time"]))
    assert np.abs(a["pose"][:n] - b["pose"][:n]).max() > 0.01  # the learner drove
    # tiny gaps: the untrained learner always disagrees, so the expert always holds control
    held = DemonstrationDataset(_collect(tmp_path / "held", noise=demos.LearnerDriving(
        str(learner), steer_gap=1e-6, speed_gap=1e-6), noise_repeats=1, clean=False)).episode(0)
    np.testing.assert_allclose(held["pose"], a["pose"], atol=1e-6)
    from f1tenth_h2h.agents import make_agent

    pp = make_agent("pure_pursuit", track=load_track(TRACK), lidar=SimConfig().lidar, line="center")
    for t in (3, n // 2, n - 1):
        obs = {"pose": b["pose"][t], "speed": b["car_speed"][t, :1], "scan": b["scan"][t]}
        np.testing.assert_allclose(b["action"][t], pp.act(obs), atol=1e-4)
    both = CombinedDataset([plain, ds])
    assert len(both) == 8 and both.kept() == plain.kept() + [4 + i for i in ds.kept()]
    x, y, m = both.as_padded_arrays()
    assert x.shape[0] == len(both.kept()) == y.shape[0] == m.shape[0] and m.sum() == sum(
        int(e["steps"]) for i, e in enumerate(both.outcomes()) if i in both.kept())
    with pytest.raises(ValueError, match="not a file"):
        demos.LearnerDriving(str(tmp_path / "missing.ckpt"))
    with pytest.raises(ValueError, match="clean=False"):
        _collect(tmp_path / "none", clean=False)


def test_learner_driving_blend_ramps_each_hand_over(tmp_path):
    """blend=k: the driven action moves 1/k of the way to the expert's per step while it holds, and back after."""
    torch = pytest.importorskip("torch")
    from f1tenth_h2h.agents.learned import LearnedAgent
    from f1tenth_h2h.policies.checkpoint import save_policy
    from f1tenth_h2h.policies.network import End2RaceNet, NetworkConfig

    torch.manual_seed(0)
    path = str(save_policy(tmp_path / "learner.ckpt", End2RaceNet(NetworkConfig(hidden=16))))
    obs = {"scan": np.full((2, SimConfig().lidar.n_beams), 4.0, np.float32), "speed": np.array([[3.0], [3.0]])}
    shadow = LearnedAgent(path)  # the same learner, stepped alongside, gives the learner's action each step
    perturb = demos.LearnerDriving(path, steer_gap=0.05, speed_gap=0.5, hold=3, blend=2).perturber(
        np.array([True, False]), 0.025, seed=0)
    shares = []
    for t in range(7):
        mine = shadow.act_batch(obs)
        # the expert disagrees at t = 0 only, and stays a little off the learner after
        expert = mine + (np.array([0.3, 3.0]) if t == 0 else np.array([0.01, 0.1]))
        driven = expert.copy()
        perturb(driven, obs)
        np.testing.assert_array_equal(driven[1], expert[1])  # worlds the learner does not drive are untouched
        w = (driven[0] - mine[0]) / (expert[0] - mine[0])
        assert np.allclose(w, w[0], atol=1e-6)
        shares.append(round(float(w[0]), 6))
    # held at t = 0, 1, 2 (hold 3): the share ramps up by 1/2 a step, then down by 1/2 a step
    assert shares[:5] == [0.5, 1.0, 1.0, 0.5, 0.0]
    with pytest.raises(ValueError, match="blend"):
        demos.LearnerDriving(path, blend=-1)


def test_push_steers_toward_a_near_car_beside_or_ahead_only():
    """``ActionNoise.push``: a bias toward the other car while it is near and not behind; none otherwise."""
    noise = demos.ActionNoise(steer_std=0.0, speed_std=0.0, push=0.03, push_distance=1.2)
    ego = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [5.0, 5.0, np.pi / 2]])
    opp = np.array([[0.5, 0.4, 0.0],    # ahead, on the left: push left (+)
                    [0.0, -0.5, 0.0],   # beside, on the right: push right (-)
                    [-1.0, 0.3, 0.0],   # more than a car length behind: none
                    [3.0, 0.0, 0.0],    # far ahead: none
                    [5.4, 5.5, 0.0]])   # heading +y: the car is ahead and to the ego's right
    perturb = noise.perturber(np.array([True, True, True, True, True]), 0.025, seed=0)
    actions = np.tile([0.0, 5.0], (5, 1))
    perturb(actions, {"pose": ego, "opponent_pose": opp})
    np.testing.assert_allclose(actions[:, 0], [0.03, -0.03, 0.0, 0.0, -0.03])
    off = noise.perturber(np.array([False] * 5), 0.025, seed=0)  # clean worlds are never pushed
    actions = np.tile([0.0, 5.0], (5, 1))
    off(actions, {"pose": ego, "opponent_pose": opp})
    assert not actions[:, 0].any()
    with pytest.raises(ValueError, match="opponent_pose"):
        perturb(np.zeros((5, 2)), {"pose": ego})
    with pytest.raises(ValueError, match="push"):
        demos.ActionNoise(push=-0.1)
    # the recorded settings of plain DART are what they were, so its collections keep their fingerprint
    assert demos.ActionNoise().to_dict() == {"steer_std": 0.03, "speed_std": 0.3, "tau": 0.3}
    assert noise.to_dict()["push"] == 0.03


def test_pushed_repeats_are_recorded_with_their_settings(tmp_path):
    """A collection with ``push`` runs end to end (the hook sees the other car) and says so in its config."""
    plain = DemonstrationDataset(_collect(tmp_path / "plain", noise=demos.ActionNoise(), noise_repeats=1))
    pushed = DemonstrationDataset(_collect(tmp_path / "push", noise=demos.ActionNoise(push=0.2, push_distance=50.0),
                                           noise_repeats=1))
    assert "push" not in plain.config["noise"] and pushed.config["noise"]["push"] == 0.2
    a, b = plain.episode(4), pushed.episode(4)  # the same noise draws, plus the push
    n = min(len(a["time"]), len(b["time"]))
    assert np.abs(a["pose"][:n, :2] - b["pose"][:n, :2]).max() > 0.01
