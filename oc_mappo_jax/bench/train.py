"""`oc-mappo bench train`: what one PPO update of the trainer costs, against the machine's matmul rate.

Everything timed is the trainer's own code (`agents/mappo.py` `make_trainer`): its `update` and
its `learn` half, each jitted and compiled apart (compile time apart), best of `repeats` calls;
collect (rollout + GAE) is the update's time less learn's, at the sizes of the TrainConfig given
(`default_config("paper")`: 128 envs x 60 steps).
FLOPs per update come from XLA's cost analysis of the trainer's loop-free pieces, multiplied out:
    rollout: N x R x (actor forward + critic forward) + N critic forwards (the bootstrap value)
    learn:   epochs x minibatches x (actor loss fwd+bwd + critic loss fwd+bwd) on one minibatch
flops_share_of_matmul = (FLOPs per update / update time) / best f32 matmul rate of this run (taken
before and after the timed calls; the per-layer rates against the best of those and one after the
table, so a load swing never flatters a ratio).
Per layer: every Dense layer the two losses call, run alone as forward + backward at the shape it
sees in one minibatch, with its FLOPs, bytes and achieved rate; their sum against the learn step
shows how much of learning is matmul and how much everything else.
"""

from __future__ import annotations

from .common import best_time, compiled, cost, cost_of, line, matmul_rate

_DATA_INPUT_LAYERS = ("ego",)  # its input is an observation, not an activation


def _dense_layers(net, params, inputs, batch: int) -> list[tuple[str, tuple, tuple]]:
    """(path, rows x in, in x out) of every nn.Dense that net.apply(params, *inputs) calls, with
    rows scaled by the vmapped batch."""
    import flax.linen as nn
    import numpy as np

    seen = []

    def spy(next_fun, args_, kwargs, context):
        if isinstance(context.module, nn.Dense) and context.method_name == "__call__":
            x = args_[0]
            rows = batch * int(np.prod(x.shape[:-1]))
            seen.append(("/".join(context.module.path), (rows, x.shape[-1]), (x.shape[-1], context.module.features)))
        return next_fun(*args_, **kwargs)

    with nn.intercept_methods(spy):
        net.apply(params, *inputs)
    return seen


def layer_table(config, rs, repeats: int) -> list[dict]:
    """Each Dense of the actor and the critic alone, forward + backward at one minibatch's shape."""
    import jax
    import jax.numpy as jnp

    from ..agents.mappo import network_inputs, networks

    actor, critic = networks(config)
    actor_inputs, critic_input = network_inputs(config)
    s = jax.tree.map(lambda x: x[0], rs.env_state)
    mb = config.batch_size // config.num_minibatches
    layers = (_dense_layers(actor, rs.params.actor, actor_inputs(s), mb)
              + [("critic/" + p, x, k) for p, x, k in _dense_layers(critic, rs.params.critic, critic_input(s), mb)])
    rows = []
    for path, (m, k), (_, f) in layers:
        x = jax.random.normal(jax.random.PRNGKey(1), (m, k), jnp.float32)
        w = jax.random.normal(jax.random.PRNGKey(2), (k, f), jnp.float32) / k**0.5
        # a layer reading the network's input (data) needs no gradient with respect to it
        argnums = 1 if path in _DATA_INPUT_LAYERS else (0, 1)
        fwd_bwd = jax.jit(jax.grad(lambda x, w: jnp.sum(jax.nn.relu(x @ w)), argnums=argnums)).lower(x, w).compile()
        c = cost_of(fwd_bwd)  # the timed program itself: one compile per layer
        sec, _ = best_time(fwd_bwd, x, w, repeats=repeats)
        rows.append({"layer": path or "actor", "shape": f"{m}x{k} @ {k}x{f}", "flops": c["flops"],
                     "bytes": c["bytes"], "s": sec, "flop_per_s": c["flops"] / sec})
    return rows


