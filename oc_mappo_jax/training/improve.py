"""Expert iteration (approximate policy iteration): a trained MAPPO run's actor distilled, round
after round, from the rollout algorithm flown over itself (`oc-mappo improve`).

    summary = improve_run("pretrained/generalist", "runs/improved", ImproveConfig(rounds=3))

One round (`make_round`, one member; vmapped over the run's members and jitted whole, its scans
inside):
1. FLY: `episodes` scenarios drawn from the run's scenario space (its trainer's own sampler), each
   flown for the episode's max_steps under the OC objective by the student's argmax or, with
   probability `beta` at each step, by the teacher's choice (DAgger's mix; beta 0 flies the
   student alone);
2. LABEL: every visited state with the teacher's joint action: the rollout to the end over the
   round's student (planners/lookahead.py, `teacher` "end": every joint action, or
   "end-by-agent": the UAVs in turn), the policy it makes never below the student's argmax;
3. LEARN (`make_learner`): `epochs` passes of `minibatches` Adam steps on the per-UAV
   cross-entropy toward the labels (agents/distill.py), or with tau > 0 toward soft targets from
   the teacher's per-UAV scores (distill.soft_targets, anchored to the round's starting student
   with anchor > 0), and, with critic_coef > 0, the critic regressed on the discounted OC
   return-to-go of the episodes flown (the teacher's returns where beta is 1).
The next round's teacher is the rollout over the new student (Anthony et al., NeurIPS 2017;
Bertsekas, IEEE/CAA JAS 2021). The ablation of that loop: teacher_over "source" keeps the teacher
the rollout over the source run's policy in every round, and checkpoint "fresh" starts the student
from a new initialisation, so a fresh network clones a fixed teacher.

After each round (`make_validation`), on the space's validation set (scenarios.py; a space
without one: its evaluation scenarios, recorded as such in config.json): the student's P (argmax),
the teacher's P (the rollout over that student), and the agreement, the fraction of the student's
visited states where its argmax joint action is the teacher's, overall and per UAV. A round whose
student scores below the kept one is undone, member by member (`undo`; metrics.jsonl's "undone"
and "kept_student_p" say so), unless keep_worse: the student a run ends with is never below its
start on the validation set. The run keeps the student of the best validation P as its "best"
policy; the evaluation set is never read until the final report.

The output is a run directory like train's: config.json ("train": the source's config, "improve":
these settings and where they came from), metrics.jsonl (a line for the starting student, round
0, then one per round), checkpoints (format 2, the LearnerState with the student's params and the
distillation's Adam states, every round) and summary.json last. A resume restores the last round's
checkpoint, RNG included, so it ends bit for bit where an uninterrupted run does.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax

from . import runlock, runs
from ..agents.config import TrainConfig
from ..agents.distill import (ImproveConfig, agreement, imitation_loss, soft_imitation_loss, soft_targets,
                              value_regression)
from ..agents.mappo import OptStates, Params, make_policy_fns, optimizer
from ..env import reset, sample_scenario, step_state
from ..planners.lookahead import lookahead_policy
from ..scenarios import apply_overrides, default_scenarios, draw_scenarios, selection_scenarios, stack
from .checkpoint import Checkpoints
from .guards import WriteFailed
from .loop import load_run
from .programs import build_algorithm
from .report import report

def _rollout_gain(logits_fn, actor, s, label, student, oc):
    """How much the rollout to the end (the student's argmax after the first step) scores the
    teacher's joint action `label` above the student's own `student`, in the teacher's units: the OC
    rewards' sum -scale * log(1 - P) less the separation penalties (planners/lookahead.py's)."""
    def gain(info):
        return -oc.reward_scale * info["log_miss"] - oc.separation_penalty * info["violations"]

    def score(first):
        k = jax.random.PRNGKey(0)  # the model is deterministic: the key is read by nothing that matters
        s1, _, _, _, info1 = step_state(k, s, first, oc)

        def body(c):
            s_, total = c
            s2, _, _, _, info = step_state(k, s_, jnp.argmax(logits_fn(actor, s_), -1).astype(jnp.int32), oc)
            return s2, total + gain(info)

        return jax.lax.while_loop(lambda c: c[0].t < oc.max_steps, body, (s1, gain(info1)))[1]

    both = jax.vmap(score)(jnp.stack([label, student]))  # one rollout loop to compile, not two
    return both[0] - both[1]


def _fly(logits_fn, teacher, actor, scen, key, beta, min_gain=None, soft=None):
    """One episode of scenario `scen` under the OC objective: at each step the teacher's choice
    (with probability beta) or the student's argmax. -> (states [T], teacher's [T, U], targets,
    student's [T, U], OC rewards [T], P). The targets [T, U] are the teacher's choices, or with a
    (traced) min_gain > 0 the student's own where the teacher's gain over it (_rollout_gain) is below
    min_gain; with soft = (tau, anchor) (a teacher that returns its per-UAV scores too) they are the
    distributions [T, U, 3] of distill.soft_targets."""
    oc = scen.replace(reward_mode="oc") if scen.reward_mode != "oc" else scen
    k_reset, k_steps = jax.random.split(key)
    _, s0 = reset(k_reset, oc)

    def step(s, k):
        k_teacher, k_mix, k_env = jax.random.split(k, 3)
        logits = logits_fn(actor, s)
        student = jnp.argmax(logits, -1).astype(jnp.int32)
        if soft is None:
            label = teacher(k_teacher, s, oc).astype(jnp.int32)
            target = label
            if min_gain is not None:  # a cond: min_gain 0 rolls out nothing, and any gain is the one program
                target = jax.lax.cond(
                    min_gain > 0, lambda: jnp.where(_rollout_gain(logits_fn, actor, s, label, student, oc) >= min_gain,
                                                    label, student), lambda: label)
        else:
            label, values = teacher(k_teacher, s, oc)
            label, target = label.astype(jnp.int32), soft_targets(values, logits, *soft)
        flown = jnp.where(jax.random.bernoulli(k_mix, beta), label, student)
        s2, r, _, _, info = step_state(k_env, s, flown, oc)
        return s2, (s, label, target, student, r, info["log_miss"])

    _, (states, labels, targets, student, rewards, log_miss) = jax.lax.scan(step, s0,
                                                                           jax.random.split(k_steps, oc.max_steps))
    return states, labels, targets, student, rewards, 1.0 - jnp.exp(jnp.sum(log_miss))


def _return_to_go(rewards, gamma):
    def back(g, r):
        g = r + gamma * g
        return g, g

    return jax.lax.scan(back, jnp.zeros((), jnp.float32), rewards, reverse=True)[1]


def make_teacher(config: TrainConfig, ic: ImproveConfig, with_values: bool = False):
    """-> teacher(params: Params, gamma) -> policy(key, state, env params): the rollout over the
    student whose params are given (with_values: it returns its per-UAV scores too)."""
    _, _, logits_fn, value_fn = make_policy_fns(config)
    return lambda params, gamma: lookahead_policy(logits_fn, value_fn, (params.actor, params.critic, gamma),
                                                  k=ic.teacher, with_values=with_values)


def make_learner(config: TrainConfig, ic: ImproveConfig):
    """-> learn(params, opt, data, key) -> (params, opt, actor loss [epochs, minibatches], critic
    loss [same]): the round's LEARN step (module docstring) on data = (states [B], targets: the
    labels [B, U], or with ic.tau > 0 the distributions [B, U, 3], returns [B])."""
    _, _, logits_fn, value_fn = make_policy_fns(config)
    fit = imitation_loss if ic.tau == 0 else soft_imitation_loss
    tx = optimizer(ic.lr, ic.max_grad_norm)
    learn_critic = ic.critic_coef > 0

    def loss(p_, batch):
        st, lab, ret = batch
        actor_loss, _ = fit(logits_fn, p_.actor, st, lab)
        critic_loss = value_regression(value_fn, p_.critic, st, ret) if learn_critic else jnp.zeros(())
        return actor_loss + ic.critic_coef * critic_loss, (actor_loss, critic_loss)

    def learn(params, opt, data, key):
        size = jax.tree.leaves(data[0])[0].shape[0]
        mb = size // ic.minibatches

        def minibatch(carry, idx):
            p_, opt = carry
            batch = jax.tree.map(lambda x: x[idx], data)
            (_, (a_loss, c_loss)), g = jax.value_and_grad(loss, has_aux=True)(p_, batch)
            step_a, opt_a = tx.update(g.actor, opt.actor, p_.actor)
            actor = optax.apply_updates(p_.actor, step_a)
            critic, opt_c = p_.critic, opt.critic
            if learn_critic:
                step_c, opt_c = tx.update(g.critic, opt.critic, p_.critic)
                critic = optax.apply_updates(p_.critic, step_c)
            return (Params(actor, critic), OptStates(opt_a, opt_c)), (a_loss, c_loss)

        def epoch(carry, k):
            order = jax.random.permutation(k, size)[:mb * ic.minibatches].reshape(ic.minibatches, mb)
            return jax.lax.scan(minibatch, carry, order)

        (new, opt), (a_loss, c_loss) = jax.lax.scan(epoch, (params, opt), jax.random.split(key, ic.epochs))
        return new, opt, a_loss, c_loss

    return learn


def make_round(config: TrainConfig, ic: ImproveConfig):
    """-> round(ls: LearnerState, min_gain, fixed) -> (ls, metrics) for one member (module docstring);
    min_gain (ImproveConfig.min_gain) is traced, used with hard labels only; fixed: the Params the
    teacher rolls out with teacher_over "source", None where it rolls out the round's student."""
    _, _, logits_fn, _ = make_policy_fns(config)
    soft = (ic.tau, ic.anchor) if ic.tau > 0 else None
    teacher_of = make_teacher(config, ic, with_values=soft is not None)
    fit = imitation_loss if soft is None else soft_imitation_loss  # toward the targets
    learn = make_learner(config, ic)
    env, n = config.env, ic.episodes
    size = n * env.max_steps

    def draw(k):
        return sample_scenario(k, env, config.target_spread, config.scenario_space)

    def round_fn(ls, min_gain, fixed=None):
        key, k_scn, k_fly, k_perm = jax.random.split(ls.key, 4)
        params, gamma = ls.params, ls.hparams.gamma
        teacher = teacher_of(params if fixed is None else fixed, gamma)
        scen = jax.vmap(draw)(jax.random.split(k_scn, n))
        hard_gain = min_gain if soft is None else None
        fly = lambda s, k: _fly(logits_fn, teacher, params.actor, s, k, ic.beta, hard_gain, soft)  # noqa: E731
        states, labels, targets, student, rewards, p = jax.vmap(fly)(scen, jax.random.split(k_fly, n))  # [N, T, ...]
        returns = jax.vmap(_return_to_go, (0, None))(rewards, gamma)
        flat = lambda x: x.reshape((size,) + x.shape[2:])  # noqa: E731
        data = jax.tree.map(flat, (states, targets, returns))
        labels = flat(labels)  # the teacher's own choices: the agreement is measured against them
        before = agreement(flat(student), labels)
        top = data[1] if soft is None else jnp.argmax(data[1], -1)  # [B, U] the targets' likeliest actions

        new, opt, a_loss, c_loss = learn(params, ls.opt, data, k_perm)
        final_loss, _ = fit(logits_fn, new.actor, *data[:2])
        _, after = imitation_loss(logits_fn, new.actor, data[0], labels)
        metrics = {"train_loss": jnp.mean(a_loss, -1), "train_loss_after": final_loss,
                   "critic_loss": jnp.mean(c_loss, -1), "train_p": jnp.mean(p),
                   "train_agreement_before": before["agreement"],
                   "train_agreement_before_per_uav": before["agreement_per_uav"],
                   "train_agreement_after": after["agreement"],
                   "train_agreement_after_per_uav": after["agreement_per_uav"],
                   "masked_labels": after["masked_labels"],
                   # the share of states whose target (its likeliest actions, if soft) is not the teacher's
                   "relabelled": jnp.mean(jnp.any(top != labels, -1)),
                   # and of those where the target moves the student to the teacher's choice: its argmax
                   # differs from the teacher's, the target's does not (a confident student's anchored
                   # targets seldom do: docs/learning.md)
                   "targets_take_teacher": jnp.mean(jnp.any(flat(student) != labels, -1) & jnp.all(top == labels, -1))}
        return ls.replace(params=new, opt=opt, key=key), metrics

    return round_fn


