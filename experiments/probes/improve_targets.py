"""What one round of `oc-mappo improve` should learn from its teacher (docs/learning.md, the improve
section): one labelled set, several ways of learning it, each scored on the validation set.

    nice -n 15 python experiments/probes/improve_targets.py --run pretrained/generalist

The run's member 0 (the student) flies --episodes scenarios drawn from the `anywhere` space by its
own argmax (with --beta, DAgger's mix: the teacher's choice at each step with that probability); the
agent-by-agent rollout over it (the teacher) labels every visited state with its joint action and
each UAV's scores of its 3 actions (planners/lookahead.py, with_values). Measured on that set:
- the teacher's margins: per UAV decision, its best score less its second (near-ties make hard
  labels noise), and how often the joint action it flies is not its stages' (the shielded argmax
  won: a label no stage chose);
- per variant (`VARIANTS`: hard labels, soft targets softmax(Q / tau), soft targets anchored to the
  student, on all the episodes or the first quarter), trained from the student by
  training/improve.make_learner (--epochs x 4 minibatches, Adam at the variant's rate, no
  clipping): the loss
  before and after, the agreement with the teacher's joint actions on the set, the share of states
  where the new argmax is still the student's (what it forgot), and the student's P (argmax) on
  the space's 64 validation scenarios.
Writes experiments/results/improve_targets.json (--out).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from oc_mappo_jax.agents.distill import ImproveConfig, agreement, imitation_loss, soft_imitation_loss, soft_targets
from oc_mappo_jax.agents.mappo import OptStates, make_policy_fns, optimizer
from oc_mappo_jax.env import reset, sample_scenario, step_state
from oc_mappo_jax.evaluate import make_quick_eval
from oc_mappo_jax.planners.lookahead import BY_AGENT, lookahead_policy
from oc_mappo_jax.scenarios import selection_scenarios
from oc_mappo_jax.training import runs
from oc_mappo_jax.training.improve import make_learner
from oc_mappo_jax.training.loop import load_run
from oc_mappo_jax.training.programs import build_algorithm
from oc_mappo_jax.training.report import take_member

# (name, tau, anchor, Adam's learning rate, share of the episodes learnt from); tau 0: the teacher's
# joint actions, hard
VARIANTS = [("hard", 0.0, 0.0, 1e-3, 1.0), ("hard", 0.0, 0.0, 1e-4, 1.0), ("soft tau 0.3", 0.3, 0.0, 1e-3, 1.0),
            ("anchored tau 0.3", 0.3, 1.0, 1e-3, 1.0), ("anchored tau 1", 1.0, 1.0, 1e-3, 1.0),
            ("soft tau 1", 1.0, 0.0, 1e-3, 1.0), ("hard, a quarter of the episodes", 0.0, 0.0, 1e-3, 0.25),
            ("anchored tau 0.3", 0.3, 1.0, 1e-4, 1.0)]
_UNSAFE = -1e5  # a stage score below this is an unsafe candidate's


def label_set(config, params, gamma, episodes: int, seed: int, beta: float):
    """-> per state (flattened over episodes x steps): the states, the student's logits [U, 3], the
    teacher's joint actions [U] and per-UAV scores [U, 3], the student's argmax [U]."""
    _, _, logits_fn, value_fn = make_policy_fns(config)
    teacher = lookahead_policy(logits_fn, value_fn, (params.actor, params.critic, gamma), k=BY_AGENT,
                               with_values=True)
    env = config.env.replace(reward_mode="oc")

    def fly(key):
        k_scn, k_reset, k_steps = jax.random.split(key, 3)
        scen = sample_scenario(k_scn, env, 0, "anywhere")
        _, s0 = reset(k_reset, scen)

        def step(s, k):
            k_teacher, k_mix, k_env = jax.random.split(k, 3)
            logits = logits_fn(params.actor, s)
            student = jnp.argmax(logits, -1).astype(jnp.int32)
            label, values = teacher(k_teacher, s, scen)
            flown = jnp.where(jax.random.bernoulli(k_mix, beta), label, student)
            return step_state(k_env, s, flown, scen)[0], (s, logits, label.astype(jnp.int32), values, student)

        return jax.lax.scan(step, s0, jax.random.split(k_steps, env.max_steps))[1]

    out = jax.jit(jax.vmap(fly))(jax.random.split(jax.random.PRNGKey(seed), episodes))
    return jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), out)


def margins(values, labels) -> dict:
    """The teacher's per-UAV decisions: best score less the second best (safe candidates only)."""
    v = np.asarray(values, np.float64)
    top = np.sort(np.where(v > _UNSAFE, v, -np.inf), -1)
    two = np.isfinite(top[..., -2])  # at least two safe candidates: a decision to make
    gap = top[..., -1][two] - top[..., -2][two]
    stage_choice = np.argmax(v, -1)
    return {"decisions": int(gap.size), "median": float(np.median(gap)),
            "share_below": {str(t): float(np.mean(gap < t)) for t in (0.001, 0.01, 0.1, 0.5)},
            "label_not_the_stages_choice": float(np.mean(np.any(stage_choice != np.asarray(labels), -1)))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run", default="pretrained/generalist")
    ap.add_argument("--episodes", type=int, default=128)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--beta", type=float, default=0.0)
    ap.add_argument("--epochs", type=int, default=50)
    ap.add_argument("--variants", default="", help="comma-separated indices into VARIANTS (default: all)")
    ap.add_argument("--out", default="experiments/results/improve_targets.json")
    argv = sys.argv[1:] if argv is None else argv
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    config, _, (state, _), _ = load_run(args.run)
    config = dataclasses.replace(config, num_seeds=1, scenario_space="anywhere")
    params, gamma = take_member(state.params, 0), float(np.asarray(state.hparams.gamma)[0])
    _, _, logits_fn, _ = make_policy_fns(config)
    data = label_set(config, params, gamma, args.episodes, args.seed, args.beta)
    states, logits, labels, values, student = data
    label_s = time.perf_counter() - t0
    valid, _ = selection_scenarios(config.env, 0, "anywhere")
    quick = make_quick_eval(build_algorithm(config).make_policy, valid)
    keys = jax.random.split(jax.random.PRNGKey(0), 1)
    p_of = lambda actor: float(quick(jax.tree.map(lambda x: x[None], actor), keys)[0])  # noqa: E731
    result = {"command": " ".join(["nice -n 15 python experiments/probes/improve_targets.py", *argv]),
              "run": args.run, "episodes": args.episodes, "states": int(labels.shape[0]), "seed": args.seed,
              "beta": args.beta, "epochs": args.epochs, "minibatches": 4, "max_grad_norm": 0.0,
              "validation": f"{len(valid)} scenarios of anywhere_valid.json", "label_wall_s": label_s,
              "load_average_at_start": os.getloadavg()[0],
              "student_valid_p": p_of(params.actor),
              "student_agreement": float(agreement(student, labels)["agreement"]),
              "teacher_margins": margins(values, labels), "variants": []}
    print(f"labelled {labels.shape[0]} states in {label_s:.0f} s; student validation P "
          f"{result['student_valid_p']:.4f}, agreement {result['student_agreement']:.3f}; margins "
          f"{result['teacher_margins']}", flush=True)
    picks = [int(i) for i in args.variants.split(",")] if args.variants else range(len(VARIANTS))
    learners = {}  # (hard, lr) -> the jitted learner: variants differing only in their targets share it
    for i in picks:
        name, tau, anchor, lr, share = VARIANTS[i]
        t = time.perf_counter()
        ic = ImproveConfig(epochs=args.epochs, minibatches=4, lr=lr, max_grad_norm=0.0, tau=tau, anchor=anchor)
        n = int(round(labels.shape[0] * share))
        targets = labels if tau == 0 else soft_targets(values, logits, tau, anchor)
        batch = jax.tree.map(lambda x: x[:n], (states, targets, jnp.zeros(labels.shape[0])))
        fit = imitation_loss if tau == 0 else soft_imitation_loss
        tx = optimizer(ic.lr, ic.max_grad_norm)
        opt = OptStates(tx.init(params.actor), tx.init(params.critic))
        learn = learners.setdefault((tau == 0, lr), jax.jit(make_learner(config, ic)))
        new, _, loss, _ = learn(params, opt, batch, jax.random.PRNGKey(args.seed + 1))
        after = jnp.argmax(jax.vmap(logits_fn, (None, 0))(new.actor, states), -1)
        row = {"name": name, "tau": tau, "anchor": anchor, "lr": lr, "states": n,
               "loss_first_epoch": float(np.mean(loss[0])),
               "loss_after": float(fit(logits_fn, new.actor, *batch[:2])[0]),
               "agreement_with_teacher": float(agreement(after, labels)["agreement"]),
               "still_the_students": float(agreement(after, student)["agreement"]),
               "valid_p": p_of(new.actor), "wall_s": time.perf_counter() - t}
        result["variants"].append(row)
        print(f"{name}, lr {lr:g}: loss {row['loss_first_epoch']:.3f} -> {row['loss_after']:.3f}, agreement "
              f"{row['agreement_with_teacher']:.3f}, still the student's {row['still_the_students']:.3f}, validation P "
              f"{row['valid_p']:.4f} ({row['wall_s']:.0f} s)", flush=True)
        runs.write_results(args.out, result)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
