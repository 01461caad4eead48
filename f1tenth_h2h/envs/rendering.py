"""Drawing the track, both cars, their trails, a HUD and (optionally) scan rays.

Two cameras: ``"chase"`` (the default) follows the ego through a window about 15 m wide,
north-up or heading-up, with the whole map as an inset in the corner; ``"full"`` shows the
whole map, where on a full-size track a car is a few pixels long. The heads-up display
gives the episode time, both speeds, the gap along the centerline and, once the episode
has ended, its outcome.

Frames are drawn with Pillow (the chase view samples the occupancy grid per pixel with
numpy), so an ``rgb_array`` frame costs a few milliseconds. ``human`` mode shows frames
in a matplotlib window that opens on the first drawn frame, not before; without a
display (a non-interactive matplotlib backend) it warns that nothing can be shown.
"""
from __future__ import annotations

import math
import os
import warnings
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from f1tenth_h2h.sim.params import VehicleParams

_CAR = VehicleParams()  # the default footprint drawn when none is given
EGO_COLOR = (30, 90, 230)
OPP_COLOR = (220, 40, 40)
CAR_COLORS = (EGO_COLOR, OPP_COLOR)
FREE_COLOR = 245
WALL_COLOR = 60
CAMERAS = ("chase", "full")
OUTCOME_COLORS = {"overtake": (20, 140, 60), "follow": (200, 130, 0), "collision": (200, 30, 30),
                  "opponent_fault": (120, 120, 120)}


