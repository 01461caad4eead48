"""Vehicle parameters of the single-track model, one row per car.

Parameters live beside the state as plain ``(n_worlds, 2, P)`` float64 arrays, so
domain randomisation is a change of data, not of code: the numba kernels in
`f1tenth_h2h.sim.dynamics` read row ``params[w, c]`` for car ``c`` of world ``w``.
The defaults are the F1TENTH gym's (``F110Env`` default ``params``).
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields, replace

import numpy as np

from f1tenth_h2h.limits import MU

__all__ = [
    "VehicleParams",
    "PARAM_NAMES",
    "N_PARAMS",
    "DEFAULT_RANDOMIZED",
    "stack_params",
    "randomize_params",
    "validate_param_array",
]


@dataclass(frozen=True)
class VehicleParams:
    """Physical and actuator parameters of one car (SI units).

    Attributes:
        mu: tyre–road friction coefficient.
        C_Sf, C_Sr: front / rear cornering stiffness coefficients [1/rad]
            (CommonRoad convention: lateral force = mu · C_S · F_z · slip angle).
        lf, lr: distance from the centre of gravity to the front / rear axle [m].
        h: height of the centre of gravity [m].
        m: mass [kg].
        I: yaw moment of inertia [kg m²].
        s_min, s_max: steering angle limits [rad].
        sv_min, sv_max: steering velocity limits [rad/s].
        v_switch: speed above which acceleration is power-limited [m/s].
        a_max: maximum |acceleration| [m/s²].
        v_min, v_max: speed limits [m/s] (``v_min`` < 0 is reverse).
        width, length: footprint rectangle, centred on the centre of gravity [m].
    """

    mu: float = MU
    C_Sf: float = 4.718
    C_Sr: float = 5.4562
    lf: float = 0.15875
    lr: float = 0.17145
    h: float = 0.074
    m: float = 3.74
    I: float = 0.04712  # noqa: E741 (the gym's name)
    s_min: float = -0.4189
    s_max: float = 0.4189
    sv_min: float = -3.2
    sv_max: float = 3.2
    v_switch: float = 7.319
    a_max: float = 9.51
    v_min: float = -5.0
    v_max: float = 20.0
    width: float = 0.31
    length: float = 0.58

    def __post_init__(self) -> None:
        values = asdict(self)
        for name, value in values.items():
            real = isinstance(value, (int, float, np.floating, np.integer))
            if not real or isinstance(value, bool):
                raise ValueError(f"VehicleParams.{name} must be a real number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"VehicleParams.{name} must be finite, got {value!r}")
            object.__setattr__(self, name, float(value))
        problem = _first_problem(np.array([values[n] for n in PARAM_NAMES], dtype=float)[None, :])
        if problem is not None:
            raise ValueError(f"VehicleParams: {problem[1]}")

    def to_array(self) -> np.ndarray:
        """``(P,)`` float64 in `PARAM_NAMES` order."""
        return np.array([getattr(self, n) for n in PARAM_NAMES], dtype=np.float64)

    @classmethod
    def from_array(cls, row: np.ndarray) -> "VehicleParams":
        """Inverse of `to_array` (validates)."""
        row = np.asarray(row, dtype=float)
        if row.shape != (N_PARAMS,):
            raise ValueError(f"parameter row must have shape ({N_PARAMS},), got {row.shape}")
        return cls(**{n: float(v) for n, v in zip(PARAM_NAMES, row)})

    def replace(self, **changes: float) -> "VehicleParams":
        """A copy with some fields changed (validated)."""
        return replace(self, **changes)


PARAM_NAMES: tuple[str, ...] = tuple(f.name for f in fields(VehicleParams))
"""Field names in parameter-array order."""
N_PARAMS: int = len(PARAM_NAMES)

# Column indices into (..., P) parameter arrays (used by the numba kernels).
(MU, C_SF, C_SR, LF, LR, H, MASS, INERTIA, S_MIN, S_MAX, SV_MIN, SV_MAX,
 V_SWITCH, A_MAX, V_MIN, V_MAX, WIDTH, LENGTH) = range(N_PARAMS)

_POSITIVE = ("mu", "C_Sf", "C_Sr", "lf", "lr", "m", "I", "sv_max", "v_switch", "a_max",
             "v_max", "width", "length", "s_max")
_NEGATIVE = ("s_min", "sv_min", "v_min")  # the gym's controller divides by -v_min


def _first_problem(rows: np.ndarray) -> tuple[int, str] | None:
    """First invalid row of a ``(K, P)`` array as ``(row index, message)``, else None."""
    col = {n: rows[:, i] for i, n in enumerate(PARAM_NAMES)}
    checks = [(n, col[n] > 0, "> 0") for n in _POSITIVE]
    checks += [(n, col[n] < 0, "< 0") for n in _NEGATIVE]
    checks.append(("h", col["h"] >= 0, ">= 0"))
    for name, ok, rule in checks:
        bad = np.flatnonzero(~ok)
        if bad.size:
            k = int(bad[0])
            return k, f"{name} must be {rule}, got {rows[k, PARAM_NAMES.index(name)]!r}"
    return None


def validate_param_array(params: np.ndarray, n_worlds: int | None = None) -> np.ndarray:
    """Check an ``(N, 2, P)`` parameter array; return it as C-contiguous float64.

    Raises:
        ValueError: wrong shape, non-finite entries, or a field out of range
            (the message names the field, world and car).
    """
    arr = np.ascontiguousarray(params, dtype=np.float64)
    if arr.ndim != 3 or arr.shape[1:] != (2, N_PARAMS):
        raise ValueError(f"params array must have shape (n_worlds, 2, {N_PARAMS}), got {arr.shape}")
    if n_worlds is not None and arr.shape[0] != n_worlds:
        raise ValueError(f"params array has {arr.shape[0]} worlds, expected n_worlds={n_worlds}")
    flat = arr.reshape(-1, N_PARAMS)
    finite = np.isfinite(flat)
    if not finite.all():
        k, j = np.argwhere(~finite)[0]
        raise ValueError(
            f"params[{k // 2}, {k % 2}] field {PARAM_NAMES[j]} is not finite: {flat[k, j]}")
    problem = _first_problem(flat)
    if problem is not None:
        k, msg = problem
        raise ValueError(f"params[{k // 2}, {k % 2}]: {msg}")
    return arr


def stack_params(
    params: VehicleParams | tuple[VehicleParams, VehicleParams] | list | np.ndarray,
    n_worlds: int,
) -> np.ndarray:
    """Per-car ``(n_worlds, 2, P)`` float64 array (a fresh copy the caller owns).

    Args:
        params: one `VehicleParams` for both cars of every world, an
            ``(ego, opponent)`` pair, or an ``(n_worlds, 2, P)`` array (validated).
        n_worlds: number of worlds N (>= 1).
    """
    if not isinstance(n_worlds, (int, np.integer)) or n_worlds < 1:
        raise ValueError(f"n_worlds must be a positive int, got {n_worlds!r}")
    if isinstance(params, VehicleParams):
        row = params.to_array()
        return np.broadcast_to(row, (n_worlds, 2, N_PARAMS)).copy()
    if isinstance(params, (tuple, list)):
        if len(params) != 2 or not all(isinstance(p, VehicleParams) for p in params):
            raise ValueError("params pair must be (ego: VehicleParams, opponent: VehicleParams)")
        pair = np.stack([params[0].to_array(), params[1].to_array()])
        return np.broadcast_to(pair, (n_worlds, 2, N_PARAMS)).copy()
    if isinstance(params, np.ndarray):
        return validate_param_array(params, n_worlds).copy()
    raise ValueError(
        "params must be a VehicleParams, an (ego, opponent) pair of them, or an "
        f"(n_worlds, 2, {N_PARAMS}) array; got {type(params).__name__}"
    )


DEFAULT_RANDOMIZED: tuple[str, ...] = ("mu", "C_Sf", "C_Sr", "m", "I", "a_max")
"""Fields `randomize_params` perturbs when ``scale`` is a single number."""


def randomize_params(
    rng: np.random.Generator,
    n_worlds: int,
    scale: float | Mapping[str, float] = 0.1,
    base: VehicleParams | None = None,
) -> np.ndarray:
    """Domain randomisation: ``(n_worlds, 2, P)`` with each car's fields drawn independently.

    Each randomised field is ``base · U(1 - s, 1 + s)``. A float ``scale`` applies
    ``s = scale`` to `DEFAULT_RANDOMIZED` (friction, tyre stiffness, mass, inertia,
    a_max); a mapping ``{field: s}`` chooses the fields. Geometry and actuator limits
    stay unchanged unless named. ``0 <= s < 1``.
    """
    base = base if base is not None else VehicleParams()
    if isinstance(scale, Mapping):
        spread = dict(scale)
    else:
        spread = {n: scale for n in DEFAULT_RANDOMIZED}
    for name, s in spread.items():
        if name not in PARAM_NAMES:
            raise ValueError(f"randomize_params: unknown field {name!r}; "
                             f"valid fields: {', '.join(PARAM_NAMES)}")
        if not (isinstance(s, (int, float)) and 0.0 <= s < 1.0):
            raise ValueError(f"randomize_params: scale for {name!r} must be in [0, 1), got {s!r}")
    out = stack_params(base, n_worlds)
    for name in PARAM_NAMES:  # fixed order, so a seed gives the same draw whatever the dict order
        if name in spread:
            s = float(spread[name])
            out[..., PARAM_NAMES.index(name)] *= rng.uniform(1.0 - s, 1.0 + s, size=(n_worlds, 2))
    return validate_param_array(out)
