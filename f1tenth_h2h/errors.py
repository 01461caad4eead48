"""One small exception tree, so callers can catch everything this package raises on purpose."""
from __future__ import annotations


class F1TenthH2HError(Exception):
    """Base class of every error raised deliberately by f1tenth_h2h."""


class TrackError(F1TenthH2HError):
    """A track could not be found, read or parsed (the message names the file and field)."""


class TrackNotFoundError(TrackError):
    """No track of that name in any lookup location, and it could not be downloaded."""


class TrackFormatError(TrackError):
    """A track file exists but is malformed."""


class DownloadError(TrackError):
    """Downloading or verifying the public track archive failed."""


class SimulationError(F1TenthH2HError):
    """Bad input to the simulator (shapes, NaN actions, unknown options)."""


class ScenarioError(F1TenthH2HError):
    """A scenario or scenario-set file is invalid (the message names the field)."""


class AgentError(F1TenthH2HError):
    """An agent could not be loaded, or it returned an invalid action."""


class DatasetError(F1TenthH2HError):
    """A demonstration dataset is missing, malformed, or was made with another config."""
