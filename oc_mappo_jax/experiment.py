"""Experiment mode: the jitted trainer cut into blocks of updates, with the host work in between
(metrics.jsonl, progress, evaluation, orbax checkpoints) and a run directory at the end.

Resuming replays nothing: the checkpoint holds the whole RunnerState (RNG included) at a block
boundary, and the blocks after it are the same compiled computations, so a resumed run ends
exactly where an uninterrupted one does.

Members: one run trains M = settings x seeds members in one vmapped program. Without `hparams` the
members are `num_seeds` seeds of the config; with `hparams` (a list of K dicts of HParams fields, as
a sweep gives) member k * num_seeds + s is setting k with seed s, and every setting sees the same
seed keys, so a setting trained inside a batch equals that setting trained alone.

Best checkpoint: after every block each member's argmax policy is evaluated; the best evaluated
policy so far is kept beside the last one (in the same checkpoint), and both are reported, so a run
that falls late never ends below where it has been.

Crash safety: a block's metrics are appended before its checkpoint is saved, and a resume cuts
metrics.jsonl back to the last checkpoint (a torn last line included), so a kill at any moment
leaves a run that `--resume` completes with every update logged once. SIGINT / SIGTERM stop at the
next block boundary, after its checkpoint (`Interrupted`, exit status 128 + signal).

Numerical safety: each update's metrics and state are checked for NaN / inf inside the jitted block
(a flag per quantity, returned with the metrics); a non-finite update stops the run before its
block is checkpointed (`NonFiniteError`), or, in a batch of sweep settings, is reported once per
member and left to the sweep to fail.

Devices and hosts: the state is placed on a mesh of `devices` devices (agents/sharding.py), the
environment batch split over them; with several processes (jax.distributed) only process 0 writes
the run directory, and every process saves its part of the Orbax checkpoint.
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import errno
import json
import os
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import runlock, runs
from .agents import sharding
from .agents.config import HParams, TrainConfig
from .agents.mappo import PER_ENV_FIELDS, make_trainer
from .checkpoint import Checkpoints, SaveFailed, committed_steps
from .evaluate import ActorMaker, default_scenarios, evaluate_to_dir, make_quick_eval, mean_stderr, public


class Progress:
    """One status line on stderr, rewritten in place (plain lines when stderr is not a terminal)."""

    def __init__(self, total: int, enabled: bool = True):
        self.total, self.enabled, self.tty = total, enabled, sys.stderr.isatty()

    def show(self, done: int, text: str) -> None:
        if not self.enabled:
            return
        width = 24
        bar = "#" * int(width * done / self.total) + "-" * (width - int(width * done / self.total))
        line = f"[{bar}] {done}/{self.total} {text}"
        print(("\r" + line) if self.tty else line, end="" if self.tty else "\n", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.enabled and self.tty:
            print(file=sys.stderr)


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
        return Algorithm(tr.init_seeds, tr.update, tr.logits_fn, lambda s: s.actor_params, True, {},
                         PER_ENV_FIELDS).with_maker()
    from .agents.d3qn import D3QNConfig, make_d3qn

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


def _initial(algo: Algorithm, keys, hp, mesh, made=None):
    """The checkpointed tree: the runner states and, per member, the best evaluated policy so far,
    created in place on the mesh (split per sharding.state_shardings) -> ((rs, best), their
    shardings). made: a dict to keep that compiled creation in, for the next run of the same
    programs (see _programs)."""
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


class _Programs(NamedTuple):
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


def _programs(config: TrainConfig, algo: Algorithm, n_dev: int) -> _Programs:
    """The programs of `config`, whose algorithm `algo` was just built from it: the kept ones if a
    run of the same config made them, else built around `algo` and kept (the 4 latest configs)."""
    fields = config.to_dict()
    for f in _NOT_COMPILED + (() if config.anneal_lr else ("num_updates",)):
        fields.pop(f)
    key = (build_algorithm, json.dumps(fields, sort_keys=True), json.dumps(algo.extra, sort_keys=True), n_dev)
    if key in _PROGRAMS:
        _PROGRAMS.move_to_end(key)
        return _PROGRAMS[key]
    quick_eval = make_quick_eval(algo.make_policy, default_scenarios(config.env, config.target_spread))
    _PROGRAMS[key] = _Programs(algo, quick_eval, sharding.make_mesh(n_dev), {}, {})
    while len(_PROGRAMS) > _KEEP_PROGRAMS:
        _PROGRAMS.popitem(last=False)
    return _PROGRAMS[key]


@jax.jit
def _keep_best(new, old, better):
    """Per member (leading axis), the new policy params where `better`, else the old: module level,
    so every run of the same shapes finds it compiled."""
    return jax.tree.map(lambda a, b: jax.numpy.where(better.reshape((-1,) + (1,) * (a.ndim - 1)), a, b), new, old)


def load_run(run_dir: str | Path):
    """A training run directory's config, algorithm, last checkpointed state (runner states and
    best policies) and its metadata (the checkpoint's, plus the run's "seed" and member "labels")."""
    run_dir = Path(run_dir)
    if not (run_dir / "config.json").is_file():
        raise ValueError(f"--run {run_dir}: no config.json; not a training run directory")
    saved = runs.read_json(run_dir / "config.json")
    config = TrainConfig.from_dict(saved["train"])
    # the kept programs' algorithm: the same logits_fn, so evaluations compiled before are found
    algo = _programs(config, build_algorithm(config, saved), 1).algo
    keys, hp, labels = members(config, saved["seed"], saved.get("hparams"))
    m = keys.shape[0]
    rs_like = jax.eval_shape(algo.init_seeds, keys, hp)  # shapes only: restoring needs no initial values
    like = (rs_like, {"params": algo.policy_params(rs_like), "eval": np.zeros(m, np.float32),
                      "update": np.zeros(m, np.int32)})
    ckpt = Checkpoints(run_dir / "checkpoints")
    try:
        state, meta = ckpt.restore(like)
    finally:
        ckpt.close()
    return config, algo, state, {**meta, "seed": saved["seed"], "labels": labels}


class Interrupted(SystemExit):
    """SIGINT or SIGTERM stopped train_run at a block boundary, after saving its checkpoint. A
    SystemExit (status 128 + the signal): the process ends without a traceback, through any caller."""


class WriteFailed(ValueError):
    """A run's file could not be written (OSError): one line naming what, where, why, and the update
    `--resume` continues from (the newest committed checkpoint, which a failed save never touches)."""

    @classmethod
    def of(cls, e: OSError, out: Path) -> WriteFailed:
        if isinstance(e, SaveFailed):
            what = f"saving update {e.step}" if e.step is not None else "saving a checkpoint"
        elif e.filename:
            what = f"writing {os.path.relpath(e.filename, out) if _inside(e.filename, out) else e.filename}"
        else:
            what = "writing"
        why = {errno.ENOSPC: "disk full", errno.EDQUOT: "disk quota exceeded"}.get(e.errno)
        fix = "free space" if why else "make it writable"
        why = why or f"cannot write ({e.strerror or e})"
        steps = committed_steps(out / "checkpoints")
        if not (out / "config.json").is_file():
            return cls(f"{why} while {what} in {out}: {fix}, then run the command again with a new --out "
                       "(nothing was trained)")
        where = f"continues from update {steps[-1]}" if steps else "starts it again from update 0"
        return cls(f"{why} while {what} in {out}: {fix}, then `oc-mappo train --resume {out}` {where} "
                   "(inside a sweep: rerun the sweep with --resume)")


def _inside(path, out: Path) -> bool:
    try:
        Path(path).absolute().relative_to(out.absolute())
        return True
    except ValueError:
        return False


class NonFiniteError(ValueError):
    """An update produced NaN or inf; the run stopped with the checkpoint before it kept."""


class _StopRequests:
    """While active (main thread only): SIGINT / SIGTERM ask for a stop at the next block boundary;
    a second one ends the process at once (unsaved, as a kill would: the last checkpoint stays)."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self.signum, self._old = None, {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            self._old = {s: signal.signal(s, self._handle) for s in self.SIGNALS}
        return self

    def __exit__(self, *exc):
        for s, h in self._old.items():
            signal.signal(s, h)

    def _handle(self, signum, _frame):
        name = signal.Signals(signum).name
        if self.signum is not None:
            print(f"\n{name} again: stopping now; the run continues from its last checkpoint with --resume",
                  file=sys.stderr, flush=True)
            os._exit(128 + signum)
        self.signum = signum
        print(f"\n{name}: stopping after this block, once its checkpoint is saved ({name} again: stop now)",
              file=sys.stderr, flush=True)

    def pending(self) -> int | None:
        """The signal asked for, agreed over all processes (any process's request stops them all)."""
        if jax.process_count() == 1:
            return self.signum
        from jax.experimental import multihost_utils

        got = multihost_utils.process_allgather(np.int32(self.signum or 0))
        return int(np.max(got)) or None


