"""The batched simulator: N independent worlds × 2 cars on one track.

One `Simulator.step` call reads as named stages, like Brax's pipeline:

1. check the actions,
2. ``dynamics``: sub-stepped RK4 of the single-track model with the F1TENTH command
   controller (steering delay included),
3. ``collisions``: footprints against the walls and against each other,
4. ``lidar``: one scan per car that sees the walls and the other car.

Parameters (per car, per world) live apart from the state, so domain randomisation is
a change of data, not code.
"""
from __future__ import annotations

import math
from contextlib import contextmanager
from dataclasses import dataclass, field

import numba
import numpy as np

from f1tenth_h2h.errors import SimulationError
from f1tenth_h2h.limits import SPEED_MAX, SPEED_MIN, STEER_LIMIT
from f1tenth_h2h.sim import collisions, dynamics, lidar
from f1tenth_h2h.sim.lidar import LidarConfig
from f1tenth_h2h.sim.params import LENGTH, V_MAX, V_MIN, WIDTH, VehicleParams, stack_params
from f1tenth_h2h.sim.segment_grid import SegmentGrid

N_CARS = 2
NO_COLLISION, WALL, CAR, DIVERGED = 0, 1, 2, 3
COLLISION_KINDS = {NO_COLLISION: None, WALL: "wall", CAR: "car", DIVERGED: "diverged"}
"""Codes of `StepResult.collision` and the kind names reported to users.

``diverged``: the linear-tyre model blew up (it can, as in the F1TENTH gym, e.g. when
braking hard in a turn or driving backwards, where its slip dynamics are unstable): a
state that is not finite or is beyond what the car can do (`YAW_RATE_LIMIT`, `SLIP_LIMIT`, speed
outside ``[v_min, v_max]`` by more than `SPEED_MARGIN`). The
car is put back at its last sound state, stopped, and the step counts as a crash, so
the episode ends cleanly and no absurd number reaches an observation."""

YAW_RATE_LIMIT = 20.0
"""|yaw rate| [rad/s] beyond which a state counts as diverged (over 3 turns a second).
Pure pursuit racing on Austin peaks at 9.1 rad/s; a runaway of the
linear-tyre model passes any such bound within a few steps."""
SLIP_LIMIT = math.pi
"""|slip angle β| [rad] beyond which a state counts as diverged: past π the car's
motion has turned all the way round its heading (racing peaks at 0.72 rad; a
friction-limited spin-out settles near 2.3 rad)."""
SPEED_MARGIN = 1.0
"""m/s a speed may pass ``v_min``/``v_max`` (RK4 overshoot) before it counts as diverged."""

MAX_STEER_DELAY = 1.0
"""Seconds; a longer steering delay is refused as surely a count of steps, not seconds."""

THREADED_MIN_WORLDS = 8
"""Below this many worlds a simulator runs its kernels on one numba thread (see
`SimConfig.threads`): from here on the scans and collision checks, most of a step, gain from
threads. The dynamics kernel alone needs more worlds to gain
(`f1tenth_h2h.sim.dynamics.PARALLEL_DYNAMICS_MIN_WORLDS`)."""