def _student_p(logits_fn, actor, scen, key):
    """P of one episode of `scen` flown by the student's argmax alone (no teacher consulted)."""
    oc = scen.replace(reward_mode="oc") if scen.reward_mode != "oc" else scen
    k_reset, k_steps = jax.random.split(key)
    _, s0 = reset(k_reset, oc)

    def step(s, k):
        s2, _, _, _, info = step_state(k, s, jnp.argmax(logits_fn(actor, s), -1).astype(jnp.int32), oc)
        return s2, info["log_miss"]

    log_miss = jax.lax.scan(step, s0, jax.random.split(k_steps, oc.max_steps))[1]
    return 1.0 - jnp.exp(jnp.sum(log_miss))


def make_validation(config: TrainConfig, ic: ImproveConfig, scenarios, draws=()):
    """-> validate(params: Params, gamma, key, fixed) -> figures of one member on `scenarios`: the
    student's P (argmax), the teacher's P (over `fixed` where given, as make_round's), and the
    agreement on the student's visited states. With `draws` (validation_draws), the student's P
    ("valid_student_p", what a round is kept or undone by) is over the scenarios and the draws
    together, and "valid_student_p_set" over the scenarios alone, where the teacher's is."""
    _, _, logits_fn, _ = make_policy_fns(config)
    teacher_of = make_teacher(config, ic)
    scen = stack(scenarios)
    extra = stack(draws) if draws else None

    def validate(params, gamma, key, fixed=None):
        teacher = teacher_of(params if fixed is None else fixed, gamma)
        keys = jax.random.split(key, scen.target_start.shape[0])
        fly = lambda beta: jax.vmap(lambda s, k: _fly(logits_fn, teacher, params.actor, s, k, beta))(scen, keys)  # noqa: E731
        _, labels, _, student, _, p_student = fly(0.0)
        p_teacher = fly(1.0)[-1]
        u = labels.shape[-1]
        agree = agreement(student.reshape(-1, u), labels.reshape(-1, u))
        figs = {"valid_student_p": jnp.mean(p_student), "valid_teacher_p": jnp.mean(p_teacher),
                "valid_agreement": agree["agreement"], "valid_agreement_per_uav": agree["agreement_per_uav"]}
        if extra is not None:
            k_extra = jax.random.split(jax.random.fold_in(key, 1), extra.target_start.shape[0])
            p_extra = jax.vmap(lambda s, k: _student_p(logits_fn, params.actor, s, k))(extra, k_extra)
            figs["valid_student_p_set"] = figs["valid_student_p"]
            figs["valid_student_p"] = jnp.mean(jnp.concatenate([p_student, p_extra]))
        return figs

    return validate


