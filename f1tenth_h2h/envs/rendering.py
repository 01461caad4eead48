"""Drawing the track, both cars, their trails and (optionally) scan rays.

Frames are drawn with Pillow onto a cached background of the occupancy map, so an
``rgb_array`` frame costs a few milliseconds. ``human`` mode shows frames in a
matplotlib window that opens on the first drawn frame, not before.
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

EGO_COLOR = (30, 90, 230)
OPP_COLOR = (220, 40, 40)
CAR_COLORS = (EGO_COLOR, OPP_COLOR)


class Renderer:
    """Renders one world of a track.

    Args:
        track: the `Track`.
        mode: ``"rgb_array"`` or ``"human"``.
        width: frame width in pixels (height follows the map's aspect ratio).
        trail: how many past positions to draw per car.
        show_scan: draw the ego's LiDAR rays.
    """

    def __init__(self, track, mode: str = "rgb_array", width: int = 640, trail: int = 400, show_scan: bool = False):
        occ = track.occupancy
        h, w = occ.occupied.shape
        self.scale = width / (w * occ.resolution)  # pixels per metre
        self.size = (width, max(1, int(round(h * occ.resolution * self.scale))))
        self.origin = np.asarray(occ.origin[:2], dtype=float)
        self.height_m = h * occ.resolution
        self.mode = mode
        self.trail = trail
        self.show_scan = show_scan
        self._background = self._draw_background(occ)
        self._trails: list[list[tuple[float, float]]] = [[], []]
        self._figure = None

    def _draw_background(self, occ):
        from PIL import Image

        free = (~occ.occupied[::-1]).astype(np.uint8)  # image row 0 at the top
        img = np.where(free[..., None], np.uint8(245), np.uint8(60)).repeat(3, axis=2)
        return Image.fromarray(img).resize(self.size, Image.NEAREST)

    def to_pixels(self, xy: np.ndarray) -> np.ndarray:
        """World metres → image pixels (x right, y down)."""
        xy = np.asarray(xy, dtype=float)
        px = (xy[..., 0] - self.origin[0]) * self.scale
        py = (self.height_m - (xy[..., 1] - self.origin[1])) * self.scale
        return np.stack([px, py], axis=-1)

    def reset(self) -> None:
        """Forget the trails (a new episode)."""
        self._trails = [[], []]

    def draw(self, state: np.ndarray, scans: np.ndarray | None = None, sim_config=None) -> np.ndarray | None:
        """Draw one frame of a world's ``(2, 7)`` state; returns ``(H, W, 3)`` uint8 in
        ``rgb_array`` mode and ``None`` in ``human`` mode."""
        from PIL import ImageDraw

        img = self._background.copy()
        draw = ImageDraw.Draw(img)
        for car in range(2):
            self._trails[car].append((float(state[car, 0]), float(state[car, 1])))
            del self._trails[car][: -self.trail]
        if self.show_scan and scans is not None and sim_config is not None:
            self._draw_scan(draw, state[0], scans[0], sim_config.beam_angles())
        outlines = car_outlines(state)
        for car in range(2):
            if len(self._trails[car]) > 1:
                pts = [tuple(p) for p in self.to_pixels(np.array(self._trails[car]))]
                draw.line(pts, fill=CAR_COLORS[car], width=2)
            draw.polygon([tuple(p) for p in self.to_pixels(outlines[car])], fill=CAR_COLORS[car])
        frame = np.asarray(img, dtype=np.uint8)
        if self.mode == "human":
            self._show(frame)
            return None
        return frame

    def _draw_scan(self, draw, car_state, scan, angles) -> None:
        x, y, yaw = car_state[0], car_state[1], car_state[4]
        ends = np.stack([x + scan * np.cos(yaw + angles), y + scan * np.sin(yaw + angles)], -1)
        start = tuple(self.to_pixels(np.array([x, y])))
        for end in self.to_pixels(ends[:: max(1, len(angles) // 90)]):
            draw.line([start, tuple(end)], fill=(120, 200, 120), width=1)

    def _show(self, frame: np.ndarray) -> None:
        import matplotlib.pyplot as plt

        if self._figure is None:
            plt.ion()
            self._figure = plt.figure("f1tenth_h2h")
            self._image = self._figure.gca().imshow(frame)
            self._figure.gca().set_axis_off()
        else:
            self._image.set_data(frame)
        self._figure.canvas.draw_idle()
        plt.pause(0.001)

    def close(self) -> None:
        if self._figure is not None:
            import matplotlib.pyplot as plt

            plt.close(self._figure)
            self._figure = None


def car_outlines(state: np.ndarray, length: float = 0.58, width: float = 0.31) -> np.ndarray:
    """``(2, 4, 2)`` footprint corners of a world's two cars (the collision check's own corners)."""
    from f1tenth_h2h.sim import collisions
    from f1tenth_h2h.sim import dynamics as d

    poses = np.ascontiguousarray(state[None][..., [d.X, d.Y, d.YAW]], dtype=np.float64)
    dims = np.tile(np.array([length, width]), (1, 2, 1))
    out = np.zeros((1, 2, 4, 2))
    collisions.car_corners(poses, dims, out)
    return out[0]


def save_animation(frames: Sequence[np.ndarray], path: str | Path, fps: int = 20) -> Path:
    """Write frames as a GIF (or MP4 when the suffix is ``.mp4`` and ffmpeg is available).

    Written to a temporary file first and moved into place, so a crash leaves no
    half-written file.
    """
    import os
    import tempfile

    path = Path(path)
    if not frames:
        raise ValueError("no frames to save")
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=path.suffix, dir=path.parent)
    os.close(fd)
    try:
        if path.suffix.lower() == ".mp4":
            try:
                import imageio.v2 as imageio

                imageio.mimsave(tmp, list(frames), fps=fps)
            except Exception as err:  # no imageio, or no ffmpeg backend for it
                raise RuntimeError(
                    f"writing {path.name} needs imageio with an ffmpeg backend "
                    f"(pip install imageio imageio-ffmpeg); save as .gif instead ({err})"
                ) from err
        else:
            from PIL import Image

            images = [Image.fromarray(np.asarray(f, dtype=np.uint8)) for f in frames]
            images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:],
                           duration=int(1000 / fps), loop=0)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path