def finite_flags(state, metrics: dict) -> dict:
    """Traceable: for each float metric and each top-level field of the state, whether all its
    values are finite (state fields as "state.<field>")."""
    flags = {k: jnp.all(jnp.isfinite(v)) for k, v in metrics.items() if jnp.issubdtype(v.dtype, jnp.inexact)}
    groups: dict[str, list] = {}
    for path, leaf in jax.tree_util.tree_flatten_with_path(state)[0]:
        if jnp.issubdtype(leaf.dtype, jnp.inexact):
            name = getattr(path[0], "name", getattr(path[0], "key", str(path[0])))
            groups.setdefault(f"state.{name}", []).append(jnp.all(jnp.isfinite(leaf)))
    flags.update({k: jnp.all(jnp.stack(v)) for k, v in groups.items()})
    return flags


def first_nonfinite(flags: dict) -> tuple[int, list[int], list[str]] | None:
    """Host side, flags {name: bool [M, n]} of one block: None if all finite, else (the first
    update j of the block with a non-finite quantity, the members affected, the quantities)."""
    bad = ~np.stack([np.asarray(v) for v in flags.values()])  # [Q, M, n]
    if not bad.any():
        return None
    j = int(np.flatnonzero(bad.any(axis=(0, 1)))[0])
    names = [k for k, b in zip(flags, bad) if b[:, j].any()]
    return j, np.flatnonzero(bad[:, :, j].any(axis=0)).tolist(), names


