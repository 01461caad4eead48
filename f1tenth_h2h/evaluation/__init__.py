"""Evaluation: head-to-head over scenario sets, timed trials, episodes, metrics, figures."""
from f1tenth_h2h.evaluation.episode import run_episode, trajectory_figure
from f1tenth_h2h.evaluation.head_to_head import EvaluationResult, evaluate
from f1tenth_h2h.evaluation.metrics import aggregate, write_csv
from f1tenth_h2h.evaluation.timed_trial import timed_trial

__all__ = ["EvaluationResult", "aggregate", "evaluate", "run_episode", "timed_trial", "trajectory_figure", "write_csv"]