def validation_scenarios(config: TrainConfig) -> tuple[list, dict]:
    """The space's validation set, else (said so in the description) its evaluation scenarios: the
    set train's best checkpoint is chosen on too (scenarios.selection_scenarios)."""
    scen, source = selection_scenarios(config.env, config.target_spread, config.scenario_space, config.train_cells)
    return scen, {"source": source}


VALID_DRAW_SEED = 3103  # the anywhere sets were drawn with 3101 (evaluation) and 3102 (validation)


def validation_draws(config: TrainConfig, num: int) -> list:
    """`num` scenarios drawn from the run's space (seed VALID_DRAW_SEED), none of them one of the
    space's evaluation scenarios: more scenarios for the student's P, which only its argmax flies."""
    if num == 0:
        return []
    def key(s):
        return json.dumps(s.to_dict(), sort_keys=True, default=str)

    evaluation = {key(s) for s in default_scenarios(config.env, config.target_spread, config.scenario_space)}
    drawn = [apply_overrides(config.env, d, "validation draw")
             for d in draw_scenarios(config.env, config.scenario_space, num, VALID_DRAW_SEED, config.target_spread)]
    fresh = [s for s in drawn if key(s) not in evaluation]
    if not fresh:
        raise ValueError(f"--valid-draws: the {config.scenario_space!r} space has no scenario outside its evaluation "
                         f"set to draw (all {num} draws were in it); give 0")
    return fresh