# Options a resumed run may change: they shape no array of the checkpoint and are read fresh by the
# loop. Everything else is fixed by the checkpoint (shapes, or HParams traced into its state).
RESUME_SAFE = ("num_updates", "log_every", "eval_envs", "eval_walks")


def resume_settings(out: Path, given, write: bool = True) -> tuple[dict, TrainConfig, list[str]]:
    """For `train --resume out` with `given` options (None, a full TrainConfig, or a dict of
    TrainConfig fields with "env" as a dict of EnvParams overrides): -> (config.json's content,
    the config to continue with, the changes applied). Safe changes (RESUME_SAFE) are applied and
    written to config.json; any other change is a one-line ValueError naming the fields."""
    if not (out / "config.json").is_file():
        raise ValueError(f"--resume {out}: no config.json there; not a training run directory")
    saved = runs.read_json(out / "config.json")
    stored = TrainConfig.from_dict(saved["train"])
    if given is None:
        given = stored
    elif isinstance(given, dict):
        given = dict(given)
        env_over = given.pop("env", None) or {}
        given = dataclasses.replace(stored, **given, **({"env": dataclasses.replace(stored.env, **env_over)}
                                                         if env_over else {}))
    old, new = stored.to_dict(), given.to_dict()
    diff = {k: (old[k], new[k]) for k in old if old[k] != new[k] and k != "env"}
    diff.update({f"env.{k}": (old["env"][k], new["env"][k]) for k in old["env"] if old["env"][k] != new["env"][k]})
    unsafe = [k for k in diff if k not in RESUME_SAFE]
    if unsafe:
        raise ValueError(f"--resume {out}: these options differ from the run's config.json and cannot change on "
                         "resume: " + ", ".join(f"{k} ({diff[k][0]} -> {diff[k][1]})" for k in unsafe)
                         + f"; only {', '.join(RESUME_SAFE)} can")
    ckpt = Checkpoints(out / "checkpoints")
    try:
        done = ckpt.latest_step() or 0
    finally:
        ckpt.close()
    if given.num_updates < done:
        raise ValueError(f"--resume {out}: --num-updates {given.num_updates} is below the {done} updates already done")
    if runs.is_complete(out) and given.num_updates <= done:
        raise ValueError(f"--resume {out}: the run is complete (summary.json exists); give a larger --num-updates "
                         "to train on")
    applied = [f"{k} {a} -> {b}" for k, (a, b) in diff.items()]
    if applied and write:
        saved["train"] = given.to_dict()
        saved.setdefault("resumed", []).append({"at_update": done, "changed": applied})
        runs.write_json(out / "config.json", saved)
        (out / "summary.json").unlink(missing_ok=True)  # training again: the directory is unfinished
    return saved, given, applied


