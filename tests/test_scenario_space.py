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


# --------------------------------------------------------------------------- the anywhere space
ANY = get_preset("anywhere")


@pytest.fixture(scope="module")
def anywhere_draws():
    keys = jax.random.split(jax.random.PRNGKey(12), 8192)
    s = jax.jit(jax.vmap(lambda k: sample_scenario(k, ANY.env, 0, "anywhere")))(keys)
    return {k: np.asarray(getattr(s, k)) for k in ("target_start", "time_since_lost", "uav_starts", "uav_headings")}


def test_anywhere_draws_in_range_and_clear_of_every_start_footprint(anywhere_draws):
    ts, starts = anywhere_draws["target_start"], anywhere_draws["uav_starts"]
    assert ts.min() == 0 and ts.max() == 31  # borders included
    counts = np.bincount(anywhere_draws["time_since_lost"], minlength=13)
    assert len(counts) == 13 and stats.chisquare(counts).pvalue > 1e-4  # uniform over 0..12
    cheb = np.abs(ts[:, None, :] - starts).max(-1)  # [N, U]
    assert (cheb > ANY.env.sensor_radius).all()  # never inside a UAV's start footprint
    # uniform over the allowed cells: the corner draws mirrored back to the paper's corner, every
    # cell outside its formation's footprints equally often
    base = np.asarray(ANY.env.uav_starts)
    corner = anywhere_draws["uav_headings"][:, 0] % 2 == 1
    r = np.where(starts[:, 0, 0] > 0, 31 - ts[:, 0], ts[:, 0])[corner]
    c = np.where(starts[:, 0, 1] > 0, 31 - ts[:, 1], ts[:, 1])[corner]
    cells = np.bincount(r * 32 + c, minlength=1024)
    rows, cols = np.divmod(np.arange(1024), 32)
    allowed = (np.maximum(np.abs(rows[:, None] - base[:, 0]), np.abs(cols[:, None] - base[:, 1])) > 1).all(-1)
    assert (cells[~allowed] == 0).all()
    assert stats.chisquare(cells[allowed]).pvalue > 1e-4


def test_anywhere_formation_is_a_corner_headed_in_or_an_edge_headed_straight_in(anywhere_draws):
    base = np.asarray(ANY.env.uav_starts)
    base_d = np.abs(base[:, None] - base[None]).max(-1)
    on_edge, alongs = [], set()
    for starts, heads in zip(anywhere_draws["uav_starts"], anywhere_draws["uav_headings"]):
        np.testing.assert_array_equal(np.abs(starts[:, None] - starts[None]).max(-1), base_d)  # the same L
        assert len(set(heads)) == 1
        delta = np.array([round(np.sin(heads[0] * np.pi / 4)), round(np.cos(heads[0] * np.pi / 4))])
        if heads[0] % 2:  # a corner, headed at the centre: one UAV on the corner cell itself
            assert any(tuple(s) in {(0, 0), (0, 31), (31, 0), (31, 31)} for s in starts)
            np.testing.assert_array_equal(np.sign(delta)[None].repeat(3, 0), np.sign(15.5 - starts))
            on_edge.append(False)
            continue
        axis = int(np.flatnonzero(delta)[0])  # headed straight in along this axis
        edge_at = 0 if delta[axis] > 0 else 31
        on = starts[:, axis] == edge_at
        assert on.sum() == 2  # the foot on the edge, the third UAV 2 cells in
        assert (np.abs(starts[~on, axis] - edge_at) == 2).all()
        alongs.add((axis, edge_at, int(starts[:, 1 - axis].min())))
        on_edge.append(True)
    assert stats.binomtest(sum(on_edge), len(on_edge)).pvalue > 1e-4  # half the draws on an edge
    assert alongs == {(a, e, c) for a in (0, 1) for e in (0, 31) for c in range(30)}  # every edge, every place


def test_anywhere_sets_are_their_recorded_draws_stratified_in_order():
    from oc_mappo_jax.scenarios import STRATA, draw_strata, load_strata, space_validation_file, stratum_of

    sets = {}
    for which, path, per in (("eval", space_eval_file("anywhere"), 64), ("validation",
                                                                          space_validation_file("anywhere"), 16)):
        obj = json.loads(path.read_text())
        drawn = draw_strata(ANY.env, "anywhere", per, obj["seed"], "get_preset('anywhere').env")
        assert {k: v for k, v in obj.items() if k != "command"} == drawn  # reproduced by its recorded seed
        assert [s["name"] for s in obj["strata"]] == [n for n, _ in STRATA]
        got = [stratum_of(e, ANY.env) for e in obj["scenarios"]]
        assert got == sorted(got) == [i for i in range(4) for _ in range(per)]  # disjoint, in the order given
        split = load_strata(path, ANY.env)
        assert [len(v) for v in split.values()] == [per] * 4
        sets[which] = {json.dumps(e, sort_keys=True) for e in obj["scenarios"]}
    e, v = (json.loads(p.read_text()) for p in (space_eval_file("anywhere"), space_validation_file("anywhere")))
    assert e["seed"] != v["seed"] and not sets["eval"] & sets["validation"]
    assert len(default_scenarios(ANY.env, 0, "anywhere")) == 256
