"""EnvParams validation: every invalid value raises ValueError naming its field; presets and
to_dict/from_dict round trips."""

import json

import numpy as np
import pytest

from oc_mappo_jax.env import PRESETS, EnvParams, validate

from random_scenarios import random_scenario, random_static, stack_params

# (field(s) the message must name, keyword overrides of the default "paper" scenario)
INVALID = [
    # shapes and sizes
    ("height", dict(height=0)),
    ("height", dict(height=32.5)),
    ("height", dict(height="32")),
    ("height", dict(height=True)),
    ("width", dict(width=-3)),
    ("width", dict(width=16.0)),
    ("num_uavs", dict(num_uavs=0, uav_starts=(), uav_headings=())),
    ("max_steps", dict(max_steps=0)),
    ("sensor_radius", dict(sensor_radius=-1)),
    ("sensor_radius", dict(sensor_radius=1.5)),
    ("min_separation", dict(min_separation=-1)),
    ("turn_steps", dict(turn_steps=0)),
    ("turn_steps", dict(turn_steps=4)),
    # grid smaller than the footprint (7x7 footprint on a 5-row grid)
    (("sensor_radius", "height"), dict(height=5, width=40, sensor_radius=3, target_start=(2, 2))),
    (("sensor_radius", "width"), dict(height=40, width=2, sensor_radius=1, target_start=(2, 1),
                                      uav_starts=((0, 0), (2, 0), (4, 0)))),
    # modes
    ("bayes", dict(bayes="bayesian")),
    ("boundary", dict(boundary="wrap")),
    ("reward_mode", dict(reward_mode="dense")),
    ("tpm_init", dict(tpm_init="uniform")),
    # scenario numbers
    ("p_detect", dict(p_detect=0.0)),
    ("p_detect", dict(p_detect=-0.1)),
    ("p_detect", dict(p_detect=1.5)),
    ("p_detect", dict(p_detect=float("nan"))),
    ("p_detect", dict(p_detect="high")),
    ("separation_penalty", dict(separation_penalty=-1.0)),
    ("reward_scale", dict(reward_scale=0.0)),
    ("init_sigma", dict(init_sigma=0.0)),
    ("time_since_lost", dict(time_since_lost=-1)),
    ("time_since_lost", dict(time_since_lost=1.5)),
    # the target
    ("target_start", dict(target_start=(32, 0))),
    ("target_start", dict(target_start=(0, -1))),
    ("target_start", dict(target_start=(1.5, 2))),
    ("target_start", dict(target_start=(1, 2, 3))),
    # the UAVs
    ("uav_starts", dict(uav_starts=((0, 0), (0, 2), (40, 0)))),
    ("uav_starts", dict(uav_starts=((0, 0), (0, 2), (2, -1)))),
    ("uav_starts", dict(uav_starts=((0, 0), (0, 2)))),  # 2 starts for 3 UAVs
    ("uav_starts", dict(uav_starts=((0, 0), (0, 2), (2, 0), (4, 4)))),
    ("uav_starts", dict(uav_starts=((0, 0), (0, 1), (2, 0)))),  # Chebyshev 1 < min_separation 2
    ("uav_starts", dict(uav_starts=((0, 0), (0, 2), (2, 0.5)))),
    ("uav_starts", dict(uav_starts=((0, 0), (0, 2), (0, 0)), min_separation=0, num_uavs=4,
                        uav_headings=(1, 1, 1, 1))),
    ("uav_headings", dict(uav_headings=(1, 1))),
    ("uav_headings", dict(uav_headings=(1, 1, 1, 1))),
    ("uav_headings", dict(uav_headings=(1, 1, 8))),
    ("uav_headings", dict(uav_headings=(1, -1, 1))),
    ("uav_headings", dict(uav_headings=(1, 1, 0.5))),
]


@pytest.mark.parametrize("fields,kw", INVALID, ids=[f"{f}-{sorted(k.items())}" for f, k in INVALID])
def test_invalid_value_raises_naming_field(fields, kw):
    fields = (fields,) if isinstance(fields, str) else fields
    with pytest.raises(ValueError) as e:
        EnvParams(**kw)
    assert any(f in str(e.value) for f in fields), f"{kw}: {e.value}"


def test_valid_edge_values():
    EnvParams(p_detect=1.0)  # (0, 1] includes 1
    EnvParams(time_since_lost=0, separation_penalty=0.0)
    EnvParams(height=3, width=3, num_uavs=1, sensor_radius=1, target_start=(2, 2),
              uav_starts=((0, 0),), uav_headings=(7,))  # footprint exactly the grid
    EnvParams(uav_starts=((0, 0), (0, 1), (1, 0)), min_separation=1)


def test_separation_zero_allows_shared_cells():
    EnvParams(uav_starts=((0, 0), (0, 0), (0, 0)), min_separation=0)


def test_batched_params_validate_every_env():
    rng = np.random.default_rng(0)
    static = random_static(rng, num_uavs=2, min_separation=1)
    scen = [EnvParams(**random_scenario(rng, static)) for _ in range(3)]
    stacked = stack_params(scen)
    validate(stacked)
    assert stacked.batch_shape == (3,)
    bad = np.array(stacked.p_detect)
    bad[1] = 1.5
    with pytest.raises(ValueError, match="p_detect"):
        stacked.replace(p_detect=bad)
    bad = np.array(stacked.target_start)
    bad[2] = (static["height"], 0)
    with pytest.raises(ValueError, match="target_start"):
        stacked.replace(target_start=bad)


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_preset_validates_and_round_trips(name):
    params = PRESETS[name].env
    validate(params)
    d = params.to_dict()
    assert EnvParams.from_dict(d) == params
    assert EnvParams.from_dict(json.loads(params.to_json())) == params
    assert EnvParams.from_dict(d).to_dict() == d


def test_round_trip_random_scenarios():
    rng = np.random.default_rng(1)
    for _ in range(10):
        params = EnvParams(**random_scenario(rng, random_static(rng)))
        assert EnvParams.from_dict(json.loads(params.to_json())) == params


def test_from_dict_rejects_unknown_and_invalid():
    d = EnvParams().to_dict()
    with pytest.raises(ValueError, match="p_detct"):
        EnvParams.from_dict({**d, "p_detct": 0.5})
    with pytest.raises(ValueError, match="p_detect"):
        EnvParams.from_dict({**d, "p_detect": 0.0})


def test_non_numeric_leaf_does_not_switch_validation_off():
    """A str scenario leaf must not make EnvParams skip validation of every field.
    (params.py: __post_init__ validates only when every leaf passes _is_concrete, which is False for
    str, so EnvParams(p_detect="high", height=-5) used to be built silently.)"""
    with pytest.raises(ValueError, match="height|p_detect"):
        EnvParams(p_detect="high", height=-5)
