"""Evaluation of policies: Monte Carlo rollouts with common random numbers and exact returns
(Boularias, Kroemer & Peters 2012, section 4.1: 10^5 trials of length 50, gamma = 1)."""

from salnet.evaluation.rollout import RolloutResult, exact_expected_return, simulate

__all__ = ["RolloutResult", "exact_expected_return", "simulate"]
