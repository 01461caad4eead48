"""Batched F1TENTH physics: single-track dynamics, LiDAR, collisions. No gym or torch here."""
