"""Episode outcomes (SPEC §4): collision, else overtake, else follow."""
from __future__ import annotations

from typing import Any

from f1tenth_h2h.sim.params import VehicleParams

CAR_LENGTH = VehicleParams().length
"""An overtake needs the ego ahead by at least one car length along the centerline."""

OUTCOMES = ("overtake", "follow", "collision", "opponent_fault")


def episode_outcome(
    *,
    gap: float,
    collision_kinds: tuple[str | None, str | None],
    opponent_fault: str | None = None,
    overtake_margin: float = CAR_LENGTH,
) -> dict[str, Any]:
    """Classify a finished episode.

    Args:
        gap: ego lead over the opponent along the centerline at the end, m
            (negative while behind).
        collision_kinds: ``"wall"``, ``"car"``, ``"diverged"`` or ``None`` for (ego, opponent).
        opponent_fault: description of an opponent failure that ended the episode.
        overtake_margin: lead that counts as an overtake (one car length).

    Returns:
        ``outcome`` (one of `OUTCOMES`), ``collision`` (bool), ``collision_kind``
        (``"car"`` if the cars touched, else the crashed car's own kind, or ``None``) and ``collided``
        (``"ego"``, ``"opponent"``, ``"both"`` or ``None``).
    """
    ego, opp = collision_kinds
    collided = {(True, False): "ego", (False, True): "opponent", (True, True): "both"}.get(
        (ego is not None, opp is not None)
    )
    kind = None
    if collided is not None:  # the cars touching is the headline, else the ego's own kind
        kind = "car" if "car" in (ego, opp) else (ego or opp)
    if opponent_fault is not None:
        outcome = "opponent_fault"
    elif collided is not None:
        outcome = "collision"
    elif gap >= overtake_margin:
        outcome = "overtake"
    else:
        outcome = "follow"
    return {
        "outcome": outcome,
        "collision": collided is not None,
        "collision_kind": kind,
        "collided": collided,
        "opponent_fault": opponent_fault,
    }
