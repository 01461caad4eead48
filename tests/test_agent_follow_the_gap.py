"""Follow-the-Gap: steering toward the gap, speed, batching, beam layouts, a lap."""
from __future__ import annotations

import math

import numpy as np
import pytest
from agent_helpers import W, agent_obs, stack_obs

from f1tenth_h2h.agents import beam_angles
from f1tenth_h2h.agents.checks import corridor_segments, synthetic_scan
from f1tenth_h2h.agents.follow_the_gap import FollowTheGap
from f1tenth_h2h.errors import AgentError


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
    steers = [ftg.act(agent_obs(n, pose, segments=segments))[0] for n in (1440, 180)]
    if sign == 0:
        assert steers == [0.0, 0.0]
    else:
        assert all(s * sign > 0.02 for s in steers), steers
    assert abs(steers[0] - steers[1]) < 0.1  # 180- and 1440-beam scans drive alike


def test_follow_the_gap_speed_batch_and_layouts():
    ftg = FollowTheGap(speed_scale=0.5, max_speed=8.0)
    straight = ftg.act(agent_obs(1440))
    assert straight.tolist() == [0.0, 4.0]  # 10 m free ahead: max_speed × 0.5
    assert FollowTheGap(speed_cap=3.0).act(agent_obs(180))[1] == 3.0
    bend = ftg.act(agent_obs(1440, SCENES["left_bend"][1], segments=_left_bend()))
    assert bend[1] < straight[1]  # slower while turning
    obs = [agent_obs(n, pose, segments=seg) for seg, pose, _ in SCENES.values() for n in (1440,)]
    np.testing.assert_array_equal(ftg.act_batch(stack_obs(obs)), np.array([ftg.act(o) for o in obs]))
    gym = FollowTheGap(fov=math.radians(270), layout="gym")
    seg, pose = SCENES["obstacle_left"][:2]
    scan = synthetic_scan(seg, np.array(pose), 1081, fov=math.radians(270), layout="gym")
    assert gym.act({"scan": scan})[0] < -0.05


def test_beam_angles_match_the_simulator_and_views():
    from f1tenth_h2h.observations import scan_angles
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