@dataclass(frozen=True)
class SimConfig:
    """Rates and options of a simulator.

    Args:
        control_dt: seconds between actions and scans (40 Hz by default).
        physics_dt: RK4 step; ``control_dt`` must be a whole multiple of it.
        steer_delay: steering command delay in seconds (the gym's 2 steps of 0.01 s =
            0.02 s); a whole multiple of ``physics_dt`` (``steer_delay_steps`` physics
            steps are buffered), at most `MAX_STEER_DELAY`.
        min_speed: lowest speed command in m/s; lower commands are raised to it.
            ``None``: the gym's −5 m/s (reverse) in a raw `Simulator`, 0 in the
            head-to-head envs and evaluation (`f1tenth_h2h.envs.core.RL_MIN_SPEED`),
            where reversing only drives the linear-tyre model into divergence.
        friction_limited: cap tyre forces at mu·g (default: the gym's linear tyres).
        lidar: beam layout, range, noise and dropout of the scanner.
        beam_stride: compute every ``beam_stride``-th beam only (8 → 180 of 1440 beams).
        collisions: check car–wall and car–car collisions after every control step.
        threads: numba threads for the kernels; ``None`` uses one thread below
            `THREADED_MIN_WORLDS` worlds (a parallel launch costs more than it saves
            there, and much more on a loaded machine) and, above, the numba thread
            count in force when the simulator is made (``numba.set_num_threads``).
    """

    control_dt: float = 0.025
    physics_dt: float = 0.005
    steer_delay: float = 0.02
    min_speed: float | None = None
    friction_limited: bool = False
    lidar: LidarConfig = field(default_factory=LidarConfig)
    beam_stride: int = 1
    collisions: bool = True
    threads: int | None = None

    def __post_init__(self) -> None:
        if not self.physics_dt > 0 or not self.control_dt > 0:
            raise SimulationError(
                f"control_dt and physics_dt must be positive, got {self.control_dt} and {self.physics_dt}"
            )
        ratio = self.control_dt / self.physics_dt
        if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
            raise SimulationError(
                f"control_dt ({self.control_dt}) must be a whole multiple of physics_dt ({self.physics_dt})"
            )
        delay = self.steer_delay
        if isinstance(delay, bool) or not isinstance(delay, (int, float)) or not 0 <= delay <= MAX_STEER_DELAY:
            raise SimulationError(
                f"steer_delay must be a number of seconds in [0, {MAX_STEER_DELAY}] (the gym's is 0.02), "
                f"got {delay!r}"
            )
        steps = delay / self.physics_dt
        if abs(steps - round(steps)) > 1e-6:
            raise SimulationError(
                f"steer_delay ({delay} s) must be a whole multiple of physics_dt ({self.physics_dt} s), "
                f"got {steps:.3g} physics steps"
            )
        low = self.min_speed
        if low is not None and (isinstance(low, bool) or not isinstance(low, (int, float))
                                or not SPEED_MIN <= low < SPEED_MAX):
            raise SimulationError(
                f"min_speed must be None or a speed in [{SPEED_MIN}, {SPEED_MAX}) m/s, got {low!r}"
            )
        if self.beam_stride < 1 or self.lidar.n_beams % self.beam_stride:
            raise SimulationError(
                f"beam_stride must divide n_beams={self.lidar.n_beams}, got {self.beam_stride}"
            )

    @property
    def n_substeps(self) -> int:
        """Physics steps per control step."""
        return int(round(self.control_dt / self.physics_dt))

    @property
    def steer_delay_steps(self) -> int:
        """Physics steps of steering delay: ``steer_delay / physics_dt``."""
        return int(round(self.steer_delay / self.physics_dt))

    @property
    def speed_limits(self) -> tuple[float, float]:
        """``(lowest, highest)`` speed command in m/s (``min_speed`` None: the gym's −5)."""
        return (SPEED_MIN if self.min_speed is None else float(self.min_speed), SPEED_MAX)

    @property
    def n_beams(self) -> int:
        """Beams per computed scan (after the stride)."""
        return self.lidar.n_beams // self.beam_stride

    def beam_angles(self) -> np.ndarray:
        """Body-frame angles of the computed beams, ``(n_beams,)`` rad."""
        return self.lidar.angles()[self.lidar.beam_indices(self.beam_stride)]


@dataclass
class StepResult:
    """What one control step produced (arrays are views into the simulator: copy to keep).

    Attributes:
        state: ``(N, 2, 7)`` car states ``[x, y, δ, v, ψ, r, β]``.
        scans: ``(N, 2, B)`` float32 ranges in metres.
        collision: ``(N, 2)`` int8 collision code per car (0 none, 1 wall, 2 car, 3 diverged).
        lat_acc: ``(N, 2)`` peak |lateral acceleration| in this step, m/s².
    """

    state: np.ndarray
    scans: np.ndarray
    collision: np.ndarray
    lat_acc: np.ndarray