# (config, improve settings that shape the programs, members, validation) -> compiled (round, validate):
# a resume or a test in the same process compiles nothing again
_COMPILED: dict = {}


def _programs(config: TrainConfig, ic: ImproveConfig, rs, scenarios, fixed, draws):
    traced = ("rounds", "seed", "scenario_space", "keep_worse", "min_gain", "checkpoint")  # not in them, or arguments
    shaping = {k: v for k, v in ic.to_dict().items() if k not in traced}
    key = (json.dumps(config.to_dict(), sort_keys=True), json.dumps(shaping, sort_keys=True),
           jax.tree.leaves(rs)[0].shape[0], json.dumps([s.to_dict() for s in scenarios], sort_keys=True, default=str))
    if key not in _COMPILED:
        t0 = time.perf_counter()
        round_c = jax.jit(jax.vmap(make_round(config, ic), in_axes=(0, None, 0))).lower(
            rs, jnp.float32(0), fixed).compile()
        validate = make_validation(config, ic, scenarios, draws)
        keys = jax.random.split(jax.random.PRNGKey(0), jax.tree.leaves(rs)[0].shape[0])
        valid_c = jax.jit(jax.vmap(validate)).lower(rs.params, rs.hparams.gamma, keys, fixed).compile()
        _COMPILED.clear()  # one config at a time: the programs are large
        _COMPILED[key] = (round_c, valid_c, time.perf_counter() - t0)
        return _COMPILED[key]
    return (*_COMPILED[key][:2], 0.0)