class Renderer:
    """Renders one world of a track.

    Args:
        track: the `Track`.
        mode: ``"rgb_array"`` or ``"human"``.
        width: frame width in pixels.
        trail: how many past positions to draw per car.
        show_scan: draw the ego's LiDAR rays.
        camera: ``"chase"`` (a window around the ego) or ``"full"`` (the whole map).
        view: chase camera: width of the window in metres.
        height: chase camera: frame height in pixels (default ``3/4`` of ``width``); the
            full view's height follows the map's aspect ratio.
        rotate: chase camera: heading-up (the ego points up) instead of north-up.
        inset: chase camera: draw the whole map, both cars and the window in a corner.
        hud: draw the heads-up display (time, speeds, gap, outcome).
    """

    def __init__(self, track, mode: str = "rgb_array", width: int = 640, trail: int = 400, show_scan: bool = False,
                 *, camera: str = "chase", view: float = 15.0, height: int | None = None, rotate: bool = False,
                 inset: bool = True, hud: bool = True) -> None:
        if camera not in CAMERAS:
            raise ValueError(f"camera: expected one of {CAMERAS}, got {camera!r}")
        if not view > 0:
            raise ValueError(f"view: expected a window width > 0 metres, got {view!r}")
        if isinstance(width, bool) or not isinstance(width, int) or width < 64:
            raise ValueError(f"width: expected an integer >= 64 pixels, got {width!r}")
        occ = track.occupancy
        self.occupancy = occ
        self.origin = np.asarray(occ.origin[:2], dtype=float)
        rows, cols = occ.occupied.shape
        self.map_size_m = np.array([cols * occ.resolution, rows * occ.resolution])
        self.mode = mode
        self.trail = trail
        self.show_scan = show_scan
        self.camera = camera
        self.view = float(view)
        self.rotate = rotate
        self.inset = inset and camera == "chase"
        self.hud = hud
        if camera == "full":
            self.scale = width / self.map_size_m[0]  # pixels per metre
            self.size = (width, max(1, int(round(self.map_size_m[1] * self.scale))))
        else:
            self.scale = width / self.view
            self.size = (width, int(height) if height else int(round(width * 0.75)))
        self.height_m = self.map_size_m[1]
        if camera == "full":
            self._full_map = _map_image(occ, self.size)
        else:  # the inset shows the walls' bounding box, not the map's empty margins
            self._inset_box = _wall_box(occ)
            self._full_map = _map_image(occ, _inset_size(self._inset_box[1], width), box=self._inset_box)
        center = track.centerline
        self._centerline = center.position(np.linspace(0.0, center.length, max(8, int(center.length / 0.5))))
        self._fonts = _fonts(width)
        self._trails: list[list[tuple[float, float]]] = [[], []]
        self._figure = None
        self._warned_no_display = False
        self._camera = (self.origin + self.map_size_m / 2, 0.0)  # (centre in metres, rotation in radians)

    # ------------------------------------------------------------- camera
    def to_pixels(self, xy: np.ndarray) -> np.ndarray:
        """World metres → image pixels (x right, y down) of the current camera."""
        xy = np.asarray(xy, dtype=float)
        centre, angle = self._camera
        d = xy - centre
        c, s = math.cos(angle), math.sin(angle)
        u = c * d[..., 0] + s * d[..., 1]  # the camera's right
        v = -s * d[..., 0] + c * d[..., 1]  # the camera's up
        anchor = self._anchor()
        return np.stack([anchor[0] + u * self.scale, anchor[1] - v * self.scale], axis=-1)

    def _anchor(self) -> tuple[float, float]:
        """Where the camera centre is on screen: the middle, or lower down when heading-up."""
        w, h = self.size
        return (w / 2, h * (0.65 if self.camera == "chase" and self.rotate else 0.5))

    def _aim(self, ego_state: np.ndarray) -> None:
        if self.camera == "full":
            self._camera = (self.origin + self.map_size_m / 2, 0.0)
        else:
            angle = float(ego_state[4]) - math.pi / 2 if self.rotate else 0.0
            self._camera = (np.array([float(ego_state[0]), float(ego_state[1])]), angle)

    def _chase_background(self):
        """The occupancy grid under the chase window, sampled at every pixel."""
        from PIL import Image

        w, h = self.size
        anchor = self._anchor()
        u = (np.arange(w) + 0.5 - anchor[0]) / self.scale
        v = (anchor[1] - np.arange(h) - 0.5) / self.scale
        centre, angle = self._camera
        c, s = math.cos(angle), math.sin(angle)
        x = centre[0] + c * u[None, :] - s * v[:, None]
        y = centre[1] + s * u[None, :] + c * v[:, None]
        occ = self.occupancy
        col = np.floor((x - self.origin[0]) / occ.resolution).astype(np.intp)
        row = np.floor((y - self.origin[1]) / occ.resolution).astype(np.intp)
        rows, cols = occ.occupied.shape
        inside = (row >= 0) & (row < rows) & (col >= 0) & (col < cols)
        free = np.zeros((h, w), dtype=bool)
        free[inside] = ~occ.occupied[row[inside], col[inside]]
        img = np.where(free, np.uint8(FREE_COLOR), np.uint8(WALL_COLOR))
        return Image.fromarray(np.repeat(img[..., None], 3, axis=2))

    # ------------------------------------------------------------- frames
    def reset(self) -> None:
        """Forget the trails (a new episode)."""
        self._trails = [[], []]

    def draw(self, state: np.ndarray, scans: np.ndarray | None = None, sim_config=None,
             hud: Mapping[str, Any] | None = None) -> np.ndarray | None:
        """Draw one frame of a world's ``(2, 7)`` state; returns ``(H, W, 3)`` uint8 in
        ``rgb_array`` mode and ``None`` in ``human`` mode.

        ``hud`` (see `hud_from_worlds`): ``time`` and ``duration`` (s), ``gap`` (m, ego ahead
        > 0), ``outcome`` (None while running), ``labels`` (ego, opponent names).
        """
        from PIL import ImageDraw

        self._aim(state[0])
        img = self._full_map.copy() if self.camera == "full" else self._chase_background()
        draw = ImageDraw.Draw(img)
        for car in range(2):
            self._trails[car].append((float(state[car, 0]), float(state[car, 1])))
            del self._trails[car][: -self.trail]
        if self.show_scan and scans is not None and sim_config is not None:
            self._draw_scan(draw, state[0], scans[0], sim_config.beam_angles())
        outlines = car_outlines(state)
        line = max(2, int(round(0.08 * self.scale))) if self.camera == "chase" else 2
        if self.camera == "chase":
            draw.line([tuple(p) for p in self.to_pixels(self._centerline)], fill=(175, 175, 175), width=1)
        for car in range(2):
            if len(self._trails[car]) > 1:
                pts = [tuple(p) for p in self.to_pixels(np.array(self._trails[car]))]
                draw.line(pts, fill=CAR_COLORS[car], width=line)
        for car in (1, 0):  # the ego on top
            draw.polygon([tuple(p) for p in self.to_pixels(outlines[car])], fill=CAR_COLORS[car],
                         outline=(0, 0, 0) if self.camera == "chase" else None)
        if self.inset:
            self._draw_inset(img, state)
        if self.hud:
            self._draw_hud(draw, state, dict(hud or {}))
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

    def _draw_inset(self, img, state: np.ndarray) -> None:
        """The whole map in the bottom-right corner: both cars as dots, the window as a box."""
        from PIL import ImageDraw

        inset = self._full_map.copy()
        d = ImageDraw.Draw(inset)
        (x0, y0), (w_m, h_m) = self._inset_box
        k = inset.size[0] / w_m

        def px(xy):
            xy = np.asarray(xy, dtype=float)
            return np.stack([(xy[..., 0] - x0) * k, (h_m - (xy[..., 1] - y0)) * k], -1)

        w, h = self.size
        a = self._anchor()
        corners = np.array([[0, 0], [w, 0], [w, h], [0, h]], dtype=float)
        centre, angle = self._camera
        c, s = math.cos(angle), math.sin(angle)
        u, v = (corners[:, 0] - a[0]) / self.scale, (a[1] - corners[:, 1]) / self.scale
        world = np.stack([centre[0] + c * u - s * v, centre[1] + s * u + c * v], -1)
        d.polygon([tuple(p) for p in px(world)], outline=(0, 0, 0))
        r = max(2, inset.size[0] // 60)
        for car in (1, 0):
            x, y = px(state[car, :2])
            d.ellipse([x - r, y - r, x + r, y + r], fill=CAR_COLORS[car])
        d.rectangle([0, 0, inset.size[0] - 1, inset.size[1] - 1], outline=(0, 0, 0))
        img.paste(inset, (w - inset.size[0] - 6, h - inset.size[1] - 6))

    def _draw_hud(self, draw, state: np.ndarray, hud: dict) -> None:
        from f1tenth_h2h.sim import dynamics as d

        small, big = self._fonts
        labels = hud.get("labels") or ("ego", "opponent")
        lines: list[tuple[str, tuple[int, int, int]]] = []
        if "time" in hud:
            total = f" / {hud['duration']:.1f}" if hud.get("duration") else ""
            lines.append((f"t {hud['time']:5.1f}{total} s", (0, 0, 0)))
        lines.append((f"{labels[0]} {float(state[0, d.V]):4.1f} m/s", EGO_COLOR))
        lines.append((f"{labels[1]} {float(state[1, d.V]):4.1f} m/s", OPP_COLOR))
        if hud.get("gap") is not None:
            gap = float(hud["gap"])
            lines.append((f"gap {gap:+.1f} m ({'ahead' if gap > 0 else 'behind'})", (0, 0, 0)))
        pad, step = 6, _text_height(draw, small) + 4
        box_w = max(_text_width(draw, t, small) for t, _ in lines) + 2 * pad
        draw.rectangle([4, 4, 4 + box_w, 4 + pad + step * len(lines)], fill=(255, 255, 255), outline=(0, 0, 0))
        for i, (text, color) in enumerate(lines):
            draw.text((4 + pad, 4 + pad // 2 + i * step), text, fill=color, font=small)
        outcome = hud.get("outcome")
        if outcome:
            text = str(outcome).replace("_", " ").upper()
            tw, th = _text_width(draw, text, big), _text_height(draw, big)
            x = (self.size[0] - tw) / 2
            draw.rectangle([x - 8, 8, x + tw + 8, 16 + th + 8], fill=OUTCOME_COLORS.get(outcome, (60, 60, 60)))
            draw.text((x, 12), text, fill=(255, 255, 255), font=big)

    # ------------------------------------------------------------- human mode
    def _show(self, frame: np.ndarray) -> None:
        import matplotlib.pyplot as plt

        if self._figure is None:
            self._warn_if_no_display()
            plt.ion()
            self._figure = plt.figure("f1tenth_h2h")
            self._image = self._figure.gca().imshow(frame)
            self._figure.gca().set_axis_off()
        else:
            self._image.set_data(frame)
        self._figure.canvas.draw_idle()
        plt.pause(0.001)

    def _warn_if_no_display(self) -> None:
        backend = display_backend_problem()
        if backend and not self._warned_no_display:
            self._warned_no_display = True
            warnings.warn(f"render_mode='human': {backend}, so no window can open and frames are not shown. "
                          "Run where a display is available (or set MPLBACKEND to an interactive backend such as "
                          "TkAgg or QtAgg), or use render_mode='rgb_array' and save the frames with "
                          "f1tenth_h2h.envs.rendering.save_animation.", RuntimeWarning, stacklevel=4)

    def close(self) -> None:
        if self._figure is not None:
            import matplotlib.pyplot as plt

            plt.close(self._figure)
            self._figure = None


def display_backend_problem() -> str | None:
    """Why matplotlib cannot show a window here (its backend is non-interactive), or None."""
    import matplotlib

    backend = matplotlib.get_backend()
    try:
        from matplotlib.backends import BackendFilter, backend_registry

        batch = set(backend_registry.list_builtin(BackendFilter.NON_INTERACTIVE))
    except ImportError:  # matplotlib < 3.9
        from matplotlib import rcsetup

        batch = set(getattr(rcsetup, "non_interactive_bk", ["agg", "cairo", "pdf", "pgf", "ps", "svg", "template"]))
    if backend.lower() not in {b.lower() for b in batch}:
        return None
    why = "" if os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY") or os.name == "nt" else \
        " (no display: DISPLAY is not set)"
    return f"matplotlib's backend is the non-interactive {backend!r}{why}"


def hud_from_worlds(worlds, world: int = 0, outcome: str | None = None,
                    labels: Sequence[str] = ("ego", "opponent")) -> dict[str, Any]:
    """The HUD of one world of a `HeadToHeadWorlds`: time, duration, gap (ego ahead > 0), outcome."""
    st = worlds.stats
    dt = worlds.config.control_dt
    gap = float(st.progress[world, 0] - st.delta_s0[world] - st.progress[world, 1])
    return {"time": float(st.steps[world] * dt), "duration": float(st.max_steps[world] * dt), "gap": gap,
            "outcome": outcome, "labels": tuple(labels)}


def _wall_box(occ, margin: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """``(lower-left corner, size)`` in metres of the occupied cells, plus ``margin``."""
    rows, cols = np.nonzero(occ.occupied)
    res, origin = occ.resolution, np.asarray(occ.origin[:2], dtype=float)
    if not len(rows):
        return origin, np.array([occ.occupied.shape[1] * res, occ.occupied.shape[0] * res])
    lo = origin + np.array([cols.min(), rows.min()]) * res - margin
    hi = origin + np.array([cols.max() + 1, rows.max() + 1]) * res + margin
    return lo, hi - lo


def _map_image(occ, size: tuple[int, int], box: tuple[np.ndarray, np.ndarray] | None = None):
    """The occupancy grid (or the part of it in ``box``) as an image of ``size``; when
    shrinking, a pixel is a wall if any cell under it is, so thin walls stay visible."""
    from PIL import Image

    occupied = occ.occupied
    if box is not None:
        (x0, y0), (w, h) = box
        c0, r0 = np.floor((np.array([x0, y0]) - np.asarray(occ.origin[:2])) / occ.resolution).astype(int)
        nc, nr = int(np.ceil(w / occ.resolution)), int(np.ceil(h / occ.resolution))
        padded = np.ones((nr, nc), dtype=bool)
        rs, cs = slice(max(r0, 0), min(r0 + nr, occupied.shape[0])), slice(max(c0, 0), min(c0 + nc, occupied.shape[1]))
        padded[rs.start - r0:rs.stop - r0, cs.start - c0:cs.stop - c0] = occupied[rs, cs]
        occupied = padded
    rows, cols = occupied.shape
    k = max(1, min(rows // max(size[1], 1), cols // max(size[0], 1)))
    if k > 1:  # max-pool k x k blocks
        occupied = occupied[: rows // k * k, : cols // k * k].reshape(rows // k, k, cols // k, k).any(axis=(1, 3))
    free = (~occupied[::-1]).astype(np.uint8)  # image row 0 at the top
    img = np.where(free[..., None], np.uint8(FREE_COLOR), np.uint8(WALL_COLOR)).repeat(3, axis=2)
    return Image.fromarray(img).resize(size, Image.NEAREST)


def _inset_size(map_size_m: np.ndarray, width: int) -> tuple[int, int]:
    side = max(48, width // 4)
    k = side / max(map_size_m)
    return (max(1, int(round(map_size_m[0] * k))), max(1, int(round(map_size_m[1] * k))))


def _fonts(width: int):
    from PIL import ImageFont

    small, big = max(10, width // 40), max(14, width // 20)
    try:
        return ImageFont.load_default(size=small), ImageFont.load_default(size=big)
    except TypeError:  # Pillow < 10.1: one bitmap size
        font = ImageFont.load_default()
        return font, font


def _text_width(draw, text: str, font) -> float:
    left, _, right, _ = draw.textbbox((0, 0), text, font=font)
    return right - left


def _text_height(draw, font) -> float:
    _, top, _, bottom = draw.textbbox((0, 0), "Ag", font=font)
    return bottom - top


def car_outlines(state: np.ndarray, length: float = _CAR.length, width: float = _CAR.width) -> np.ndarray:
    """``(2, 4, 2)`` footprint corners of a world's two cars (the collision check's own corners)."""
    from f1tenth_h2h.sim import collisions
    from f1tenth_h2h.sim import dynamics as d

    poses = np.ascontiguousarray(state[None][..., [d.X, d.Y, d.YAW]], dtype=np.float64)
    dims = np.tile(np.array([length, width]), (1, 2, 1))
    out = np.zeros((1, 2, 4, 2))
    collisions.car_corners(poses, dims, out)
    return out[0]


def save_animation(frames: Sequence[np.ndarray], path: str | Path, fps: int = 20) -> Path:
    """Write frames as a GIF (or MP4 when the suffix is ``.mp4`` and ffmpeg is available),
    through `f1tenth_h2h.atomic.atomic_write`: a crash leaves no half-written file, and
    the file gets the usual permissions."""
    from f1tenth_h2h.atomic import atomic_write

    path = Path(path)
    if not frames:
        raise ValueError("no frames to save")
    if path.suffix.lower() == ".mp4":
        hint = f"writing {path.name} needs imageio with an ffmpeg backend (pip install imageio imageio-ffmpeg); " \
               "save as .gif instead"
        try:
            import imageio.v2 as imageio

            data = imageio.mimwrite("<bytes>", [np.asarray(f, dtype=np.uint8) for f in frames], format="FFMPEG",
                                    fps=fps)
        except Exception as err:  # no imageio, or no ffmpeg backend for it
            raise RuntimeError(f"{hint} ({type(err).__name__}: {err})") from err

        def write(f) -> None:
            f.write(data)
    else:
        from PIL import Image

        images = [Image.fromarray(np.asarray(f, dtype=np.uint8)) for f in frames]

        def write(f) -> None:
            images[0].save(f, format="GIF", save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)
    return atomic_write(path, write)