def _take_seed(tree, i: int):
    return jax.tree.map(lambda x: x[i], tree)


def train_run(config: TrainConfig | None, out: str | Path, seed: int = 0, resume: bool = False,
              progress: bool = True, stop_after: int | None = None, extra: dict | None = None,
              hparams: list[dict] | None = None, devices: int | str | None = None,
              on_nonfinite: str | None = None) -> dict:
    """Train `config` (MAPPO or D3QN, by config.algo) into the run directory `out`, or continue it
    with resume=True. extra: algorithm-specific settings (e.g. {"d3qn": D3QNConfig().to_dict()}).
    hparams: K settings (dicts of HParams fields) trained together, each on num_seeds seeds.
    stop_after: leave after that many updates, as a crash would (for tests and budgets).
    devices: devices to split the environment batch over (sharding.resolve_devices: default 1, or
    every device with several processes; "all").
    on_nonfinite: "stop" (raise NonFiniteError, the last good checkpoint kept) or "warn" (once per
    member; the default for a batch of hparams, whose sweep fails the diverged settings itself).
    Returns the summary dict (also in summary.json), or {} when stopped early (and on processes
    other than 0). SIGINT / SIGTERM: saves at the block's end and raises Interrupted.
    One writer: process 0 holds the directory's lock (runlock) from before it reads or writes
    anything to the end; another writer's lock is runlock.Busy. A write that fails (a full disk, a
    read-only directory) is WriteFailed, naming what and where and the update a resume starts from."""
    out = Path(out)
    with contextlib.ExitStack() as held:
        try:
            return _train_run(held, config, out, seed, resume, progress, stop_after, extra, hparams, devices,
                              on_nonfinite)
        except OSError as e:
            raise WriteFailed.of(e, out) from None


