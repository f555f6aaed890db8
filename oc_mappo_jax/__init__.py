"""oc_mappo_jax: OC-MAPPO multi-UAV cooperative search (Wei et al., Drones 2024) in JAX."""

# the one version source: pyproject.toml, CITATION.cff and the docs site agree with it (tests/test_docs.py)
__version__ = "0.2.0"


def load_policy(path, *, member: int = 0, checkpoint: str = "last", lookahead=None, candidates: int = 0):
    """A trained policy as a jittable `policy(key, state, params) -> actions [U]`: the argmax policy
    of a run directory's member, e.g. `load_policy("pretrained/generalist")`, or with
    `lookahead="end"` that policy flown by the rollout algorithm, `lookahead="end-by-agent"` by its
    agent-by-agent form (planners/lookahead.py; training/export.py)."""
    from .training.export import load_policy as load

    return load(path, member=member, checkpoint=checkpoint, lookahead=lookahead, candidates=candidates)