def undo(before, after, undone):
    """The LearnerStates [M] after a round, with the members where `undone` [M] (bool) set back to
    their networks and Adam states before it (the RNG key goes on: the next round draws anew)."""
    back = lambda a, b: jnp.where(np.asarray(undone).reshape((-1,) + (1,) * (a.ndim - 1)), a, b)  # noqa: E731
    return after.replace(params=jax.tree.map(back, before.params, after.params),
                         opt=jax.tree.map(back, before.opt, after.opt))


# the validation figures of the student a run keeps (the summary's "improve")
KEPT_FIGURES = ("valid_student_p", "valid_teacher_p", "valid_agreement", "valid_agreement_per_uav")


def _kept_figures(recs: list[dict], m: int) -> dict:
    """From metrics.jsonl's records: per member, the figures of the last round not undone."""
    kept = {k: list(recs[0][k]) for k in KEPT_FIGURES}
    for r in recs[1:]:
        for i in range(m):
            if not r["undone"][i]:
                for k in KEPT_FIGURES:
                    kept[k][i] = r[k][i]
    return kept


def _host(tree) -> dict:
    return {k: np.asarray(jax.device_get(v)).tolist() for k, v in tree.items()}


def _progress(rnd: int, rounds: int, rec: dict) -> str:
    mean = lambda k: float(np.mean(rec[k]))  # noqa: E731  (over members)
    per_uav = ",".join(f"{x:.2f}" for x in np.mean(np.asarray(rec["valid_agreement_per_uav"]), 0))
    text = f"round {rnd}/{rounds}: student P {mean('valid_student_p'):.4f}"
    if "valid_student_p_set" in rec:  # the P above is over the set and the draws; the teacher's on the set
        text += f" (on the set alone {mean('valid_student_p_set'):.4f})"
    text += f"  teacher P {mean('valid_teacher_p'):.4f}  agreement {mean('valid_agreement'):.3f} (per UAV {per_uav})"
    if "train_loss" in rec:
        loss = np.mean(np.asarray(rec["train_loss"]), 0)
        text += (f"  loss {loss[0]:.3f} -> {float(np.mean(rec['train_loss_after'])):.3f}"
                 f"  train agreement {mean('train_agreement_before'):.3f} -> {mean('train_agreement_after'):.3f}"
                 f"  targets take the teacher's {mean('targets_take_teacher'):.3f}")
    if any(rec["undone"]):
        who = ",".join(str(i) for i, u in enumerate(rec["undone"]) if u)
        text += f"  undone (member {who}: below the kept student's P; kept P {mean('kept_student_p'):.4f})"
    return text + f"  {rec['round_wall_s']:.1f} s"


