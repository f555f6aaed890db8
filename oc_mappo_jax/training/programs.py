"""What a training run compiles: the algorithm (MAPPO or D3QN) behind one interface, the members
(settings x seeds) of a run, the initial state on the device mesh, and the cache (ProgramCache) that
keeps the compiled programs of a config for the next run of it in this process."""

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
from ..scenarios import selection_scenarios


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
        return Algorithm(init_seeds=tr.init_seeds, update=tr.update, logits_fn=tr.logits_fn,
                         policy_params=lambda s: s.params.actor, sampled_eval=True, extra={},
                         per_env=PER_ENV_FIELDS).with_maker()
    from ..agents.d3qn import D3QNConfig, make_d3qn

    extra = extra or {}
    dq = D3QNConfig.from_dict(extra["d3qn"]) if "d3qn" in extra else D3QNConfig()
    agent = make_d3qn(config, dq)
    def init_seeds(keys, hparams=None):
        if hparams is not None:
            raise ValueError("hparams: D3QN has no batched settings; sweep MAPPO runs")
        return agent.init_seeds(keys)

    return Algorithm(init_seeds=init_seeds, update=agent.update, logits_fn=agent.logits_fn,
                     policy_params=lambda s: s.params, sampled_eval=False, extra={"d3qn": dq.to_dict()}).with_maker()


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
    programs (Programs.made)."""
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
    """What train_run compiles for one config: its algorithm, the quick evaluation the best policy
    is kept by (on scenarios.selection_scenarios: the space's validation set where it has one), the
    device mesh, and the compiled programs, filled in as the loop makes them."""

    algo: Algorithm
    quick_eval: Callable
    mesh: object
    made: dict  # (members, no hparams) -> (jitted creation of the initial state, its shardings)
    blocks: dict  # (n updates, members, no hparams) -> compiled block


# fields the programs do not depend on (the loop reads them; num_updates only shapes the schedule)
NOT_COMPILED = ("log_every", "eval_envs", "eval_walks", "num_seeds")


class ProgramCache:
    """The Programs of the `keep` latest configs run in this process, for the next run of the same
    config (a sweep's batches, a figure script's runs, a resume, the tests): tracing and compiling
    again costs seconds each time, and the traced functions of every run would stay in JAX's caches.
    A config that drops out takes its programs (and its policy maker's evaluators) with it. Keyed on
    the compiled fields of the config, the algorithm's extra settings and the device count."""

    def __init__(self, keep: int = 4):
        self.keep = keep
        self._kept: collections.OrderedDict = collections.OrderedDict()

    @staticmethod
    def key(config: TrainConfig, algo: Algorithm, n_dev: int) -> tuple:
        fields = config.to_dict()
        for f in NOT_COMPILED + (() if config.anneal_lr else ("num_updates",)):
            fields.pop(f)
        return json.dumps(fields, sort_keys=True), json.dumps(algo.extra, sort_keys=True), n_dev

    def get(self, config: TrainConfig, algo: Algorithm, n_dev: int) -> Programs:
        """The programs of `config`, whose algorithm `algo` was just built from it: the kept ones if a
        run of the same config made them, else new ones built around `algo` (and kept)."""
        key = self.key(config, algo, n_dev)
        if key in self._kept:
            self._kept.move_to_end(key)
            return self._kept[key]
        # the best checkpoint is chosen on the validation set (the evaluation set only reports)
        scenarios, _ = selection_scenarios(config.env, config.target_spread, config.scenario_space,
                                           config.train_cells)
        self._kept[key] = Programs(algo, make_quick_eval(algo.make_policy, scenarios), sharding.make_mesh(n_dev),
                                   {}, {})
        while len(self._kept) > self.keep:
            self._kept.popitem(last=False)
        return self._kept[key]

    def latest(self) -> Programs | None:
        """The programs most recently built or found, or None when nothing is kept."""
        return next(reversed(self._kept.values()), None)


# the cache train_run and load_run use (a test that swaps build_algorithm swaps this for an empty one)
PROGRAMS = ProgramCache()


@jax.jit
def keep_best(new, old, better):
    """Per member (leading axis), the new policy params where `better`, else the old: module level,
    so every run of the same shapes finds it compiled."""
    return jax.tree.map(lambda a, b: jax.numpy.where(better.reshape((-1,) + (1,) * (a.ndim - 1)), a, b), new, old)
