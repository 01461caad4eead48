"""Agents: action checks, SafeAgent faults, Pure Pursuit, Follow-the-Gap, registry, learned files."""
from __future__ import annotations

import math
import re
import subprocess
import sys
from typing import Optional

import numpy as np
import pytest

from f1tenth_h2h.agents import (
    SafeAgent,
    act_batch,
    beam_angles,
    clip_action,
    make_agent,
    obs_to_vector,
    register_agent,
    validate_action,
)
from f1tenth_h2h.agents.checks import check_agent, corridor_segments, synthetic_observation, synthetic_scan
from f1tenth_h2h.agents.follow_the_gap import FollowTheGap
from f1tenth_h2h.agents.learned import LearnedAgent
from f1tenth_h2h.agents.pure_pursuit import PurePursuit, pure_pursuit_steer
from f1tenth_h2h.errors import AgentError
from f1tenth_h2h.track.geometry import ClosedCurve
from f1tenth_h2h.track.reference import ReferenceLine

W = 1.1  # half width of the synthetic corridors, m


def _obs(n_beams: int = 1440, pose=(0.0, 0.0, 0.0), speed: float = 2.0, segments=None) -> dict:
    seg = corridor_segments() if segments is None else segments
    return synthetic_observation(seg, np.asarray(pose, dtype=float), speed, n_beams)


def _batch(observations: list[dict]) -> dict:
    return {key: np.stack([o[key] for o in observations]) for key in observations[0]}


# --- actions ------------------------------------------------------------------------------
def test_validate_action_accepts_pairs_and_float32_limits():
    assert validate_action((0.1, 3.0)).tolist() == [0.1, 3.0]
    out = validate_action(np.clip(np.array([1.0, 30.0], np.float32), [-0.4189, -5], [0.4189, 17.9]))
    assert out[0] <= 0.4189 and out[1] <= 17.9  # float32 rounding past the limit is clipped, not a fault


@pytest.mark.parametrize(
    "action, message",
    [
        ("fast", "opponent agent X returned 'fast', which is not a numeric (steer, speed) pair"),
        ((0.1, 2.0, 3.0), "opponent agent X returned an action of shape (3,); expected (2,) = (steer, speed)"),
        ((np.array([0.1]), np.array([2.0])), "shape (2, 1)"),
        ((float("nan"), 2.0), "opponent agent X returned steer=nan (not finite)"),
        ((0.0, float("inf")), "returned speed=inf (not finite)"),
        ((0.0, 25.0), "returned speed=25, outside the allowed range [-5.0, 17.9]"),
        ((-0.5, 1.0), "returned steer=-0.5, outside the allowed range [-0.4189, 0.4189]"),
    ],
)
def test_validate_action_names_the_problem(action, message):
    with pytest.raises(AgentError, match=re.escape(message)):
        validate_action(action, source="opponent agent X")


def test_clip_action():
    assert clip_action([1.0, float("nan")]).tolist() == [0.4189, 0.0]
    assert clip_action([[-1.0, -9.0], [0.1, 99.0]]).tolist() == [[-0.4189, -5.0], [0.1, 17.9]]


class _Scripted:
    """Returns (or raises) whatever the test scripted for each step."""

    def __init__(self, outputs, batched=False):
        self.outputs, self.batched, self.i = list(outputs), batched, 0

    def reset(self, seed=None):
        if seed == -1:
            raise RuntimeError("bad seed")
        self.i = 0

    def act(self, obs):
        out = self.outputs[self.i % len(self.outputs)]
        self.i += 1
        if isinstance(out, Exception):
            raise out
        return out

    def act_batch(self, obs):
        return self.act(obs)


@pytest.mark.parametrize(
    "output, fault",
    [
        (ZeroDivisionError("boom"), "opponent agent _Scripted raised ZeroDivisionError: boom"),
        ((float("nan"), 1.0), "steer=nan (not finite)"),
        ((1.0,), "shape (1,)"),
        ((0.0, 40.0), "speed=40, outside the allowed range [-5.0, 17.9]"),
    ],
)
def test_safe_agent_turns_failures_into_faults(output, fault):
    safe = SafeAgent(_Scripted([output]))
    action, got = safe.act(_obs(180))
    assert action.tolist() == [0.0, 0.0]
    assert fault in got and got.startswith("opponent agent _Scripted")