def measure(config, *, repeats: int = 2, matmul_size: int = 1024, layers: bool = True, seed: int = 0) -> dict:
    """The update of `make_trainer(config)` timed and costed; `layers` adds the per-layer table.
    matmul_size is n of the n x n f32 matmul yardstick."""
    import jax

    from ..agents.config import HParams
    from ..agents.mappo import make_trainer

    n, r = config.num_envs, config.rollout_steps
    mb = config.batch_size // config.num_minibatches
    trainer = make_trainer(config)
    rs = jax.block_until_ready(jax.jit(trainer.init)(jax.random.PRNGKey(seed)))
    rate_mm = matmul_rate(matmul_size)

    upd, compile_s = compiled(trainer.update, rs)
    update_s, (rs, _) = best_time(upd, rs, repeats=repeats, chain=True)
    rs, data = jax.jit(trainer.collect_batch)(rs)
    lrn, _ = compiled(trainer.learn, rs, data)
    learn_s, _ = best_time(lrn, rs, data, repeats=repeats)
    # the rest of the update: rollout + GAE (+ metrics); None where the learn step, compiled and timed
    # apart, took longer than the whole update (noise, or a program fused differently): no split
    collect_s = update_s - learn_s if update_s > learn_s else None

    hp = HParams.from_config(config)
    tr, adv, ret = jax.tree.map(lambda x: x[:mb], data)
    ap, cp = rs.params.actor, rs.params.critic
    fwd_a = cost(lambda p, b: jax.vmap(trainer.logits_fn, (None, 0))(p, b.state), ap, tr)["flops"] / mb
    fwd_c = cost(lambda p, b: jax.vmap(trainer.value_fn, (None, 0))(p, b.state), cp, tr)["flops"] / mb
    bwd_a = cost(jax.grad(lambda p, b, a: trainer.loss_actor(p, b, a, hp)[0]), ap, tr, adv)["flops"]
    bwd_c = cost(jax.grad(lambda p, b, x: trainer.loss_critic(p, b, x, hp)), cp, tr, ret)["flops"]
    rollout_flops = n * r * (fwd_a + fwd_c) + n * fwd_c
    learn_flops = config.update_epochs * config.num_minibatches * (bwd_a + bwd_c)
    update_flops = rollout_flops + learn_flops
    # the machine's rate again after the timed calls, the best kept: on a shared machine the load
    # swings, and the best rate seen is the conservative yardstick
    rate_mm = max(rate_mm, matmul_rate(matmul_size))
    achieved = update_flops / update_s
    res = {
        "num_envs": n, "rollout_steps": r, "samples_per_update": config.batch_size, "minibatch": mb,
        "update_epochs": config.update_epochs, "num_minibatches": config.num_minibatches,
        "compile_update_s": compile_s, "update_s": update_s, "collect_s": collect_s, "learn_s": learn_s,
        "env_steps_per_s": config.batch_size / update_s,
        "flops_per_update": update_flops, "flops_rollout": rollout_flops, "flops_learn": learn_flops,
        "flops_per_env_step": update_flops / config.batch_size,
        "achieved_flop_per_s": achieved, "learn_flop_per_s": learn_flops / learn_s,
        "matmul_flop_per_s": rate_mm, "flops_share_of_matmul": achieved / rate_mm,
    }
    print(f"bench train: preset {config.preset}, {n} envs x {r} steps, {config.update_epochs} epochs x "
          f"{config.num_minibatches} minibatches of {mb} (compile {compile_s:.1f} s)")
    if collect_s is None:
        print(f"  update {update_s:.3f} s; learn alone {learn_s:.3f} s, longer than the update, so its collect is "
              f"not measured here (more --repeats); {update_flops / config.batch_size / 1e6:.2f} MFLOP per env-step")
        print(f"  {'training env-steps/s':<34} {res['env_steps_per_s']:>12,.0f} st/s")
    else:
        print(f"  update {update_s:.3f} s = collect {collect_s:.3f} s + learn {learn_s:.3f} s; "
              f"{update_flops / config.batch_size / 1e6:.2f} MFLOP per env-step")
        print(line("training env-steps/s", res["env_steps_per_s"], "st/s", "collect alone", n * r / collect_s, "st/s"))
    print(line("training FLOP/s", achieved, "FLOP/s", f"f32 {matmul_size}^2 matmul", rate_mm, "FLOP/s"))
    print(line("learn-step FLOP/s", res["learn_flop_per_s"], "FLOP/s", "f32 matmul", rate_mm, "FLOP/s"))
    if layers:
        rows = layer_table(config, rs, repeats)
        rate_mm = res["layers_matmul_flop_per_s"] = max(rate_mm, matmul_rate(matmul_size))
        res["layers"] = rows
        layers_s = sum(x["s"] for x in rows) * config.update_epochs * config.num_minibatches
        res["learn_dense_s"] = layers_s
        print(f"  {'layer (fwd+bwd, one minibatch)':<34} {'shape':>24} {'MFLOP':>8} {'MB':>7} {'GFLOP/s':>8} "
              f"{'/matmul':>7}")
        for x in rows:
            print(f"  {x['layer']:<34} {x['shape']:>24} {x['flops'] / 1e6:>8.1f} {x['bytes'] / 2**20:>7.1f} "
                  f"{x['flop_per_s'] / 1e9:>8.1f} {x['flop_per_s'] / rate_mm:>7.3f}")
        print(line("Dense layers alone, per learn step", layers_s, "s", "the learn step", learn_s, "s"))
        print("  (the networks' factored first layers are not Dense layers: they are in the learn step, not the table)")
    return res
