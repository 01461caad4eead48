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


class EnvError(F1TenthH2HError, RuntimeError):
    """An env used out of order: ``step()`` before ``reset()`` or after the episode ended."""


class ScenarioError(F1TenthH2HError):
    """A scenario or scenario-set file is invalid (the message names the field)."""


class AgentError(F1TenthH2HError):
    """An agent could not be loaded, or it returned an invalid action."""


class DatasetError(F1TenthH2HError):
    """A demonstration dataset is missing, malformed, or was made with another config."""


class PolicyError(F1TenthH2HError):
    """A policy network or checkpoint is malformed, or of another architecture than asked for."""


class TrainingError(F1TenthH2HError):
    """A training run cannot start or resume: bad configuration, or an output folder of another run."""


class EvaluationError(F1TenthH2HError):
    """Some chunks of an evaluation raised; the others' records are kept.

    Attributes:
        result: an `EvaluationResult` of the scenarios that finished (in scenario order).
        failed: ids of the scenarios whose chunk raised, in scenario order.
        errors: one ``(scenario ids of the chunk, error text with traceback)`` per failed chunk.
    """

    def __init__(self, message: str, result: "object", failed: list[str], errors: list[tuple[list[str], str]]) -> None:
        super().__init__(message)
        self.result = result
        self.failed = failed
        self.errors = errors


class ShardError(F1TenthH2HError):
    """A shard's worker raised or died; the message names the shard and its worlds."""


class ScenarioParameterWarning(UserWarning):
    """An agent cannot honour a scenario parameter (e.g. α_opp for an opponent without
    ``speed_scale``): results broken down by that parameter are not what they say."""


class WorkerError(F1TenthH2HError):
    """A worker process died before it could report (it did not raise: it exited)."""