class Simulator:
    """N worlds × 2 cars, advanced together.

    Args:
        walls: ``(M, 4)`` wall segments ``[x0, y0, x1, y1]`` (m).
        occupied: ``(H, W)`` bool occupancy grid, row 0 at ``origin_y`` (for the
            car-centre-in-wall test).
        resolution: metres per grid cell.
        origin: world ``(x, y)`` of the grid's lower-left corner.
        n_worlds: number of independent worlds.
        config: rates and options.
        params: one `VehicleParams` for all cars, an ``(ego, opponent)`` pair, or an
            ``(N, 2, P)`` array (domain randomisation).
        seed: seeds the per-world noise generators (scan noise and dropout).
    """

    def __init__(
        self,
        walls: np.ndarray,
        occupied: np.ndarray,
        resolution: float,
        origin: tuple[float, float],
        n_worlds: int = 1,
        *,
        config: SimConfig | None = None,
        params: VehicleParams | tuple | np.ndarray | None = None,
        seed: int | None = None,
    ) -> None:
        if int(n_worlds) < 1:
            raise SimulationError(f"n_worlds must be >= 1, got {n_worlds}")
        self.config = config or SimConfig()
        self.n_worlds = int(n_worlds)
        self.occupied = np.ascontiguousarray(occupied, dtype=np.bool_)
        self.resolution = float(resolution)
        self.origin = np.asarray(origin[:2], dtype=np.float64)
        # Walls oriented with occupied space on their left, so scans skip walls seen from behind.
        self.grid = SegmentGrid.build(
            np.asarray(walls, dtype=np.float64),
            reach=max(10.0, self.config.lidar.range_max),
            occupancy=(self.occupied, self.resolution, self.origin),
        )
        self.params = stack_params(params if params is not None else VehicleParams(), self.n_worlds)
        self._dims = np.ascontiguousarray(self.params[..., [LENGTH, WIDTH]])
        self._beams = self.config.lidar.beam_view(self.config.beam_stride)
        n, b = self.n_worlds, self.config.n_beams
        self.state = np.zeros((n, N_CARS, dynamics.STATE_DIM))
        self.steer_buffer = dynamics.make_steer_buffer(n, self.config.steer_delay_steps)
        self.time = np.zeros(n)
        self.peak_lat_acc = np.zeros((n, N_CARS))
        self._targets = np.zeros((n, N_CARS, 2))
        self._previous = np.zeros_like(self.state)
        self._lat_acc = np.zeros((n, N_CARS))
        self._corners = np.zeros((n, N_CARS, 4, 2))
        self._scans = np.zeros((n, N_CARS, b), dtype=np.float32)
        self._wall_hit = np.zeros((n, N_CARS), dtype=np.bool_)
        self._car_hit = np.zeros(n, dtype=np.bool_)
        self._collision = np.zeros((n, N_CARS), dtype=np.int8)
        self._rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(n)]
        # the caller's numba thread count (a worker process may have lowered it) is the most
        self._threads = self.config.threads or (numba.get_num_threads() if n >= THREADED_MIN_WORLDS else 1)

    @classmethod
    def from_track(cls, track, n_worlds: int = 1, **kwargs) -> "Simulator":
        """A simulator on a `f1tenth_h2h.track.Track` (its walls and occupancy grid)."""
        occ = track.occupancy
        return cls(track.walls, occ.occupied, occ.resolution, occ.origin, n_worlds, **kwargs)

    # ------------------------------------------------------------------ reset
    def reset(
        self,
        poses: np.ndarray,
        speeds: np.ndarray | float = 0.0,
        worlds: np.ndarray | None = None,
        seed: int | None = None,
    ) -> StepResult:
        """Place cars and zero everything else in the selected worlds.

        Args:
            poses: ``(K, 2, 3)`` ``(x, y, yaw)`` per car for the K selected worlds.
            speeds: ``(K, 2)`` initial speeds (m/s) or a scalar.
            worlds: indices of the worlds to reset (default: all, K = N).
            seed: reseed the noise generators of the reset worlds
                (world k of this call gets the k-th child of ``SeedSequence(seed)``).
        """
        idx = np.arange(self.n_worlds) if worlds is None else np.asarray(worlds, dtype=np.intp).ravel()
        poses = np.asarray(poses, dtype=np.float64)
        if poses.shape != (len(idx), N_CARS, 3) or not np.all(np.isfinite(poses)):
            raise SimulationError(
                f"poses must be finite with shape {(len(idx), N_CARS, 3)} (x, y, yaw per car), got {poses.shape}"
            )
        speeds = np.broadcast_to(np.asarray(speeds, dtype=np.float64), (len(idx), N_CARS))
        self.state[idx] = 0.0
        self.state[idx, :, dynamics.X] = poses[..., 0]
        self.state[idx, :, dynamics.Y] = poses[..., 1]
        self.state[idx, :, dynamics.YAW] = poses[..., 2]
        self.state[idx, :, dynamics.V] = speeds
        self.steer_buffer[idx] = 0.0
        self.time[idx] = 0.0
        self.peak_lat_acc[idx] = 0.0
        self._lat_acc[idx] = 0.0
        if seed is not None:
            for k, s in zip(idx, np.random.SeedSequence(seed).spawn(len(idx))):
                self._rngs[k] = np.random.default_rng(s)
        with numba_threads(self._threads):
            self._sense()
        return self._result()

    # ------------------------------------------------------------------- step
    def step(self, actions: np.ndarray) -> StepResult:
        """Advance every world by one control step.

        Args:
            actions: ``(N, 2, 2)`` ``(steer [rad], speed [m/s])`` per car; clipped to
                steer ±0.4189 and speed ``config.speed_limits`` (default [-5, 17.9]).
        """
        self._check_actions(actions)
        np.clip(actions[..., 0], -STEER_LIMIT, STEER_LIMIT, out=self._targets[..., 0])
        np.clip(actions[..., 1], *self.config.speed_limits, out=self._targets[..., 1])
        cfg = self.config
        self._previous[:] = self.state
        with numba_threads(self._threads):
            dynamics.step_worlds(
                self.state, self._targets, self.params, self.steer_buffer, cfg.steer_delay_steps,
                cfg.physics_dt, cfg.n_substeps, cfg.friction_limited, self._lat_acc,
            )
            diverged = self._recover_diverged()
            self._sense()
        if diverged is not None:
            self._collision[diverged] = DIVERGED
        np.maximum(self.peak_lat_acc, self._lat_acc, out=self.peak_lat_acc)
        self.time += cfg.control_dt
        return self._result()

    def diverged(self) -> np.ndarray:
        """``(N, 2)`` bool: cars whose state is not finite or beyond the car's bounds
        (`YAW_RATE_LIMIT`, `SLIP_LIMIT`, speed past its limits by `SPEED_MARGIN`)."""
        s = self.state
        v = s[..., dynamics.V]
        with np.errstate(invalid="ignore"):
            bad = ~np.isfinite(s).all(axis=2)
            bad |= ~(np.abs(s[..., dynamics.YAW_RATE]) <= YAW_RATE_LIMIT)
            bad |= ~(np.abs(s[..., dynamics.BETA]) <= SLIP_LIMIT)
            bad |= ~(v <= self.params[..., V_MAX] + SPEED_MARGIN)
            bad |= ~(v >= self.params[..., V_MIN] - SPEED_MARGIN)
        return bad

    def _recover_diverged(self) -> np.ndarray | None:
        """Diverged cars (`diverged`): restore their last state, stopped."""
        bad = self.diverged()
        if not bad.any():
            return None
        self.state[bad] = self._previous[bad]
        self.state[bad, dynamics.V] = 0.0
        self.state[bad, dynamics.YAW_RATE] = 0.0
        self.state[bad, dynamics.BETA] = 0.0
        self._lat_acc[bad] = 0.0
        return bad

    def _check_actions(self, actions: np.ndarray) -> None:
        shape = (self.n_worlds, N_CARS, 2)
        if not isinstance(actions, np.ndarray) or actions.shape != shape:
            got = getattr(actions, "shape", type(actions).__name__)
            raise SimulationError(f"actions must be an array of shape {shape} (steer, speed per car), got {got}")
        if not np.all(np.isfinite(actions)):
            w, c, k = np.argwhere(~np.isfinite(actions))[0]
            what = ("steer", "speed")[k]
            raise SimulationError(f"non-finite action: world {w}, car {c}, {what} = {actions[w, c, k]}")

    # ---------------------------------------------------------------- sensing
    def _sense(self) -> None:
        """Collisions and scans for the current state."""
        poses = np.ascontiguousarray(self.state[..., [dynamics.X, dynamics.Y, dynamics.YAW]])
        collisions.car_corners(poses, self._dims, self._corners)
        cfg = self.config
        if not cfg.collisions:
            self._collision[:] = NO_COLLISION
        else:
            collisions.wall_collisions(
                poses, self._corners, self.grid, self.occupied, self.resolution, self.origin, self._wall_hit
            )
            collisions.car_overlap(self._corners, self._car_hit)
            self._collision[:] = np.where(self._wall_hit, WALL, NO_COLLISION)
            self._collision[self._car_hit & ~self._wall_hit[:, 0], 0] = CAR
            self._collision[self._car_hit & ~self._wall_hit[:, 1], 1] = CAR
        lidar.scan_worlds(poses, self._corners, self.grid, self._beams, cfg.lidar.range_max, self._scans)
        if cfg.lidar.noise_std > 0 or cfg.lidar.dropout > 0:
            self._add_scan_noise()

    def _add_scan_noise(self) -> None:
        """Gaussian range noise and beam dropout (range → max), seeded per world."""
        lid = self.config.lidar
        for k, rng in enumerate(self._rngs):
            scan = self._scans[k]
            if lid.noise_std > 0:
                scan += rng.normal(0.0, lid.noise_std, scan.shape).astype(np.float32)
            if lid.dropout > 0:
                scan[rng.random(scan.shape) < lid.dropout] = lid.range_max
            np.clip(scan, 0.0, lid.range_max, out=scan)

    def _result(self) -> StepResult:
        return StepResult(self.state, self._scans, self._collision, self._lat_acc)

    def scan(self) -> np.ndarray:
        """The latest ``(N, 2, B)`` scans."""
        return self._scans


@contextmanager
def numba_threads(n: int):
    """Run numba kernels on ``n`` threads inside the block."""
    previous = numba.get_num_threads()
    if n == previous:
        yield
        return
    numba.set_num_threads(n)
    try:
        yield
    finally:
        numba.set_num_threads(previous)