def test_safe_agent_passes_good_actions_and_reset_faults():
    safe = SafeAgent(_Scripted([(0.2, 3.0)]), role="ego")
    assert safe.reset(seed=1) is None
    action, fault = safe.act(_obs(180))
    assert action.tolist() == [0.2, 3.0] and fault is None
    assert safe.reset(seed=-1) == "ego agent _Scripted raised RuntimeError in reset: bad seed"


def test_safe_agent_batch_faults_per_world():
    obs = _batch([_obs(180)] * 3)
    looped = SafeAgent(_Scripted([(0.1, 1.0), ValueError("x"), (0.0, float("nan"))]))
    actions, faults = looped.act_batch(obs)
    assert actions.tolist() == [[0.1, 1.0], [0.0, 0.0], [0.0, 0.0]]
    assert faults[0] is None and "ValueError: x" in faults[1] and "speed=nan" in faults[2]
    batched = SafeAgent(_Scripted([np.array([[0.1, 1.0], [0.0, 99.0], [0.2, 2.0]])], batched=True))
    actions, faults = batched.act_batch(obs)
    assert actions.tolist() == [[0.1, 1.0], [0.0, 0.0], [0.2, 2.0]]
    assert [f is None for f in faults] == [True, False, True]
    wrong = SafeAgent(_Scripted([np.zeros((2, 2))], batched=True))
    assert all("shape (2, 2); expected (3, 2)" in f for f in wrong.act_batch(obs)[1])


def test_act_batch_helper_loops_over_unbatched_agents():
    agent = _Scripted([(0.1, 1.0), (0.2, 2.0)])
    assert act_batch(agent, _batch([_obs(180)] * 2)).tolist() == [[0.1, 1.0], [0.2, 2.0]]


# --- observations -------------------------------------------------------------------------
def test_beam_angles_layouts():
    a = beam_angles(1440)
    assert a[0] == -math.pi and a[720] == 0.0 and a[360] == pytest.approx(-math.pi / 2)
    g = beam_angles(1080, fov=math.radians(270), layout="gym")
    assert g[0] == pytest.approx(-math.radians(135)) and g[-1] == pytest.approx(math.radians(135))
    with pytest.raises(AgentError, match="unknown LiDAR layout 'fan'"):
        beam_angles(10, layout="fan")


def test_obs_to_vector_takes_every_8th_beam_then_speed():
    obs = {"scan": np.arange(1440, dtype=np.float32), "speed": np.array([3.5], np.float32)}
    vec = obs_to_vector(obs)
    assert vec.shape == (181,) and vec.dtype == np.float32
    assert vec[:3].tolist() == [0, 8, 16] and vec[-1] == 3.5
    view = {"scan": obs["scan"][::8], "speed": obs["speed"]}
    assert np.array_equal(obs_to_vector(view), vec)  # the simulator's 180-beam view gives the same
    batched = obs_to_vector({"scan": np.stack([obs["scan"]] * 4), "speed": np.ones((4, 1))})
    assert batched.shape == (4, 181)
    with pytest.raises(AgentError, match="cannot reduce a 1000-beam scan to 180 beams"):
        obs_to_vector({"scan": np.zeros(1000), "speed": np.zeros(1)})
    with pytest.raises(AgentError, match="observation lacks key 'speed'"):
        obs_to_vector({"scan": np.zeros(180)})


def test_synthetic_scan_is_exact_in_a_corridor():
    scan = synthetic_scan(corridor_segments(), np.zeros(3), 1440)
    assert scan[360] == pytest.approx(W) and scan[1080] == pytest.approx(W)  # right and left walls
    assert scan[720] == 10.0 and scan[720 + 120] == pytest.approx(W / math.sin(math.radians(30)), rel=1e-6)


# --- Pure Pursuit -------------------------------------------------------------------------
R = 5.0


@pytest.fixture(scope="module")
def circle():
    """A counter-clockwise circle of radius R as a reference line, 4 m/s everywhere."""
    t = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    curve = ClosedCurve(np.stack([R * np.cos(t), R * np.sin(t)], axis=-1), spacing=0.05)
    speed = np.full(len(curve.s), 4.0)
    return ReferenceLine("center", 0.5, curve, speed, curve.length / 4.0)


