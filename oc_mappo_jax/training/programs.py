"""What a training run compiles: the algorithm (MAPPO or D3QN) behind one interface, the members
(settings x seeds) of a run, the initial state on the device mesh, and the cache that keeps the
compiled programs of a config for the next run of it in this process."""

from __future__ import annotations

import collections
import json
from typing import Callable, NamedTuple

import jax
import numpy as np

from . import sharding
from ..agents.config import HParams, TrainConfig
from ..agents.mappo import PER_ENV_FIELDS, make_trainer
from ..evaluate import ActorMaker, make_quick_eval
from ..scenarios import default_scenarios


class Algorithm(NamedTuple):
    """What the experiment loop needs of a trainer, whichever algorithm it is."""

    init_seeds: Callable  # (keys [M], hparams [M] or None) -> state [M]
    update: Callable  # state -> (state, metrics): one update, one seed
    logits_fn: Callable  # (policy params, env state) -> masked logits / Q-values [U, 3]
    policy_params: Callable  # state -> the params logits_fn reads
    sampled_eval: bool  # also evaluate the sampled (softmax) policy
    extra: dict  # algorithm-specific config, stored in config.json
    per_env: tuple = ()  # state fields with an environment axis (split over devices); () = one device only
    make_policy: ActorMaker | None = None  # logits_fn as a policy maker, owning its compiled evaluator

    def with_maker(self) -> "Algorithm":
        return self._replace(make_policy=ActorMaker(self.logits_fn))


def build_algorithm(config: TrainConfig, extra: dict | None = None) -> Algorithm:
    """MAPPO or D3QN for `config.algo`; `extra` is config.json's algorithm-specific part."""
    if config.algo == "mappo":
        tr = make_trainer(config)
        return Algorithm(tr.init_seeds, tr.update, tr.logits_fn, lambda s: s.params.actor, True, {},
                         PER_ENV_FIELDS).with_maker()
    from ..agents.d3qn import D3QNConfig, make_d3qn

    extra = extra or {}
    dq = D3QNConfig.from_dict(extra["d3qn"]) if "d3qn" in extra else D3QNConfig()
    agent = make_d3qn(config, dq)
    def init_seeds(keys, hparams=None):
        if hparams is not None:
            raise ValueError("hparams: D3QN has no batched settings; sweep MAPPO runs")
        return agent.init_seeds(keys)

    return Algorithm(init_seeds, agent.update, agent.logits_fn, lambda s: s.params, False,
                     {"d3qn": dq.to_dict()}).with_maker()


def members(config: TrainConfig, seed: int, hparams: list[dict] | None):
    """-> (keys [M], HParams [M] or None, labels): setting-major, every setting on the same seeds."""
    keys = jax.random.split(jax.random.PRNGKey(seed), config.num_seeds)
    if not hparams:
        return keys, None, [{"seed_index": s} for s in range(config.num_seeds)]
    per = [HParams.from_config(config, **h) for h in hparams]
    batch = jax.tree.map(lambda *x: np.repeat(np.stack(x), config.num_seeds, axis=0), *per)
    keys = jax.numpy.tile(keys, (len(hparams), 1))
    labels = [{"setting": k, "seed_index": s} for k in range(len(hparams)) for s in range(config.num_seeds)]
    return keys, batch, labels


def over_members(how: str, fn: Callable) -> Callable:
    """fn on one member's state -> fn on the states of all members (leading axis): "map" runs them
    one after another (each member's numbers as if it ran alone), "vmap" as one batch."""
    if how == "vmap":
        return jax.vmap(fn)
    return lambda states: jax.lax.map(fn, states)


def initial_state(algo: Algorithm, keys, hp, mesh, made=None):
    """The checkpointed tree: the runner states and, per member, the best evaluated policy so far,
    created in place on the mesh (split per sharding.state_shardings) -> ((rs, best), their
    shardings). made: a dict to keep that compiled creation in, for the next run of the same
    programs (see programs_for)."""
    m = keys.shape[0]
    host = {"eval": np.full(m, -np.inf, np.float32), "update": np.zeros(m, np.int32)}
    made = {} if made is None else made
    if (m, hp is None) not in made:
        def make(keys, hp):
            rs = algo.init_seeds(keys, hp)
            return rs, algo.policy_params(rs)

        shard = sharding.state_shardings(mesh, jax.eval_shape(make, keys, hp), algo.per_env)
        made[m, hp is None] = jax.jit(make, out_shardings=shard), shard
    fn, shard = made[m, hp is None]
    rs, params = fn(keys, hp)
    return (rs, {"params": params, **host}), shard[0]


class Programs(NamedTuple):
    """What train_run compiles for one config, kept for the next run of the same config in this
    process (a sweep's batches, a figure script's runs, a resume, the tests): tracing and compiling
    it again costs seconds each time, and the traced functions of every run would stay in JAX's
    caches. Keyed on the config, the algorithm's extra settings, the device count and the
    build_algorithm function itself (a test that swaps it gets programs of its own)."""

    algo: Algorithm
    quick_eval: Callable
    mesh: object
    made: dict  # (members, no hparams) -> (jitted creation of the initial state, its shardings)
    blocks: dict  # (n updates, members, no hparams) -> compiled block


# fields the programs do not depend on (the loop reads them; num_updates only shapes the schedule)
_NOT_COMPILED = ("log_every", "eval_envs", "eval_walks", "num_seeds")
_PROGRAMS: collections.OrderedDict = collections.OrderedDict()
_KEEP_PROGRAMS = 4


def programs_for(config: TrainConfig, algo: Algorithm, n_dev: int) -> Programs:
    """The programs of `config`, whose algorithm `algo` was just built from it: the kept ones if a
    run of the same config made them, else built around `algo` and kept (the 4 latest configs)."""
    fields = config.to_dict()
    for f in _NOT_COMPILED + (() if config.anneal_lr else ("num_updates",)):
        fields.pop(f)
    key = (build_algorithm, json.dumps(fields, sort_keys=True), json.dumps(algo.extra, sort_keys=True), n_dev)
    if key in _PROGRAMS:
        _PROGRAMS.move_to_end(key)
        return _PROGRAMS[key]
    quick_eval = make_quick_eval(algo.make_policy, default_scenarios(config.env, config.target_spread,
                                                                         config.scenario_space))
    _PROGRAMS[key] = Programs(algo, quick_eval, sharding.make_mesh(n_dev), {}, {})
    while len(_PROGRAMS) > _KEEP_PROGRAMS:
        _PROGRAMS.popitem(last=False)
    return _PROGRAMS[key]


@jax.jit
def keep_best(new, old, better):
    """Per member (leading axis), the new policy params where `better`, else the old: module level,
    so every run of the same shapes finds it compiled."""
    return jax.tree.map(lambda a, b: jax.numpy.where(better.reshape((-1,) + (1,) * (a.ndim - 1)), a, b), new, old)
