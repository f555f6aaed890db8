"""The generalist scenario space: its sampler against probability theory, its formation corners,
the committed evaluation set, and the reset of a traced time since lost against the reference."""

import json

import jax
import numpy as np
import pytest
from scipy import stats

from oc_mappo_jax.agents.config import default_config
from oc_mappo_jax.env import EnvParams, get_preset, initial_tpm, sample_scenario
from oc_mappo_jax.scenarios import default_scenarios, draw_scenarios, space_eval_file, stack
from oc_mappo_jax.reference import np_reset

GEN = get_preset("generalist")
N = 16384


@pytest.fixture(scope="module")
def draws():
    keys = jax.random.split(jax.random.PRNGKey(11), N)
    f = jax.jit(jax.vmap(lambda k: sample_scenario(k, GEN.env, 0, "generalist")))
    s = f(keys)
    return {k: np.asarray(getattr(s, k)) for k in ("target_start", "time_since_lost", "uav_starts", "uav_headings")}


def test_draws_are_uniform_over_the_space(draws):
    """Chi-square goodness of fit of each drawn coordinate against the uniform law it should have
    (rows and columns 4..27, time since lost 0..6, corner 0..3); p < 1e-4 would be a wrong law, not
    chance (and the seed is fixed, so the test is deterministic)."""
    ts = draws["target_start"]
    assert ts.min() == 4 and ts.max() == 27  # at least 4 cells from every border of the 32 x 32 grid
    corner = (draws["uav_starts"][:, 0, 1] > 0) + 2 * (draws["uav_starts"][:, 0, 0] > 0)
    for what, values, k in (("row", ts[:, 0] - 4, 24), ("col", ts[:, 1] - 4, 24),
                            ("time since lost", draws["time_since_lost"], 7), ("corner", corner, 4)):
        counts = np.bincount(values, minlength=k)
        assert len(counts) == k, what
        assert stats.chisquare(counts).pvalue > 1e-4, (what, counts)
    # row and column drawn independently: the 24 x 24 table of target cells is uniform too
    cells = np.bincount((ts[:, 0] - 4) * 24 + ts[:, 1] - 4, minlength=576)
    assert stats.chisquare(cells).pvalue > 1e-4


def test_formation_mirrored_into_each_corner(draws):
    """Every corner holds the paper's formation mirrored: the same pairwise distances, every UAV
    headed toward the grid's centre, and the lower-left corner is the paper's start itself."""
    base = np.asarray(GEN.env.uav_starts)
    seen = set()
    for starts, heads in zip(draws["uav_starts"][:512], draws["uav_headings"][:512]):
        d = np.abs(starts[:, None] - starts[None]).max(-1)
        np.testing.assert_array_equal(d, np.abs(base[:, None] - base[None]).max(-1))
        delta = np.array([[round(np.sin(k * np.pi / 4)), round(np.cos(k * np.pi / 4))] for k in heads])
        np.testing.assert_array_equal(np.sign(delta), np.sign(15.5 - starts))  # inward on both axes
        seen.add(tuple(starts[0]))
        if tuple(starts[0]) == (0, 0):
            np.testing.assert_array_equal(starts, base)
            np.testing.assert_array_equal(heads, GEN.env.uav_headings)
    assert seen == {(0, 0), (0, 31), (31, 0), (31, 31)}


def test_committed_eval_set_is_the_samplers_draw():
    path = space_eval_file("generalist")
    assert json.loads(path.read_text()) == draw_scenarios(GEN.env, "generalist", 256, 2024)
    scen = default_scenarios(GEN.env, 0, "generalist")
    assert len(scen) == 256 and all(s.height == s.width == 32 for s in scen)


def test_traced_time_since_lost_matches_reference():
    """A batch of resets whose time since lost differs per env (a traced loop bound under vmap)
    gives each env the reference's map."""
    tsl = np.array([0, 3, 6, 1])
    ps = [GEN.env.replace(target_start=(4, 27), time_since_lost=int(n)) for n in tsl]
    tpm, _ = jax.jit(jax.vmap(initial_tpm))(stack(ps))
    for i, p in enumerate(ps):
        np.testing.assert_allclose(tpm[i], np_reset(p)["tpm"], rtol=1e-5, atol=1e-7)


def test_generalist_config_and_bad_spread():
    c = default_config("generalist")
    assert c.scenario_space == "generalist" and c.target_spread == 0
    with pytest.raises(ValueError, match="target_spread"):
        default_config("generalist", target_spread=3)
    with pytest.raises(ValueError, match="TrainConfig.scenario_space"):
        default_config("generalist", scenario_space="nowhere")
    with pytest.raises(ValueError, match="EnvParams.height"):
        sample_scenario(jax.random.PRNGKey(0), EnvParams(height=8, width=8, target_start=(3, 3)), 0, "generalist")