def _on_circle(phi: float, yaw_offset: float = 0.0, radius: float = R) -> tuple:
    return (radius * math.cos(phi), radius * math.sin(phi), phi + math.pi / 2 + yaw_offset)


@pytest.mark.parametrize("speed", [0.0, 4.0, 7.5])
def test_pure_pursuit_steady_state_on_a_circle(circle, speed):
    pp = PurePursuit(reference=circle)
    steer, v = pp.act({"pose": np.array(_on_circle(0.7)), "speed": np.array([speed])})
    assert steer == pytest.approx(math.atan(0.33 / R), abs=1e-4)
    assert v == pytest.approx(4.0)


def test_pure_pursuit_sign_and_speed_limits(circle):
    assert pure_pursuit_steer(np.array([[0.0, 0, 0]]), np.array([[1.0, 1.0]]), 0.33)[0] > 0  # target left
    assert pure_pursuit_steer(np.array([[0.0, 0, 0]]), np.array([[1.0, -1.0]]), 0.33)[0] < 0
    pp = PurePursuit(reference=circle, speed_scale=0.6)
    speed = np.array([2.0])
    left = pp.act({"pose": np.array(_on_circle(1.0, yaw_offset=-0.3)), "speed": speed})  # heading right of line
    pp.reset()
    right = pp.act({"pose": np.array(_on_circle(1.0, yaw_offset=+0.5)), "speed": speed})
    assert left[0] > math.atan(0.33 / R) and right[0] < 0
    assert left[1] == pytest.approx(0.6 * 4.0)
    capped = PurePursuit(reference=circle, speed_cap=1.5).act({"pose": np.array(_on_circle(1.0)), "speed": speed})
    assert capped[1] == 1.5


def test_pure_pursuit_batched_equals_single_and_recovers_after_teleport(circle):
    rng = np.random.default_rng(0)
    poses = np.array([_on_circle(p, rng.normal(0, 0.2), R + rng.normal(0, 0.4)) for p in rng.uniform(0, 6, 6)])
    speeds = rng.uniform(0, 8, (6, 1))
    batched = PurePursuit(reference=circle)
    out = batched.act_batch({"pose": poses, "speed": speeds})
    single = [PurePursuit(reference=circle).act({"pose": p, "speed": s}) for p, s in zip(poses, speeds)]
    np.testing.assert_allclose(out, np.array(single), atol=1e-12)
    out2 = batched.act_batch({"pose": poses[::-1].copy(), "speed": speeds[::-1].copy()})  # all worlds "reset"
    np.testing.assert_allclose(out2, out[::-1], atol=1e-9)


def test_pure_pursuit_needs_a_line():
    with pytest.raises(AgentError, match="PurePursuit needs a track"):
        PurePursuit()
    with pytest.raises(AgentError, match="lookahead"):
        PurePursuit(reference=object(), lookahead=(1.0, 0.1, 0.5))


# --- Follow-the-Gap -----------------------------------------------------------------------
def _left_bend(corner_x: float = 3.0) -> np.ndarray:
    """A corridor along +x that turns 90° left at ``corner_x``."""
    return np.array([[-10, -W, corner_x + W, -W], [corner_x + W, -W, corner_x + W, 20],
                     [-10, W, corner_x - W, W], [corner_x - W, W, corner_x - W, 20]])


OBSTACLE_LEFT = np.vstack([corridor_segments(), [[3, 0.0, 3, W], [3, 0.0, 3.5, 0.0], [3.5, 0.0, 3.5, W]]])
SCENES = {  # name: (segments, pose, expected steering sign)
    "straight": (corridor_segments(), (0.0, 0.0, 0.0), 0),
    "obstacle_left": (OBSTACLE_LEFT, (0.0, 0.0, 0.0), -1),
    "left_bend": (_left_bend(), (0.0, -0.5, 0.0), +1),
    "right_bend": (_left_bend() * [1, -1, 1, -1], (0.0, 0.5, 0.0), -1),
}


@pytest.mark.parametrize("scene", SCENES)
def test_follow_the_gap_steers_toward_the_gap(scene):
    segments, pose, sign = SCENES[scene]
    ftg = FollowTheGap()
    steers = [ftg.act(_obs(n, pose, segments=segments))[0] for n in (1440, 180)]
    if sign == 0:
        assert steers == [0.0, 0.0]
    else:
        assert all(s * sign > 0.02 for s in steers), steers
    assert abs(steers[0] - steers[1]) < 0.1  # 180- and 1440-beam scans drive alike


