"""Planners that are not learned: the paper's GA baseline (offline, one scenario) and classic
closed-loop policies (random, lawnmower, greedy) with one interface."""

from .classic import POLICIES, get_policy, run_policy
from .ga import GAConfig, GAResult, ga_env_steps, make_fitness, make_ga

__all__ = [
    "GAConfig",
    "GAResult",
    "POLICIES",
    "ga_env_steps",
    "get_policy",
    "make_fitness",
    "make_ga",
    "run_policy",
]
