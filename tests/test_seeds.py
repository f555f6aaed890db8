"""Vmapped seeds at the default network width: the program returns, and each seed equals its own
single-seed run. (jaxlib's batched QR, drawn by the orthogonal initializer under vmap, deadlocked
XLA:CPU's thread pool at width >= 64; the earlier seed test used width 16 and never saw it.)"""

import jax
import numpy as np

from oc_mappo_jax.agents.config import TrainConfig
from oc_mappo_jax.agents.mappo import make_train, make_trainer, networks
from oc_mappo_jax.agents.nets import orthogonal

from helpers import TINY_ENV, assert_same_training

# the default widths (hidden 128, convs 16/32) on the 8x8 test grid
WIDE = dict(env=TINY_ENV, preset="tiny", num_envs=4, rollout_steps=8, num_updates=2, num_minibatches=2,
            conv_patches=(2, 2), log_every=1, eval_envs=2, eval_walks=20)


def test_default_width_is_what_is_tested():
    c = TrainConfig(**WIDE)
    assert c.hidden == 128 and c.conv_features == (16, 32)


def test_orthogonal_init_under_nested_vmap_equals_unbatched():
    init = orthogonal()
    shapes = [(40, 8), (32, 8), (32, 128), (128, 128), (128, 128), (128, 3)]  # the shapes that hung

    def draw(key):
        return [init(k, s) for k, s in zip(jax.random.split(key, len(shapes)), shapes)]

    keys = jax.random.split(jax.random.PRNGKey(0), 6).reshape(2, 3, 2)
    batched = jax.jit(jax.vmap(jax.vmap(draw)))(keys)
    for i in range(2):
        for j in range(3):
            for a, b in zip(batched, draw(keys[i, j])):
                np.testing.assert_allclose(np.asarray(a[i, j]), np.asarray(b), rtol=1e-6, atol=1e-6)
    q = np.asarray(batched[3][0, 0])
    np.testing.assert_allclose(q.T @ q, 2.0 * np.eye(128), atol=1e-4)  # orthogonal, scale sqrt(2)


def test_vmapped_seeds_at_default_width_equal_single_runs():
    config = TrainConfig(**WIDE)
    keys = jax.random.split(jax.random.PRNGKey(7), 2)
    rs_v, m_v = jax.jit(jax.vmap(make_train(config)))(keys)
    train = jax.jit(make_train(config))
    for i, k in enumerate(keys):
        rs_i, m_i = train(k)
        for a, b in zip(jax.tree.leaves(rs_i.params.actor), jax.tree.leaves(rs_v.params.actor)):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b[i]), rtol=1e-4, atol=1e-5)
        assert_same_training({k: m_v[k][i] for k in m_v}, m_i, f"seed {i}")
    assert not np.allclose(np.asarray(m_v["actor_loss"][0]), np.asarray(m_v["actor_loss"][1]))


def test_trainer_init_seeds_at_default_width_equal_single_inits():
    config = TrainConfig(**WIDE)
    trainer = make_trainer(config)
    keys = jax.random.split(jax.random.PRNGKey(1), 3)
    batched = jax.jit(trainer.init_seeds)(keys)
    init = jax.jit(trainer.init)
    for i, k in enumerate(keys):
        single = init(k)
        for a, b in zip(jax.tree.leaves(single.params.critic), jax.tree.leaves(batched.params.critic)):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b[i]), rtol=1e-6, atol=1e-6)
    actor, _ = networks(config)
    assert actor.hidden == 128


def test_a_setting_inside_a_vmapped_batch_equals_the_setting_alone():
    """Sweep settings are traced arguments (HParams in the runner state): K settings x S seeds are
    one program, and each member equals its setting trained alone with the same seed, within float
    rounding when members are vmapped. (Mapped members, the default, are equal bit for bit: the
    sweep test reruns its best trial alone and gets its recorded figure exactly.) At the tests'
    small width: what it checks is the settings' path, not the width's (the test above)."""
    how = "vmap"
    from oc_mappo_jax.agents.config import HParams
    from oc_mappo_jax.training.programs import over_members

    small = {**WIDE, "conv_features": (8, 8), "hidden": 32, "max_grad_norm": 0.5}
    config = TrainConfig(**small)
    trainer = make_trainer(config)
    settings = [dict(actor_lr=1e-3, ent_coef=0.0), dict(clip_eps=0.1, gae_lambda=0.8, max_grad_norm=0.0)]
    hp = jax.tree.map(lambda *x: jax.numpy.stack(x), *[HParams.from_config(config, **h) for h in settings])
    key = jax.random.PRNGKey(4)
    keys = jax.numpy.stack([key, key])
    run = jax.jit(over_members(how, lambda r: jax.lax.scan(lambda r, _: trainer.update(r), r, None, length=2)))
    _, m_batch = run(jax.jit(trainer.init_seeds)(keys, hp))
    for i, h in enumerate(settings):
        # the setting's own config, no other setting in the batch; as many members as the batch (two
        # of the same seed), so the program is the batch's, compiled once (the settings are traced)
        alone = make_trainer(TrainConfig(**{**small, **h}))
        _, m_alone = jax.jit(over_members(how, lambda r: jax.lax.scan(lambda r, _: alone.update(r), r, None,
                                                                      length=2)))(jax.jit(alone.init_seeds)(keys))
        assert_same_training({k: m_batch[k][i] for k in m_batch}, {k: m_alone[k][0] for k in m_alone},
                             f"setting {i}")
    assert not np.allclose(np.asarray(m_batch["actor_loss"][0]), np.asarray(m_batch["actor_loss"][1]))