def test_follow_the_gap_speed_batch_and_layouts():
    ftg = FollowTheGap(speed_scale=0.5, max_speed=8.0)
    straight = ftg.act(_obs(1440))
    assert straight.tolist() == [0.0, 4.0]  # 10 m free ahead: max_speed × 0.5
    assert FollowTheGap(speed_cap=3.0).act(_obs(180))[1] == 3.0
    bend = ftg.act(_obs(1440, SCENES["left_bend"][1], segments=_left_bend()))
    assert bend[1] < straight[1]  # slower while turning
    obs = [_obs(n, pose, segments=seg) for seg, pose, _ in SCENES.values() for n in (1440,)]
    np.testing.assert_array_equal(ftg.act_batch(_batch(obs)), np.array([ftg.act(o) for o in obs]))
    gym = FollowTheGap(fov=math.radians(270), layout="gym")
    seg, pose = SCENES["obstacle_left"][:2]
    scan = synthetic_scan(seg, np.array(pose), 1081, fov=math.radians(270), layout="gym")
    assert gym.act({"scan": scan})[0] < -0.05


def test_beam_angles_match_the_simulator_and_views():
    from f1tenth_h2h.agents.observation import scan_angles
    from f1tenth_h2h.sim.lidar import LidarConfig

    for lidar in (LidarConfig(), LidarConfig(n_beams=1080, fov=math.radians(270), layout="gym"),
                  LidarConfig(n_beams=720, fov=math.pi)):
        np.testing.assert_allclose(beam_angles(lidar.n_beams, lidar.fov, lidar.layout), lidar.angles(), atol=1e-12)
        view = scan_angles(lidar.n_beams // 8, lidar.fov, lidar.layout, n_full=lidar.n_beams)
        np.testing.assert_allclose(view, lidar.angles()[lidar.beam_indices(8)], atol=1e-12)
    gym = LidarConfig(n_beams=1080, fov=math.radians(270), layout="gym")
    ftg = FollowTheGap(lidar=gym)
    seg, pose = SCENES["obstacle_left"][:2]
    full = synthetic_scan(seg, np.array(pose), 1080, fov=gym.fov, layout="gym")
    assert ftg.act({"scan": full})[0] < -0.05
    assert ftg.act({"scan": full[::8]})[0] < -0.05  # a 135-beam view of the same LiDAR


def test_follow_the_gap_rejects_bad_settings():
    with pytest.raises(AgentError, match="FollowTheGap layout must be 'circle' or 'gym', got 'ring'"):
        FollowTheGap(layout="ring")
    with pytest.raises(AgentError, match="max_range must be a positive number"):
        FollowTheGap(max_range=-1.0)


# --- registry and checks ------------------------------------------------------------------
class _Lidar:
    n_beams, fov, layout = 1440, 2 * math.pi, "circle"


def test_make_agent_builtins_pass_only_accepted_context(circle):
    context = dict(track=None, lidar=_Lidar(), control_dt=0.025, line="left", speed_scale=0.5, seed=1)
    ftg = make_agent("follow_the_gap", **context)
    assert isinstance(ftg, FollowTheGap) and ftg.speed_scale == 0.5
    pp = make_agent("pure_pursuit", **{**context, "reference": circle})
    assert isinstance(pp, PurePursuit) and pp.speed_scale == 0.5
    assert make_agent(ftg) is ftg
    assert isinstance(make_agent(FollowTheGap, speed_cap=2.0), FollowTheGap)
    assert isinstance(make_agent("f1tenth_h2h.agents.follow_the_gap:FollowTheGap"), FollowTheGap)


def test_make_agent_errors():
    with pytest.raises(AgentError, match=re.escape("unknown agent 'follow_the_gapp'. Did you mean 'follow_the_gap'?")):
        make_agent("follow_the_gapp")
    with pytest.raises(AgentError, match="cannot import module 'no_such_pkg.mod'") as info:
        make_agent("no_such_pkg.mod:Agent")
    assert isinstance(info.value.__cause__, ImportError)
    with pytest.raises(AgentError, match="has no attribute 'Nope'"):
        make_agent("f1tenth_h2h.agents.base:Nope")
    with pytest.raises(AgentError, match="lacks reset"):
        make_agent(dict)
    with pytest.raises(AgentError, match="PurePursuit needs a track"):
        make_agent("pure_pursuit")


def test_register_agent():
    register_agent("test_constant", lambda speed_scale=1.0: _Scripted([(0.0, 2.0 * speed_scale)]))
    assert make_agent("test_constant", speed_scale=0.5, track=None).act(_obs(180)) == (0.0, 1.0)
    with pytest.raises(AgentError, match="already registered"):
        register_agent("test_constant", dict)


def test_check_agent_accepts_builtins_and_catches_bad_agents(circle):
    check_agent("follow_the_gap", n_steps=20)
    check_agent("pure_pursuit", n_steps=20, reference=circle)
    with pytest.raises(AgentError, match=r"agent _Scripted with 1440 beams \(step 2\) returned steer=nan"):
        check_agent(_Scripted([(0.0, 1.0), (0.0, 1.0), (float("nan"), 1.0)]), n_steps=5)

    class Noisy:
        def reset(self, seed=None):
            pass

        def act(self, obs):
            return (float(np.random.uniform(-0.1, 0.1)), 1.0)

    with pytest.raises(AgentError, match="not deterministic under seed 0"):
        check_agent(Noisy(), n_steps=5)


# --- learned policies ---------------------------------------------------------------------
def test_importing_agents_does_not_import_torch():
    code = "import sys, f1tenth_h2h.agents as a; a.make_agent; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def _scripted_modules(torch):
    class Linear(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.n_beams = 180
            self.net = torch.nn.Linear(181, 2)

        def forward(self, obs):
            return torch.tanh(self.net(obs)) * 0.3

    class Counter(torch.nn.Module):
        """Recurrent: the steering is 0.01 × the number of steps since the episode start."""

        def forward(self, obs, h: Optional[torch.Tensor]):
            if h is None:
                h = torch.zeros(obs.shape[0], 1)
            h = h + 1.0
            return torch.cat([0.01 * h, obs[:, -1:]], dim=1), h

    torch.manual_seed(0)
    return torch.jit.script(Linear()), torch.jit.script(Counter())


@pytest.mark.filterwarnings("ignore:`torch.jit.script` is deprecated:DeprecationWarning")
def test_learned_torchscript(tmp_path):
    torch = pytest.importorskip("torch")
    linear, counter = _scripted_modules(torch)
    linear.save(str(tmp_path / "linear.pt"))
    counter.save(str(tmp_path / "counter.ts"))
    agent = make_agent("learned", path=tmp_path / "linear.pt", track=None)
    obs = _obs(1440, (0, 0.3, 0.1), 3.0)
    expected = linear(torch.as_tensor(obs_to_vector(obs))[None])[0].detach().numpy()
    np.testing.assert_allclose(agent.act(obs), expected, rtol=1e-6)
    np.testing.assert_allclose(agent.act(_obs(180, (0, 0.3, 0.1), 3.0)), expected, rtol=1e-6)
    rnn = LearnedAgent(tmp_path / "counter.ts")
    steps = [rnn.act(obs)[0] for _ in range(3)]
    assert steps == pytest.approx([0.01, 0.02, 0.03])
    rnn.reset()
    assert rnn.act(obs).tolist() == pytest.approx([0.01, 3.0])
    rnn.reset()
    assert rnn.act_batch(_batch([obs, obs]))[:, 0].tolist() == pytest.approx([0.01, 0.01])
    check_agent(rnn, n_steps=5)


class _FlatEnv:
    """A dummy env with the flat observation and physical action boxes."""

    def __new__(cls):
        import gymnasium as gym

        class Env(gym.Env):
            observation_space = gym.spaces.Box(-np.inf, np.inf, (181,), np.float32)
            action_space = gym.spaces.Box(np.array([-0.4189, -5.0], np.float32), np.array([0.4189, 17.9], np.float32))

            def reset(self, seed=None, options=None):
                return np.zeros(181, np.float32), {}

            def step(self, action):
                return np.zeros(181, np.float32), 0.0, False, False, {}

        return Env()


def test_learned_sb3_ppo_and_recurrent_ppo(tmp_path):
    sb3 = pytest.importorskip("stable_baselines3")
    contrib = pytest.importorskip("sb3_contrib")
    obs = _obs(1440, (0, 0.2, 0.0), 2.5)
    vec = obs_to_vector(obs)[None]
    ppo = sb3.PPO("MlpPolicy", _FlatEnv(), policy_kwargs={"net_arch": [8]}, n_steps=8, batch_size=8, seed=0, device="cpu")
    ppo.save(tmp_path / "ppo.zip")
    agent = LearnedAgent(tmp_path / "ppo.zip")
    np.testing.assert_allclose(agent.act(obs), ppo.predict(vec, deterministic=True)[0][0], rtol=1e-6)
    rec = contrib.RecurrentPPO("MlpLstmPolicy", _FlatEnv(), n_steps=8, batch_size=8, seed=0, device="cpu",
                               policy_kwargs={"net_arch": [8], "lstm_hidden_size": 8})
    rec.save(tmp_path / "rec.zip")
    agent = LearnedAgent(tmp_path / "rec.zip")
    first, state = rec.predict(vec, state=None, episode_start=np.ones(1, bool), deterministic=True)
    second, _ = rec.predict(vec, state=state, episode_start=np.zeros(1, bool), deterministic=True)
    assert not np.allclose(first, second)  # the LSTM state matters, so keeping it is tested
    np.testing.assert_allclose([agent.act(obs), agent.act(obs)], [first[0], second[0]], rtol=1e-5)
    agent.reset()
    np.testing.assert_allclose(agent.act(obs), first[0], rtol=1e-5)


def test_learned_file_errors(tmp_path):
    with pytest.raises(AgentError, match="does not exist"):
        LearnedAgent(tmp_path / "missing.zip")
    (tmp_path / "model.xyz").write_bytes(b"")
    with pytest.raises(AgentError, match="cannot tell the format"):
        LearnedAgent(tmp_path / "model.xyz")
    (tmp_path / "model.onnx").write_bytes(b"not onnx")
    try:
        import onnxruntime  # noqa: F401
    except ImportError:
        with pytest.raises(AgentError, match=re.escape("needs 'onnxruntime', which is not installed; pip install onnxruntime")):
            LearnedAgent(tmp_path / "model.onnx")
    else:
        with pytest.raises(AgentError, match="cannot load ONNX model"):
            LearnedAgent(tmp_path / "model.onnx")
    (tmp_path / "bad.pt").write_bytes(b"junk")
    with pytest.raises(AgentError, match="cannot load .* as TorchScript"):
        LearnedAgent(tmp_path / "bad.pt")


def test_follow_the_gap_laps_a_procedural_track():
    """Integration: one standing-start lap of procedural:0 in the simulator, no collision."""
    from f1tenth_h2h.sim.simulator import SimConfig, Simulator
    from f1tenth_h2h.track import load_track

    track = load_track("procedural:0")
    curve = track.centerline
    config = SimConfig(beam_stride=8)
    sim = Simulator.from_track(track, 1, config=config)
    poses = np.zeros((1, 2, 3))
    poses[0, 0, :2], poses[0, 0, 2] = curve.position(0.0), curve.heading_at(0.0)
    poses[0, 1, :2] = 1e4  # the other car parked far off the map
    res = sim.reset(poses)
    ftg, actions = FollowTheGap(lidar=config.lidar), np.zeros((1, 2, 2))
    s_prev, progress = 0.0, 0.0
    for _ in range(int(40.0 / config.control_dt)):
        actions[0, 0] = ftg.act({"scan": res.scans[0, 0], "speed": res.state[0, 0, 3:4]})
        res = sim.step(actions)
        assert res.collision[0, 0] == 0, f"collided after {progress:.1f} m"
        s, _ = curve.project(res.state[0, 0, :2], s_hint=s_prev)
        progress += float(curve.progress(s_prev, s))
        s_prev = s
        if progress >= curve.length:
            break
    assert progress >= curve.length


def test_check_agent_on_a_track_uses_its_walls():
    from f1tenth_h2h.track import load_track

    track = load_track("procedural:0")
    check_agent("pure_pursuit", n_steps=10, track=track, line="left", speed_scale=0.8)
    check_agent("follow_the_gap", n_steps=10, track=track)
