"""`oc-mappo bench hostloop`: the structure of the original MAPPO code (paper Fig. 8, the CPU
version) against the fused trainer, same machine, same run.

Host-loop trainer: the NumPy env (`reference.NumpyBatchEnv`, float32) steps `host_envs` (10)
environments on the host; the policy (the trainer's own `logits_fn` / `value_fn`, jitted, vmapped
over the envs) is called once per step; after R steps GAE (`agents.gae.gae`) and the trainer's own
jitted `learn` (the same PPO epochs, minibatches and optimiser) update the networks. R is chosen so
that an update holds as many samples as the fused trainer's (paper: 10 x 768 = 128 x 60 = 7680), so
both learn steps are the same program on the same number of samples.

Timing: the two collect halves (rollout + GAE) in turn, so the machine's load hits both alike;
the learn step, one program for both, once. Time to 0.9: both trainers run the same learning maths on the
same samples per update, so they need
the same number of updates; time to target = updates to target x time per update, and the ratio of
the two is the ratio of their update times. The number of updates (`updates_to_target`, 30) is where the paper
preset's committed learning curve (experiments/results/learning_paper_metrics.jsonl, mean of 3
seeds) first evaluates at >= 0.9.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .common import best_time, compiled, line

UPDATES_TO_TARGET = 30


def make_host_trainer(config):
    """-> (trainer, collect(rs, env, state, step0) -> (data, state), learn): the host-loop
    structure. `learn` is the trainer's own, jitted; update = learn(rs, collect(...)[0])."""
    import jax
    import jax.numpy as jnp

    from ..agents.gae import gae
    from ..agents.mappo import Transition, flatten_steps, make_trainer
    from ..env import EnvState

    trainer = make_trainer(config)
    n, r = config.num_envs, config.rollout_steps

    def as_state(tpm, pos, heading, t):
        return EnvState(tpm=tpm, off_mass=jnp.zeros(t.shape, jnp.float32), pos=pos, heading=heading, t=t,
                        target=jnp.zeros(pos.shape[:-2] + (2,), jnp.int32))

    @jax.jit
    def policy(rs, tpm, pos, heading, t, step):
        s = as_state(tpm, pos, heading, t)
        lg = jax.vmap(trainer.logits_fn, (None, 0))(rs.params.actor, s)
        a = jax.random.categorical(jax.random.fold_in(rs.key, step), lg)
        logp = jnp.take_along_axis(jax.nn.log_softmax(lg), a[..., None], -1)[..., 0]
        return a, logp, jax.vmap(trainer.value_fn, (None, 0))(rs.params.critic, s)

    @jax.jit
    def finish(rs, tr, last):
        last_value = jax.vmap(trainer.value_fn, (None, 0))(rs.params.critic, as_state(*last))
        adv, ret = gae(tr.reward, tr.value, last_value, tr.terminated | tr.truncated, rs.hparams.gamma,
                       rs.hparams.gae_lambda)
        return flatten_steps((tr, adv, ret))

    def fields(state):
        return (state["tpm"], state["pos"].astype(np.int32), state["heading"].astype(np.int32),
                state["t"].astype(np.int32))

    def collect(rs, env, state, step0):
        reset = env._reset_state
        rec, states = [], []
        for i in range(r):
            f = fields(state)
            a, logp, v = (np.asarray(x) for x in policy(rs, *f, step0 + i))  # one policy call per step
            state, reward, _ = env.step_state(state, a)
            done = state["t"] >= config.env.max_steps
            if done.any():
                state = {k: np.where(done.reshape((-1,) + (1,) * (x.ndim - 1)), reset[k], x)
                         for k, x in state.items()}
            rec.append((a, logp, v, reward.astype(np.float32), np.zeros(n, bool), done))
            states.append(f)
        tr = Transition(as_state(*(np.stack(x) for x in zip(*states))), *(np.stack(x) for x in zip(*rec)), info={})
        return jax.block_until_ready(finish(rs, tr, fields(state))), state

    return trainer, collect, jax.jit(trainer.learn)


def measure(config, *, host_envs: int = 10, updates: int = 2, updates_to_target: int = UPDATES_TO_TARGET,
            seed: int = 0) -> dict:
    """The fused trainer of `config` against the host loop on host_envs NumPy envs, at the same
    samples per update: both trainers' collect halves timed in turn, best of `updates` (so the
    machine's load hits both alike); the learn step, the same program on the same sample count in
    both, timed once. Time to 0.9 is updates_to_target x each update's time."""
    import time

    import jax

    from ..agents.mappo import make_trainer
    from ..reference import NumpyBatchEnv

    if config.batch_size % host_envs:
        raise ValueError(f"host_envs: {host_envs} must divide the samples per update {config.batch_size}")
    host_cfg = dataclasses.replace(config, num_envs=host_envs, rollout_steps=config.batch_size // host_envs)
    trainer, host_collect, _ = make_host_trainer(host_cfg)
    fused = make_trainer(config)
    rs_f = jax.jit(fused.init)(jax.random.PRNGKey(seed))
    col_f, _ = compiled(fused.collect_batch, rs_f)
    rs_f, data = jax.block_until_ready(col_f(rs_f))
    learn, _ = compiled(fused.learn, rs_f, data)
    rs_h = jax.jit(trainer.init)(jax.random.PRNGKey(seed))
    env = NumpyBatchEnv(config.env, host_envs)
    env.reset()
    state = env.reset_state()
    _, state = host_collect(rs_h, env, state, 0)  # warm-up: compiles the policy and GAE
    fused_s = host_s = float("inf")
    for k in range(updates):
        t0 = time.perf_counter()
        rs_f, data = jax.block_until_ready(col_f(rs_f))
        fused_s = min(fused_s, time.perf_counter() - t0)
        t0 = time.perf_counter()
        _, state = host_collect(rs_h, env, state, (k + 1) * host_cfg.rollout_steps)
        host_s = min(host_s, time.perf_counter() - t0)
    learn_s, _ = best_time(learn, rs_f, data, repeats=updates)
    u = updates_to_target
    fu, hu = fused_s + learn_s, host_s + learn_s
    res = {"samples_per_update": config.batch_size, "fused_envs": config.num_envs, "host_envs": host_envs,
           "fused_collect_s": fused_s, "host_collect_s": host_s, "learn_s": learn_s,
           "fused_update_s": fu, "host_update_s": hu,
           "fused_env_steps_per_s": config.batch_size / fu, "host_env_steps_per_s": config.batch_size / hu,
           "host_collect_over_fused": host_s / fused_s,
           "updates_to_target": u, "fused_time_to_target_s": u * fu, "host_time_to_target_s": u * hu,
           "time_to_target_ratio": hu / fu}
    print(f"bench hostloop: {config.batch_size} samples per update; fused {config.num_envs} envs x "
          f"{config.rollout_steps} steps, host loop {host_envs} envs x {host_cfg.rollout_steps} steps; "
          f"learn (the same in both) {learn_s:.2f} s")
    print(line("host-loop collect (rollout + GAE)", host_s, "s", "fused collect", fused_s, "s"))
    print(line("host-loop training env-steps/s", res["host_env_steps_per_s"], "st/s", "fused",
               res["fused_env_steps_per_s"], "st/s"))
    print(line(f"host-loop time to 0.9 ({u} updates)", u * hu, "s", "fused", u * fu, "s"))
    return res

