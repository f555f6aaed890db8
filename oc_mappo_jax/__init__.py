"""oc_mappo_jax: OC-MAPPO multi-UAV cooperative search (Wei et al., Drones 2024) in JAX."""

__version__ = "0.1.0"  # the one version source: pyproject.toml reads it (tool.setuptools.dynamic)
