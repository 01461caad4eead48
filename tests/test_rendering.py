"""The renderer: chase camera, HUD, map inset, the full view, and how animations are written."""
from __future__ import annotations

import os

import numpy as np
import pytest

import f1tenth_h2h
from f1tenth_h2h.envs.core import pose_on_line
from f1tenth_h2h.envs.rendering import EGO_COLOR, OPP_COLOR, OUTCOME_COLORS, Renderer, save_animation
from f1tenth_h2h.sim import dynamics as d

TRACK = "procedural:3"


@pytest.fixture(scope="module")
def track():
    return f1tenth_h2h.load_track(TRACK)


def two_cars(track, gap: float = 3.0, speeds=(5.0, 3.0)) -> np.ndarray:
    state = np.zeros((2, d.STATE_DIM))
    for car, s in enumerate((10.0, 10.0 + gap)):
        state[car, [d.X, d.Y, d.YAW]] = pose_on_line(track, s, "center")
        state[car, d.V] = speeds[car]
    return state


def mask(frame: np.ndarray, color) -> np.ndarray:
    return np.abs(frame.astype(int) - color).sum(-1) == 0


def test_chase_camera_draws_the_cars_large_and_centred(track):
    state = two_cars(track)
    full = Renderer(track, camera="full", hud=False).draw(state)
    chase = Renderer(track, hud=False, inset=False).draw(state)
    assert chase.shape == (480, 640, 3)
    car_px = 0.58 * 0.31 * (640 / 15.0) ** 2  # the footprint at the chase camera's scale
    assert mask(chase, EGO_COLOR).sum() > 0.7 * car_px
    assert mask(chase, EGO_COLOR).sum() > 4 * mask(full, EGO_COLOR).sum()
    ys, xs = np.nonzero(mask(chase, EGO_COLOR))
    assert abs(xs.mean() - 320) < 15 and abs(ys.mean() - 240) < 15  # north-up: the ego in the middle
    assert mask(chase, OPP_COLOR).any()  # 3 m ahead: in the 15 m window


def test_heading_up_camera_points_the_ego_up(track):
    state = two_cars(track)
    frame = Renderer(track, hud=False, inset=False, rotate=True).draw(state)
    ys, xs = np.nonzero(mask(frame, EGO_COLOR))
    assert ys.max() - ys.min() > 1.5 * (xs.max() - xs.min())  # the car's long side is vertical
    ys_o, _ = np.nonzero(mask(frame, OPP_COLOR))
    assert ys_o.mean() < ys.mean() - 50  # the car ahead is above the ego


def test_hud_and_inset(track):
    state = two_cars(track)
    bare = Renderer(track, hud=False, inset=False).draw(state)
    hud = Renderer(track, inset=False).draw(state, hud={"time": 1.5, "duration": 8.0, "gap": -3.0})
    assert (hud[:60, :200] != bare[:60, :200]).any() and (hud[200:, :] == bare[200:, :]).all()
    assert not mask(hud, OUTCOME_COLORS["overtake"]).any()
    done = Renderer(track, inset=False).draw(state, hud={"time": 8.0, "gap": 1.0, "outcome": "overtake"})
    assert mask(done, OUTCOME_COLORS["overtake"]).sum() > 500  # the outcome banner
    inset = Renderer(track, hud=False).draw(state)
    corner = (slice(480 - 170, 480), slice(640 - 170, 640))
    assert (inset[corner] != bare[corner]).any() and (inset[:300, :400] == bare[:300, :400]).all()
    assert mask(inset[corner], EGO_COLOR).any() and mask(inset[corner], OPP_COLOR).any()


def test_renderer_refuses_bad_options(track):
    with pytest.raises(ValueError, match="camera: expected one of"):
        Renderer(track, camera="drone")
    with pytest.raises(ValueError, match="view: expected a window width > 0 metres, got 0"):
        Renderer(track, view=0)


def test_env_renders_the_chase_view_with_the_outcome(track):
    from f1tenth_h2h.envs import H2HParallelEnv
    from f1tenth_h2h.scenarios import Scenario

    sc = Scenario(track=TRACK, s0=5.0, delta_s0=3.0, r_opp="left", alpha_opp=0.5, duration=0.25, seed=1)
    env = H2HParallelEnv(track, [sc], render_mode="rgb_array", beam_stride=8)
    env.reset(seed=0)
    assert env.render().shape == (480, 640, 3)
    while env.agents:
        env.step({"ego": np.array([0.0, 1.0]), "opponent": np.array([0.0, 1.0])})
    outcome = env.worlds.outcome(0)["outcome"]
    assert mask(env.render(), OUTCOME_COLORS[outcome]).sum() > 500
    full = H2HParallelEnv(track, [sc], render_mode="rgb_array", beam_stride=8, render_options={"camera": "full"})
    full.reset(seed=0)
    h, w = track.occupancy.occupied.shape
    assert full.render().shape[:2] == (round(640 * h / w), 640)


def test_animations_get_the_usual_file_mode(tmp_path, track):
    frames = [Renderer(track).draw(two_cars(track, gap=g)) for g in (3.0, 2.0)]
    umask = os.umask(0)
    os.umask(umask)
    gif = save_animation(frames, tmp_path / "a.gif", fps=5)
    assert gif.stat().st_mode & 0o777 == 0o666 & ~umask
    from PIL import Image

    with Image.open(gif) as im:
        assert im.n_frames == 2 and im.size == (640, 480)


def test_mp4_without_ffmpeg_says_what_to_install(tmp_path, track):
    try:
        import imageio_ffmpeg  # noqa: F401
        pytest.skip("ffmpeg is available here")
    except ImportError:
        pass
    frames = [Renderer(track).draw(two_cars(track))]
    with pytest.raises(RuntimeError, match="pip install imageio imageio-ffmpeg"):
        save_animation(frames, tmp_path / "a.mp4")
    assert list(tmp_path.iterdir()) == []