def improve_run(run_dir, out, ic: ImproveConfig | None = None, *, resume: bool = False, progress: bool = True,
                stop_after: int | None = None) -> dict:
    """Improve the MAPPO run in `run_dir` into the run directory `out` (module docstring), or with
    resume=True continue `out` (run_dir None; ic None, or the run's settings or a dict of options with
    only `rounds` changed).
    stop_after: leave after that many rounds, as a crash would (tests). -> the summary ({} when
    stopped early)."""
    out = Path(out)
    with contextlib.ExitStack() as held:
        try:
            return _improve_run(held, run_dir, out, ic, resume, progress, stop_after)
        except OSError as e:
            text = str(WriteFailed.of(e, out)).replace("oc-mappo train --resume", "oc-mappo improve --resume")
            raise WriteFailed(text.replace(" (inside a sweep: rerun the sweep with --resume)", "")) from None


def _source(run_dir, checkpoint: str = "last", seed: int = 0):
    """-> (config, state with the student's params, meta, the source's own Params: what a teacher
    over the source rolls out)."""
    run_dir = Path(run_dir)
    if not (run_dir / "config.json").is_file():
        raise ValueError(f"--run {run_dir}: no config.json; not a training run directory")
    if not runs.is_complete(run_dir):
        raise ValueError(f"--run {run_dir}: no summary.json; not a finished training run")
    algo = runs.read_json(run_dir / "config.json").get("train", {}).get("algo", "mappo")
    if algo != "mappo":
        raise ValueError(f"--run {run_dir}: a {algo} run; improve needs a MAPPO run (the teacher rolls its actor "
                         "out, and the student is that actor)")
    config, _, (state, best), meta = load_run(run_dir)
    if checkpoint == "best":  # the actor of the run's best validation score; the critic is the last one's
        state = state.replace(params=state.params._replace(actor=best["params"]))
    if config.train_cells:  # its rounds would draw at the padded size alone, and its teacher roll past the horizons
        raise ValueError(f"--run {run_dir}: a run over sizes (train_cells {list(map(list, config.train_cells))}); "
                         "improve takes runs of one size for now")
    source = state.params
    if checkpoint == "fresh":  # a new actor of the run's shape, from the rounds' seed; the teacher keeps the last
        m = jax.tree.leaves(source)[0].shape[0]
        fresh = build_algorithm(config).init_seeds(jax.random.split(jax.random.PRNGKey(seed), m))
        state = state.replace(params=source._replace(actor=fresh.params.actor))
    return config, state, meta, source


def _training_wall(run_dir: Path) -> float | None:
    """The source run's training wall time, its metrics.jsonl's last record's (None where it has none)."""
    records = runs.MetricsLog(Path(run_dir) / "metrics.jsonl").read()  # [] where the file is missing
    wall = records[-1].get("wall_s") if records else None
    return float(wall) if isinstance(wall, (int, float)) else None