def _train_run(held: contextlib.ExitStack, config, out: Path, seed, resume, progress, stop_after, extra, hparams,
               devices, on_nonfinite) -> dict:
    """train_run, the lock taken into `held`."""
    primary = jax.process_index() == 0
    if resume and primary and (out / "config.json").is_file():  # (no lock file in what is no run)
        held.enter_context(runlock.hold(out))
    if resume:  # config: None, a TrainConfig or a dict of changed options (see resume_settings)
        saved, config, applied = resume_settings(out, config, write=primary)
        seed, extra, hparams = saved["seed"], saved, saved.get("hparams")
        if applied and primary:
            print(f"resume {out}: applied {'; '.join(applied)}", file=sys.stderr)
    on_nonfinite = on_nonfinite or ("warn" if hparams else "stop")
    if on_nonfinite not in ("stop", "warn"):
        raise ValueError(f"on_nonfinite: {on_nonfinite!r}; choose stop or warn")
    algo = build_algorithm(config, extra)
    n_dev = sharding.resolve_devices(devices, config.num_envs, algo.per_env)
    programs = _programs(config, algo, n_dev)
    algo = programs.algo
    if not resume and primary:  # every check passed: only now is there a directory
        runs.prepare_out_dir(out)
        held.enter_context(runlock.hold(out))
        if any(p.name != runlock.LOCK_FILE for p in out.iterdir()):  # a writer came and went meanwhile
            raise ValueError(f"--out {out}: directory exists and is not empty; choose a new one")
    keys, hp, labels = members(config, seed, hparams)
    keys = np.asarray(keys)  # host values: every process passes the same ones into the global program
    m_count = len(labels)
    if not resume and primary:
        runs.write_json(out / "config.json", {"train": config.to_dict(), "seed": seed, **algo.extra,
                                              **({"hparams": hparams} if hparams else {})})
    _sync("config written")
    # the best policy is kept by its argmax P on the final report's scenarios (default_scenarios)
    quick_eval, mesh = programs.quick_eval, programs.mesh
    (rs, best), state_sh = _initial(algo, keys, hp, mesh, programs.made)
    compile_s = 0.0

    def checked_update(r):
        r, m = algo.update(r)
        return r, (m, finite_flags(r, m))

    def block(n: int, rs):
        """The compiled block of n updates (compiled ahead of time, so compile time is apart):
        -> (state, (metrics, finite flags)), both [M, n] per leaf."""
        nonlocal compile_s
        key = (n, m_count, hp is None)
        if key not in programs.blocks:
            t = time.perf_counter()
            fn = jax.jit(over_members(config.member_batching,
                                      lambda r: jax.lax.scan(lambda r, _: checked_update(r), r, None, length=n)),
                         in_shardings=(state_sh,), out_shardings=(state_sh, sharding.replicated(mesh)))
            programs.blocks[key] = fn.lower(rs).compile()
            compile_s += time.perf_counter() - t
        return programs.blocks[key]

    ckpt = Checkpoints(out / "checkpoints")
    log = runs.MetricsLog(out / "metrics.jsonl") if primary else None
    done, wall_before = 0, 0.0
    if resume and ckpt.latest_step() is not None:  # else: killed before its first checkpoint, start over
        (rs, best), meta = ckpt.restore((rs, best))
        ckpt.drop_beyond_kept()  # a kill between a commit and Orbax's cleanup leaves one step too many
        best = {**best, "eval": np.asarray(best["eval"]), "update": np.asarray(best["update"])}
        done, wall_before = int(meta["update"]), float(meta["wall_s"])
    if resume and log:
        log.truncate_after(done - 1)

    bar = Progress(config.num_updates, progress and primary)
    t_start = time.perf_counter() - wall_before
    eval_keys = np.asarray(jax.random.split(jax.random.PRNGKey(seed + 1), m_count))
    warned: set = set()
    diverged: set = set()
    stops = _StopRequests()
    try:
        with stops:
            while done < config.num_updates:
                n = min(config.log_every, config.num_updates - done)
                if stop_after is not None:
                    n = min(n, stop_after - done)
                    if n <= 0:
                        return {}
                fn = block(n, rs)
                t0 = time.perf_counter()
                rs_next, (m, flags) = fn(rs)
                m, flags = sharding.to_host((m, flags))
                dt = time.perf_counter() - t0
                bad = first_nonfinite(flags)
                if bad is not None and on_nonfinite == "stop":
                    j, who, names = bad
                    if log:
                        for rec in _records(m, done, j + 1, config.batch_size, t_start, 0.0):
                            log.write(rec)
                    ckpt.close()
                    raise NonFiniteError(
                        f"update {done + j}: non-finite {', '.join(names)} (member(s) {who}); stopped, the last "
                        f"good checkpoint (update {done}) is kept in {out / 'checkpoints'}")
                rs = rs_next
                params_now = algo.policy_params(rs)
                evals = sharding.to_host(quick_eval(params_now, eval_keys))
                better = evals > best["eval"]
                best = {"params": _keep_best(params_now, best["params"], better),
                        "eval": np.where(better, evals, best["eval"]).astype(np.float32),
                        "update": np.where(better, done + n, best["update"]).astype(np.int32)}
                steps_per_s = n * config.batch_size * m_count / dt
                if log:
                    recs = _records(m, done, n, config.batch_size, t_start, steps_per_s)
                    recs[-1]["eval_detection_prob_predicted"] = evals.tolist()
                    for rec in recs:
                        log.write(rec)
                done += n
                ckpt.save(done, (rs, best), {"update": done, "wall_s": time.perf_counter() - t_start})
                bar.show(done, _progress_text(m, evals, steps_per_s))
                if primary:
                    _warn_if_deterministic(m, done, config.num_updates, warned)
                    if bad is not None:
                        _warn_nonfinite(bad, done - n, diverged)
                signum = stops.pending()
                if signum:
                    ckpt.close()
                    bar.close()
                    if primary:
                        print(f"{signal.Signals(signum).name}: stopped at update {done} of {config.num_updates}, "
                              f"saved in {out / 'checkpoints'}; continue with: oc-mappo train --resume {out} "
                              "(inside a sweep: rerun the sweep with --resume)",
                              file=sys.stderr, flush=True)
                    raise Interrupted(128 + signum)
            ckpt.close()
            wall = time.perf_counter() - t_start
            if jax.process_count() > 1:  # every process takes part in the gather; process 0 reports
                from jax.experimental import multihost_utils

                rs, best = multihost_utils.process_allgather(rs, tiled=True), sharding.to_host(best)
            if not primary:
                return {}
            summary = report(config, algo, rs, best, out, seed, labels)
    finally:
        bar.close()
        ckpt.close()
    env_steps = config.num_updates * config.batch_size * m_count
    summary.update(wall_s=wall, compile_s=compile_s, env_steps=env_steps, env_steps_per_s=env_steps / wall,
                   updates=config.num_updates, num_seeds=config.num_seeds, num_members=m_count, devices=n_dev)
    runs.write_json(out / "summary.json", summary)
    return summary


