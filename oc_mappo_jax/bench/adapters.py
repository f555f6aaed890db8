"""`oc-mappo bench adapters`: what the adapters cost per step against the native env, on a preset
(the adapters are built from a preset's name):

- one env, one call per step (how a NumPy / PyTorch loop or a Python JaxMARL loop steps it): the
  native jitted `step` (observations built, outputs fetched to the host) against the PettingZoo
  adapter's `step` (dicts of NumPy arrays) and the JaxMARL adapter's jitted `step`;
- a batch under vmap + scan (how JAX trainers step it): the native `step` against the JaxMARL
  adapter's (which adds the dicts, the auto-reset and the episode's detection probability).
Needs the pettingzoo and jaxmarl extras.
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np

from ..env import get_preset, reset, step
from .common import PRESET


def _per_call_us(fn, n: int) -> float:
    fn()  # compile and warm up
    t = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t) / n * 1e6


def measure(preset: str = PRESET, *, steps: int = 2000, num_envs: int = 1024, rollout: int = 60,
            seed: int = 0) -> dict:
    """`steps` calls one env at a time of each of the three; then num_envs envs under vmap for
    `rollout` steps of lax.scan, native against JaxMARL. Needs the pettingzoo and jaxmarl extras."""
    from ..adapters.jaxmarl import make
    from ..adapters.pettingzoo import parallel_env

    params = get_preset(preset).env
    u = params.num_uavs
    rng = np.random.default_rng(seed)
    acts_np = rng.integers(0, 3, (steps + 1, u)).astype(np.int32)

    # --- one env, one call per step -------------------------------------------------------------
    native_step = jax.jit(lambda k, s, a: step(k, s, a, params))
    _, s0 = reset(jax.random.PRNGKey(seed), params)
    box = {"s": s0, "i": 0, "k": jax.random.PRNGKey(seed + 1)}

    def native_once():
        k, box["k"] = jax.random.split(box["k"])
        out = native_step(k, box["s"], acts_np[box["i"] % steps])
        obs, box["s"], reward, term, trunc, info = out
        jax.device_get((obs, reward, term, trunc, info))
        box["i"] += 1

    native_us = _per_call_us(native_once, steps)

    pz = parallel_env(preset)
    pz.reset(seed=seed)
    cnt = {"i": 0}

    def pz_once():
        if not pz.agents:
            pz.reset()
        a = acts_np[cnt["i"] % steps]
        pz.step({ag: int(a[j]) for j, ag in enumerate(pz.agents)})
        cnt["i"] += 1

    pz_us = _per_call_us(pz_once, steps)

    jm = make(preset)
    jm_step = jax.jit(jm.step)
    _, js = jm.reset(jax.random.PRNGKey(seed))
    jbox = {"s": js, "i": 0, "k": jax.random.PRNGKey(seed + 1)}

    def jm_once():
        k, jbox["k"] = jax.random.split(jbox["k"])
        a = acts_np[jbox["i"] % steps]
        obs, jbox["s"], reward, done, info = jm_step(k, jbox["s"], {ag: a[j] for j, ag in enumerate(jm.agents)})
        jax.device_get((obs, reward, done, info))
        jbox["i"] += 1

    jm_us = _per_call_us(jm_once, steps)

    # --- a batch under vmap + scan ----------------------------------------------------------------
    keys = jax.random.split(jax.random.PRNGKey(seed + 2), num_envs)
    plan = jnp.asarray(rng.integers(0, 3, (rollout, num_envs, u)), jnp.int32)

    @jax.jit
    def native_batch(keys):
        _, s = jax.vmap(lambda k: reset(k, params))(keys)

        def body(s, a):
            obs, s, r, *_ = jax.vmap(lambda k, s, a: step(k, s, a, params))(keys, s, a)
            return s, r.sum() + obs.sum()  # every observation is used (nothing left for XLA to drop)

        return jax.lax.scan(body, s, plan)[1].sum()

    @jax.jit
    def jaxmarl_batch(keys):
        _, s = jax.vmap(jm.reset)(keys)

        def body(s, a):
            obs, s, r, *_ = jax.vmap(jm.step)(keys, s, {ag: a[:, j] for j, ag in enumerate(jm.agents)})
            return s, r[jm.agents[0]].sum() + sum(obs[ag].sum() for ag in jm.agents)

        return jax.lax.scan(body, s, plan)[1].sum()

    def rate(fn):
        jax.block_until_ready(fn(keys))
        best = np.inf
        for _ in range(3):
            t = time.perf_counter()
            jax.block_until_ready(fn(keys))
            best = min(best, time.perf_counter() - t)
        return num_envs * rollout / best

    native_rate, jm_rate = rate(native_batch), rate(jaxmarl_batch)
    r = {
        "preset": preset,
        "device": str(jax.devices()[0]),
        "one_env_us_per_step": {"native_step": native_us, "pettingzoo": pz_us, "jaxmarl": jm_us},
        "pettingzoo_over_native": pz_us / native_us,
        "jaxmarl_over_native": jm_us / native_us,
        "batch": {"num_envs": num_envs, "steps": rollout, "native_env_steps_per_s": native_rate,
                  "jaxmarl_env_steps_per_s": jm_rate, "jaxmarl_over_native_time": native_rate / jm_rate},
    }
    one = r["one_env_us_per_step"]
    print(f"{r['preset']} preset on {r['device']}, one env, one call per step (µs/step): native step "
          f"{one['native_step']:.0f}, PettingZoo {one['pettingzoo']:.0f} ({r['pettingzoo_over_native']:.2f}x), "
          f"JaxMARL {one['jaxmarl']:.0f} ({r['jaxmarl_over_native']:.2f}x)")
    b = r["batch"]
    print(f"vmap + scan, {b['num_envs']} envs x {b['steps']} steps: native {b['native_env_steps_per_s']:,.0f} "
          f"env-steps/s, JaxMARL {b['jaxmarl_env_steps_per_s']:,.0f} ({b['jaxmarl_over_native_time']:.2f}x the time)")
    return r