def _resume_settings(out: Path, ic: ImproveConfig | dict | None) -> tuple[dict, ImproveConfig]:
    saved = runs.read_json(out / "config.json")
    if "improve" not in saved:
        raise ValueError(f"--resume {out}: not an improve run (its config.json has no improve settings); a training "
                         "run continues with oc-mappo train --resume")
    stored = ImproveConfig.from_dict(saved["improve"])
    if ic is None:
        return saved, stored
    if isinstance(ic, dict):  # the options given beside --resume
        ic = ImproveConfig.from_dict({**stored.to_dict(), **ic})
    diff = [f"{k} ({a} -> {b})" for k, a, b in ((k, stored.to_dict()[k], v) for k, v in ic.to_dict().items())
            if a != b and k != "rounds"]
    if diff:
        raise ValueError(f"--resume {out}: these options differ from the run's config.json and cannot change on "
                         f"resume: {', '.join(diff)}; only --rounds can")
    return saved, ic


def _fixed_teacher(out: Path, saved: dict, ic: ImproveConfig):
    """On resume, the source's Params a teacher over the source rolls out, read from the source run
    again (None where the teacher rolls out the student)."""
    if ic.teacher_over != "source":
        return None
    src, update = Path(saved["improved_from"]["run"]), saved["improved_from"]["update"]
    try:
        # a fresh student's teacher is the source's last policy: no new student made for it
        _, _, meta, params = _source(src, "last" if ic.checkpoint == "fresh" else ic.checkpoint)
    except ValueError as e:
        raise ValueError(f"--resume {out}: its teacher rolls out the policy of {src}, which it cannot read now "
                         f"({e})") from None
    if int(meta["update"]) != update:
        raise ValueError(f"--resume {out}: its teacher rolled out {src} at update {update}, which is at update "
                         f"{meta['update']} now")
    return params