def _sync(name: str) -> None:
    """With several processes: wait here until every process has come (process 0 wrote first)."""
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        multihost_utils.sync_global_devices(name)


def _records(m: dict, done: int, n: int, batch_size: int, t_start: float, steps_per_s: float) -> list[dict]:
    """metrics.jsonl lines for the first n updates of a block (m: metric -> [M, >= n])."""
    recs = []
    for j in range(n):
        rec = {"update": done + j, "env_steps": (done + j + 1) * batch_size,
               "wall_s": time.perf_counter() - t_start, "env_steps_per_s": steps_per_s}
        rec.update({k: np.asarray(v)[:, j].tolist() for k, v in m.items()})
        recs.append(rec)
    return recs


def _warn_nonfinite(bad: tuple, done: int, warned: set) -> None:
    """Once per member: a non-finite update in a run that goes on (a sweep batch)."""
    j, who, names = bad
    new = [i for i in who if i not in warned]
    if new:
        warned.update(new)
        print(f"\nwarning: member(s) {new} went non-finite at update {done + j} ({', '.join(names)}); "
              "the others train on", file=sys.stderr)


def _progress_text(m: dict, evals: np.ndarray, steps_per_s: float) -> str:
    """The progress line: what the learner is doing, beside what it scores."""
    last = lambda k: float(np.mean(m[k][:, -1]))  # noqa: E731  (mean over members, last update)
    text = f"P(train) {last('detection_prob_predicted'):.3f}  P(eval, argmax) {float(evals.mean()):.3f}"
    if "epsilon" in m:
        text += f"  eps {last('epsilon'):.3f}"
    if "entropy" in m:
        text += (f"  ent {last('entropy'):.3f}  kl {last('approx_kl'):.1e}  clip {last('clip_frac'):.2f}"
                 f"  ev {last('explained_variance'):.2f}  V {last('value_mean'):.1f}/{last('return_to_go_mean'):.1f}")
    return text + f"  {steps_per_s:,.0f} env-steps/s"


