"""Planners that are not learned: the paper's GA baseline (offline, one scenario) and classic
closed-loop policies (random, lawnmower, greedy) with one interface, and the beam search over joint
actions (an offline plan per scenario, the best-known-plan yardstick)."""

from .beam import beam_search, beam_search_batch
from .classic import POLICIES, get_policy, run_policy
from .ga import GAConfig, GAResult, ga_env_steps, make_fitness, make_ga

__all__ = [
    "GAConfig",
    "GAResult",
    "POLICIES",
    "beam_search",
    "beam_search_batch",
    "ga_env_steps",
    "get_policy",
    "make_fitness",
    "make_ga",
    "run_policy",
]