def _improve_run(held, run_dir, out: Path, ic, resume, progress, stop_after) -> dict:
    if resume:
        if not (out / "config.json").is_file():
            raise ValueError(f"--resume {out}: no config.json there; not an improve run directory")
        held.enter_context(runlock.hold(out))
        saved, ic = _resume_settings(out, ic)
        ic.check()
        config, _, (rs, best), meta = load_run(out)
        done = int(meta["update"])
        if runs.is_complete(out) and ic.rounds <= done:
            raise ValueError(f"--resume {out}: the run is complete (summary.json exists); give a larger --rounds to "
                             "go on")
        if ic.rounds < done:
            raise ValueError(f"--resume {out}: --rounds {ic.rounds} is below the {done} rounds already done")
        if ic.rounds != saved["improve"]["rounds"]:
            saved["improve"]["rounds"] = ic.rounds
            runs.write_json(out / "config.json", saved)
        (out / "summary.json").unlink(missing_ok=True)  # going on: the directory is unfinished
        scenarios, _ = validation_scenarios(config)
        draws = validation_draws(config, ic.valid_draws)
        wall_before = float(meta.get("wall_s", 0.0))
        source_params = _fixed_teacher(out, saved, ic)
    else:
        ic = (ic or ImproveConfig()).check()
        source, state, meta, source_params = _source(run_dir, ic.checkpoint, ic.seed)
        ic.check(source.env.max_steps)
        held.enter_context(runs.claimed_out_dir(out))
        m = jax.tree.leaves(state.params)[0].shape[0]
        config = dataclasses.replace(source, num_seeds=m, scenario_space=ic.scenario_space or source.scenario_space)
        tx = optimizer(ic.lr, ic.max_grad_norm)
        rs = state.replace(opt=OptStates(jax.vmap(tx.init)(state.params.actor), jax.vmap(tx.init)(state.params.critic)),
                           key=jax.random.split(jax.random.PRNGKey(ic.seed), m))
        scenarios, where = validation_scenarios(config)
        if "no validation set" in where["source"]:
            print(f"improve: {where['source']}", file=sys.stderr)
        draws = validation_draws(config, ic.valid_draws)
        if draws:  # the student's P (what rounds are kept by) over the set and these together
            where = {**where, "draws": len(draws), "draw_seed": VALID_DRAW_SEED}
        saved = {"train": config.to_dict(), "seed": ic.seed, "improve": ic.to_dict(),
                 "improved_from": {"run": str(run_dir), "update": int(meta["update"]), "seed": meta["seed"],
                                   "members": meta["labels"], "training_wall_s": _training_wall(run_dir)},
                 "validation": {**where, "num_scenarios": len(scenarios)}}
        runs.write_json(out / "config.json", saved)
        best = {"params": state.params.actor, "eval": np.full(m, -np.inf, np.float32), "update": np.zeros(m, np.int32)}
        done, wall_before = None, 0.0
    fixed = source_params if ic.teacher_over == "source" else None

    round_c, valid_c, compile_s = _programs(config, ic, rs, scenarios, fixed, draws)
    m = jax.tree.leaves(rs.params)[0].shape[0]
    valid_keys = jax.random.split(jax.random.PRNGKey(ic.seed + 1), m)  # the same every round: rounds compare
    log = runs.MetricsLog(out / "metrics.jsonl")
    # every round kept (rounds + 1 with round 0): the results score each round's student (experiments/improve.py)
    ckpt = held.enter_context(contextlib.closing(Checkpoints(out / "checkpoints", max_to_keep=ic.rounds + 1)))
    t_start = time.perf_counter() - wall_before
    trained_s = saved["improved_from"].get("training_wall_s")  # the source run's own, where it recorded one

    def record(rnd, rs, metrics, t0, before=None):
        """Validate the round's student, undo it (per member) where it lowers the kept student's P
        unless keep_worse, keep the best, log, checkpoint -> the state the next round starts from."""
        nonlocal best, kept
        figs = _host(valid_c(rs.params, rs.hparams.gamma, valid_keys, fixed))
        p = np.asarray(figs["valid_student_p"], np.float32)
        undone = np.zeros(m, bool) if before is None or ic.keep_worse else p < best["eval"]
        if undone.any():
            rs = undo(before, rs, undone)
        kept = {k: [old if u else new for u, old, new in zip(undone, kept[k], figs[k])] if kept else figs[k]
                for k in KEPT_FIGURES}
        better = p > best["eval"]
        best = {"params": jax.tree.map(lambda a, b: jnp.where(better.reshape((-1,) + (1,) * (a.ndim - 1)), a, b),
                                       rs.params.actor, best["params"]),
                "eval": np.where(better, p, best["eval"]).astype(np.float32),
                "update": np.where(better, rnd, best["update"]).astype(np.int32)}
        rec = {"round": rnd, **metrics, **figs, "undone": undone.tolist(), "kept_student_p": kept["valid_student_p"],
               "round_wall_s": time.perf_counter() - t0, "wall_s": time.perf_counter() - t_start}
        if trained_s is not None:  # train + improve, the figure issue-sized budgets are set in
            rec["with_training_wall_s"] = trained_s + rec["wall_s"]
        log.write(rec)
        ckpt.save(rnd, (rs, best), {"update": rnd, "wall_s": time.perf_counter() - t_start})
        if progress:
            print(_progress(rnd, ic.rounds, rec), file=sys.stderr, flush=True)
        return rs

    kept: dict = {}
    if done is None:  # the starting student: round 0
        rs = record(0, rs, {}, time.perf_counter())
        done = 0
    else:
        best = {**best, "eval": np.asarray(best["eval"], np.float32), "update": np.asarray(best["update"], np.int32)}
        ckpt.drop_beyond_kept()
        log.truncate_after(done, key="round")
        kept = _kept_figures(log.read(), m)
    while done < ic.rounds:
        if stop_after is not None and done >= stop_after:
            return {}
        t0 = time.perf_counter()
        before = rs
        rs, metrics = round_c(rs, jnp.float32(ic.min_gain), fixed)
        metrics = _host(metrics)
        done += 1
        rs = record(done, rs, metrics, t0, before)
    ckpt.close()
    wall = time.perf_counter() - t_start
    algo = build_algorithm(config)
    labels = [{"seed_index": i} for i in range(m)]
    summary = report(config, algo, rs, best, out, ic.seed, labels)
    recs = log.read()
    summary.update(improve={**kept, "undone_rounds": [sum(r["undone"][i] for r in recs) for i in range(m)]},
                   rounds=ic.rounds, wall_s=wall, compile_s=compile_s, num_members=m)
    runs.write_json(out / "summary.json", summary)
    return summary
