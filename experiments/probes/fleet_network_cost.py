"""Today's networks (TrainConfig.network "fixed") against the fleet networks ("fleet") on one preset,
side by side in one process, each timing interleaved and the best of --repeats kept: the actor's
forward pass over one rollout step's environments, the actor loss's forward + backward on one
minibatch, the critic's, and with --update one whole PPO update (env-steps/s) of the trainer.

    python experiments/probes/fleet_network_cost.py --preset paper --repeats 20 --update
"""

from __future__ import annotations

import argparse
import time


def timed(fn, args) -> float:
    import jax

    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    return time.perf_counter() - t0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--preset", default="paper", help="the preset whose training config is timed (default: paper)")
    p.add_argument("--repeats", type=int, default=20, help="interleaved rounds, the best of each kept")
    p.add_argument("--update", action="store_true", help="also time one whole update of each trainer")
    p.add_argument("--json", default=None, help="write the figures here")
    args = p.parse_args(argv)

    import jax
    import jax.numpy as jnp

    from oc_mappo_jax.agents.config import HParams, default_config
    from oc_mappo_jax.agents.mappo import Transition, make_trainer

    nets = ("fixed", "fleet")
    fns, inputs = {}, {}
    for net in nets:
        config = default_config(args.preset, network=net)
        tr = make_trainer(config)
        ls = jax.jit(tr.init)(jax.random.PRNGKey(0))
        n, mb = config.num_envs, config.batch_size // config.num_minibatches
        states = ls.env_state
        batch_states = jax.tree.map(lambda x: x[jnp.arange(mb) % n], states)
        u = config.env.num_uavs
        traj = Transition(batch_states, jnp.zeros((mb, u), jnp.int32), jnp.full((mb, u), -1.1), jnp.zeros(mb),
                          jnp.zeros(mb), jnp.zeros(mb, bool), jnp.zeros(mb, bool), {})
        adv, hp = jnp.linspace(-1, 1, mb), HParams.from_config(config)
        fns[net] = {
            "actor_forward": jax.jit(jax.vmap(tr.logits_fn, (None, 0))),
            # (tr and hp bound now: a lambda reads loop variables when called)
            "actor_fwd_bwd": jax.jit(jax.grad(lambda a, t, x, tr=tr, hp=hp: tr.loss_actor(a, t, x, hp)[0])),
            "critic_fwd_bwd": jax.jit(jax.grad(lambda c, t, x, tr=tr, hp=hp: tr.loss_critic(c, t, x, hp))),
        }
        inputs[net] = {"actor_forward": (ls.params.actor, states), "actor_fwd_bwd": (ls.params.actor, traj, adv),
                       "critic_fwd_bwd": (ls.params.critic, traj, adv)}
        if args.update:
            fns[net]["update"] = jax.jit(tr.update)
            inputs[net]["update"] = (ls,)
        print(f"{net}: {n} envs, minibatch {mb}, actor params "
              f"{sum(x.size for x in jax.tree.leaves(ls.params.actor)):,}, critic params "
              f"{sum(x.size for x in jax.tree.leaves(ls.params.critic)):,}", flush=True)
    for net in nets:  # compiled and warm before any timing
        compile_s = {k: timed(fns[net][k], inputs[net][k]) for k in fns[net]}
        print(f"{net}: first calls (compiling) " + ", ".join(f"{k} {s:.1f} s" for k, s in compile_s.items()),
              flush=True)
    best = {net: {k: float("inf") for k in fns[net]} for net in nets}
    for r in range(args.repeats):
        for k in fns["fixed"]:
            if k == "update" and r >= max(2, args.repeats // 5):
                continue  # an update is seconds: a few rounds of it
            for net in nets:
                best[net][k] = min(best[net][k], timed(fns[net][k], inputs[net][k]))
    config = default_config(args.preset)
    out = {"preset": args.preset, "repeats": args.repeats, "best_s": best,
           "fleet_over_fixed": {k: best["fleet"][k] / best["fixed"][k] for k in best["fixed"]}}
    if args.update:
        out["env_steps_per_s"] = {net: config.batch_size / best[net]["update"] for net in nets}
    for k, ratio in out["fleet_over_fixed"].items():
        print(f"{k:15s} fixed {best['fixed'][k] * 1e3:9.2f} ms  fleet {best['fleet'][k] * 1e3:9.2f} ms  "
              f"fleet / fixed {ratio:.3f}")
    if args.json:
        from oc_mappo_jax.files import write_results

        write_results(args.json, out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