# below this mean entropy per UAV (nats; uniform over 3 actions is 1.10) the sampled policy is
# essentially its argmax, and PPO has nothing left to explore with
DETERMINISTIC_ENTROPY = 0.01


def _warn_if_deterministic(m: dict, done: int, total: int, warned: set) -> None:
    """Once per member: its policy stopped exploring with budget left."""
    if "entropy" not in m or done >= total:
        return
    ent = np.asarray(m["entropy"])[:, -1]
    low = [i for i in np.flatnonzero(ent < DETERMINISTIC_ENTROPY).tolist() if i not in warned]
    if low:
        warned.update(low)
        print(f"\nwarning: the policy of member(s) {low} has become deterministic (entropy "
              f"{float(ent[low].min()):.1e}) at update {done} of {total}: the rest of the budget explores nothing",
              file=sys.stderr)


def report(config: TrainConfig, algo: Algorithm, state, best: dict, out: Path, seed: int,
           labels: list[dict], *, scenarios=None, num_episodes: int | None = None, num_walks: int | None = None,
           key=None, headline: tuple[int, str] = (0, "last")) -> dict:
    """Evaluate every member's last and best policy (argmax, and sampled where the algorithm has
    one) on `scenarios` (default: evaluate.default_scenarios of the run's env and spread, the set the
    training loop kept its best policy by) with num_episodes / num_walks (default: the config's
    eval_envs / eval_walks) and the key PRNGKey(seed + 2) unless given. The headline policy
    (member, "last" | "best") writes plans.jsonl, plan.json and tracks.png and is the top level.
    -> summary figures: the headline at top level, every member under per_seed (its best policy
    under "best"), and the spread over members under over_seeds."""
    scenarios = default_scenarios(config.env, config.target_spread) if scenarios is None else scenarios
    make = algo.make_policy
    common = dict(stochastic=algo.sampled_eval, num_episodes=num_episodes or config.eval_envs,
                  num_walks=num_walks or config.eval_walks,
                  key=jax.random.PRNGKey(seed + 2) if key is None else key)
    head_i, head_which = headline
    title = f"{config.algo.upper()} ({config.preset}, argmax"
    per_seed = []
    for i, label in enumerate(labels):
        last = evaluate_to_dir(out, scenarios, make, _take_seed(algo.policy_params(state), i), title=title + ")",
                               write_files=(i, "last") == (head_i, head_which), **common)
        best_fig = evaluate_to_dir(out, scenarios, make, _take_seed(best["params"], i),
                                   title=title + f", best: update {int(best['update'][i])})",
                                   write_files=(i, "best") == (head_i, head_which), **common)
        best_fig["update"] = int(best["update"][i])
        per_seed.append({**label, **last, "best": best_fig})
    head = per_seed[head_i] if head_which == "last" else {**labels[head_i], **per_seed[head_i]["best"]}
    summary = {**head, "checkpoint": head_which}
    summary["per_seed"] = per_seed
    summary["over_seeds"] = spread_over_members(per_seed)
    summary["policy"] = config.algo
    return public(summary)


def spread_over_members(per_seed: list[dict]) -> dict:
    """Over members, for the last and the best policy: mean, min, max of the predicted and Monte
    Carlo P, and "stderr", the standard error of that mean with members and scenarios both counted
    as random draws, and walk noise (evaluate.mean_stderr on the members x episodes table)."""
    out = {"num_members": len(per_seed)}
    for name, key in (("detection_prob_predicted", "predicted"), ("detection_prob_monte_carlo", "monte_carlo")):
        for which, get in (("last", lambda r: r), ("best", lambda r: r["best"])):
            v = np.asarray([get(r)[name] for r in per_seed], np.float64)
            fig = {"mean": float(v.mean()), "min": float(v.min()), "max": float(v.max())}
            per = [get(r).get("per_episode", {}) for r in per_seed]
            if all(key in p for p in per):
                walk = np.asarray([p["walk_var"] for p in per]) if key == "monte_carlo" else None
                fig["stderr"] = mean_stderr(np.asarray([p[key] for p in per]), walk)
            out[f"{name}_{which}"] = fig
    return out
