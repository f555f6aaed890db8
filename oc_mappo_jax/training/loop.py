"""Experiment mode: the jitted trainer cut into blocks of updates, with the host work in between
(metrics.jsonl, progress, evaluation, orbax checkpoints) and a run directory at the end.

In order: `_set_up` (every check, the directory, the programs), `restore_or_init`, then per block
`run_block` (the compiled updates; the NaN stop) and `after_block` (evaluate, keep the best, log,
checkpoint), `_stop_if_asked` (signals), and `_finish` (summary.json, with greedy's and the beam's
P on the same scenarios beside the policy's: report.yardsticks; a run over sizes is reported cell by
cell, report.report_over_sizes).

Resuming replays nothing: the checkpoint holds the whole RunnerState (RNG included) at a block
boundary, and the blocks after it are the same compiled computations, so a resumed run ends
exactly where an uninterrupted one does.

Members: one run trains M = settings x seeds members in one vmapped program. Without `hparams` the
members are `num_seeds` seeds of the config; with `hparams` (a list of K dicts of HParams fields, as
a sweep gives) member k * num_seeds + s is setting k with seed s, and every setting sees the same
seed keys, so a setting trained inside a batch equals that setting trained alone.

Best checkpoint: after every block each member's argmax policy is evaluated, on the space's
validation set where it has one (scenarios.selection_scenarios; never the evaluation set); the best
evaluated policy so far is kept beside the last one (in the same checkpoint), and both are
reported, so a run that falls late never ends below where it has been.

Crash safety: a block's metrics are appended before its checkpoint is saved, and a resume cuts
metrics.jsonl back to the last checkpoint (a torn last line included), so a kill at any moment
leaves a run that `--resume` completes with every update logged once. SIGINT / SIGTERM stop at the
next block boundary, after its checkpoint (`Interrupted`, exit status 128 + signal).

Numerical safety: each update's metrics and state are checked for NaN / inf inside the jitted block
(a flag per quantity, returned with the metrics); a non-finite update stops the run before its
block is checkpointed (`NonFiniteError`), or, in a batch of sweep settings, is reported once per
member and left to the sweep to fail.

Devices and hosts: the state is placed on a mesh of `devices` devices (training/sharding.py), the
environment batch split over them; with several processes (jax.distributed) only process 0 writes
the run directory, and every process saves its part of the Orbax checkpoint.
"""

from __future__ import annotations

import contextlib
import dataclasses
import signal
import sys
import time
from pathlib import Path

import jax
import numpy as np

from . import programs, runlock, runs, sharding
from ..agents.config import TrainConfig
from .checkpoint import Checkpoints
from .guards import (Interrupted, NonFiniteError, StopRequests, WriteFailed, finite_flags,  # noqa: F401
                     first_nonfinite, warn_if_deterministic, warn_nonfinite)
from ..evaluate import default_scenarios
from .programs import Algorithm, Programs, initial_state, keep_best, members, over_members
from .report import Progress, metric_records, progress_text, report, report_over_sizes, yardsticks


def load_run(run_dir: str | Path, step: int | None = None):
    """A training run directory's config, algorithm, last checkpointed state (runner states and
    best policies; with `step`, that checkpoint's) and its metadata (the checkpoint's, plus the
    run's "seed" and member "labels")."""
    run_dir = Path(run_dir)
    if not (run_dir / "config.json").is_file():
        raise ValueError(f"--run {run_dir}: no config.json; not a training run directory")
    saved = runs.read_json(run_dir / "config.json")
    if "train" not in saved:
        kind = {"eval": "an eval directory", "ga": "a ga directory"}.get(next(iter(saved), None), "not a run")
        raise ValueError(f"--run {run_dir}: {kind}, not a training run (its config.json has no train config)")
    config = TrainConfig.from_dict(saved["train"])
    # the kept programs' algorithm: the same logits_fn, so evaluations compiled before are found
    algo = programs.PROGRAMS.get(config, programs.build_algorithm(config, saved), 1).algo
    keys, hp, labels = members(config, saved["seed"], saved.get("hparams"))
    m = keys.shape[0]
    rs_like = jax.eval_shape(algo.init_seeds, keys, hp)  # shapes only: restoring needs no initial values
    like = (rs_like, {"params": algo.policy_params(rs_like), "eval": np.zeros(m, np.float32),
                      "update": np.zeros(m, np.int32)})
    ckpt = Checkpoints(run_dir / "checkpoints")
    try:
        state, meta = ckpt.restore(like, step)
    finally:
        ckpt.close()
    return config, algo, state, {**meta, "seed": saved["seed"], "labels": labels}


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


@dataclasses.dataclass
class _Run:
    """One train_run's fixed parts (config, algorithm, programs, members) and the host-side state
    its blocks share: the checkpoints, the metrics log, the warnings given, the compile time."""

    config: TrainConfig
    out: Path
    compiled: Programs  # its algorithm is the run's (the kept one, for a config run before)
    n_dev: int
    seed: int
    hp: object  # HParams [M], or None: num_seeds seeds of the config
    labels: list[dict]
    on_nonfinite: str  # "stop" or "warn"
    primary: bool  # process 0: the one that writes the run directory
    state_sh: object = None  # the shardings of the runner state
    ckpt: Checkpoints | None = None
    log: runs.MetricsLog | None = None
    compile_s: float = 0.0
    t_start: float = 0.0  # perf_counter at update 0 (a resume's earlier wall time included)
    warned: set = dataclasses.field(default_factory=set)  # members named as deterministic
    diverged: set = dataclasses.field(default_factory=set)  # members named as non-finite

    @property
    def algo(self) -> Algorithm:
        return self.compiled.algo

    @property
    def num_members(self) -> int:
        return len(self.labels)


def _train_run(held: contextlib.ExitStack, config, out: Path, seed, resume, progress, stop_after, extra, hparams,
               devices, on_nonfinite) -> dict:
    """train_run, the lock taken into `held`: set up, then blocks of updates to num_updates."""
    run, keys = _set_up(held, config, out, seed, resume, extra, hparams, devices, on_nonfinite)
    config = run.config
    rs, best, done = restore_or_init(run, keys, resume)
    bar = Progress(config.num_updates, progress and run.primary)
    eval_keys = np.asarray(jax.random.split(jax.random.PRNGKey(run.seed + 1), run.num_members))
    try:
        with StopRequests() as stops:
            while done < config.num_updates:
                n = min(config.log_every, config.num_updates - done)
                if stop_after is not None:
                    n = min(n, stop_after - done)
                    if n <= 0:
                        return {}
                rs, m, steps_per_s, bad = run_block(run, rs, done, n)
                best = after_block(run, rs, best, m, done, n, eval_keys, steps_per_s, bad, bar)
                done += n
                _stop_if_asked(run, stops, done, bar)
            run.ckpt.close()
            wall = time.perf_counter() - run.t_start
            if jax.process_count() > 1:  # every process takes part in the gather; process 0 reports
                from jax.experimental import multihost_utils

                rs, best = multihost_utils.process_allgather(rs, tiled=True), sharding.to_host(best)
            if not run.primary:
                return {}
            summary = (report_over_sizes(config, run.algo, rs, best, out, run.seed, run.labels)
                       or report(config, run.algo, rs, best, out, run.seed, run.labels))
    finally:
        bar.close()
        run.ckpt.close()
    return _finish(run, summary, wall)


def _set_up(held: contextlib.ExitStack, config, out: Path, seed, resume, extra, hparams, devices,
            on_nonfinite) -> tuple[_Run, np.ndarray]:
    """Every check, then the run directory (claimed and locked into `held`, config.json written)
    and the programs -> (the run, the members' seed keys)."""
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
    algo = programs.build_algorithm(config, extra)
    n_dev = sharding.resolve_devices(devices, config.num_envs, algo.per_env)
    compiled = programs.PROGRAMS.get(config, algo, n_dev)
    if not resume and primary:  # every check passed: only now is there a directory
        held.enter_context(runs.claimed_out_dir(out))
    keys, hp, labels = members(config, seed, hparams)
    if not resume and primary:
        runs.write_json(out / "config.json", {"train": config.to_dict(), "seed": seed, **compiled.algo.extra,
                                              **({"hparams": hparams} if hparams else {})})
    _sync("config written")
    run = _Run(config=config, out=out, compiled=compiled, n_dev=n_dev, seed=seed, hp=hp,
               labels=labels, on_nonfinite=on_nonfinite, primary=primary)
    return run, np.asarray(keys)  # host values: every process passes the same ones into the global program


def restore_or_init(run: _Run, keys: np.ndarray, resume: bool) -> tuple:
    """The initial state on the mesh, or with `resume` the last checkpoint's (a run killed before its
    first checkpoint starts over); opens the run's checkpoints and metrics log (cut back to the
    checkpoint) and sets the clock -> (runner states, best policies, updates done)."""
    (rs, best), run.state_sh = initial_state(run.algo, keys, run.hp, run.compiled.mesh, run.compiled.made)
    run.ckpt = Checkpoints(run.out / "checkpoints")
    run.log = runs.MetricsLog(run.out / "metrics.jsonl") if run.primary else None
    done, wall_before = 0, 0.0
    if resume and run.ckpt.latest_step() is not None:
        (rs, best), meta = run.ckpt.restore((rs, best))
        run.ckpt.drop_beyond_kept()  # a kill between a commit and Orbax's cleanup leaves one step too many
        best = {**best, "eval": np.asarray(best["eval"]), "update": np.asarray(best["update"])}
        done, wall_before = int(meta["update"]), float(meta["wall_s"])
    if resume and run.log:
        run.log.truncate_after(done - 1)
    run.t_start = time.perf_counter() - wall_before
    return rs, best, done


def block_program(run: _Run, n: int, rs):
    """The compiled block of n updates (compiled ahead of time, kept in the run's programs, so
    compile time is apart): state -> (state, (metrics, finite flags)), both [M, n] per leaf."""
    key = (n, run.num_members, run.hp is None)
    if key not in run.compiled.blocks:
        t = time.perf_counter()

        def checked_update(r, _):
            r, m = run.algo.update(r)
            return r, (m, finite_flags(r, m))

        fn = jax.jit(over_members(run.config.member_batching,
                                  lambda r: jax.lax.scan(checked_update, r, None, length=n)),
                     in_shardings=(run.state_sh,), out_shardings=(run.state_sh, sharding.replicated(run.compiled.mesh)))
        run.compiled.blocks[key] = fn.lower(rs).compile()
        run.compile_s += time.perf_counter() - t
    return run.compiled.blocks[key]


def run_block(run: _Run, rs, done: int, n: int) -> tuple:
    """Updates done .. done + n - 1 -> (state, metrics [M, n] on the host, env-steps/s, the first
    non-finite update or None). A non-finite update with on_nonfinite "stop" logs the block up to it
    and raises NonFiniteError, the block unsaved (the last good checkpoint stays)."""
    fn = block_program(run, n, rs)
    t0 = time.perf_counter()
    rs_next, (m, flags) = fn(rs)
    m, flags = sharding.to_host((m, flags))
    dt = time.perf_counter() - t0
    bad = first_nonfinite(flags)
    if bad is not None and run.on_nonfinite == "stop":
        j, who, names = bad
        if run.log:
            for rec in metric_records(m, done, j + 1, run.config.batch_size, run.t_start, 0.0):
                run.log.write(rec)
        run.ckpt.close()
        raise NonFiniteError(
            f"update {done + j}: non-finite {', '.join(names)} (member(s) {who}); stopped, the last "
            f"good checkpoint (update {done}) is kept in {run.out / 'checkpoints'}")
    return rs_next, m, n * run.config.batch_size * run.num_members / dt, bad


def after_block(run: _Run, rs, best: dict, m: dict, done: int, n: int, eval_keys, steps_per_s: float, bad,
                bar: Progress) -> dict:
    """After the block of updates done .. done + n - 1: evaluate every member's argmax policy, keep
    the best so far, log the block's metrics, then checkpoint (metrics first: see the module
    docstring), show progress and warn -> the best policies."""
    config = run.config
    params_now = run.algo.policy_params(rs)
    evals = sharding.to_host(run.compiled.quick_eval(params_now, eval_keys))
    better = evals > best["eval"]
    best = {"params": keep_best(params_now, best["params"], better),
            "eval": np.where(better, evals, best["eval"]).astype(np.float32),
            "update": np.where(better, done + n, best["update"]).astype(np.int32)}
    if run.log:
        recs = metric_records(m, done, n, config.batch_size, run.t_start, steps_per_s)
        recs[-1]["eval_detection_prob_predicted"] = evals.tolist()
        for rec in recs:
            run.log.write(rec)
    run.ckpt.save(done + n, (rs, best), {"update": done + n, "wall_s": time.perf_counter() - run.t_start})
    bar.show(done + n, progress_text(m, evals, steps_per_s))
    if run.primary:
        warn_if_deterministic(m, done + n, config.num_updates, run.warned)
        if bad is not None:
            warn_nonfinite(bad, done, run.diverged)
    return best


def _stop_if_asked(run: _Run, stops: StopRequests, done: int, bar: Progress) -> None:
    """At a block boundary, its checkpoint saved: a pending SIGINT / SIGTERM ends the run here."""
    signum = stops.pending()
    if signum:
        run.ckpt.close()
        bar.close()
        if run.primary:
            print(f"{signal.Signals(signum).name}: stopped at update {done} of {run.config.num_updates}, "
                  f"saved in {run.out / 'checkpoints'}; continue with: oc-mappo train --resume {run.out} "
                  "(inside a sweep: rerun the sweep with --resume)",
                  file=sys.stderr, flush=True)
        raise Interrupted(128 + signum)


def _finish(run: _Run, summary: dict, wall: float) -> dict:
    """summary.json: the report, the run's costs and the planners' P on the same scenarios."""
    config = run.config
    env_steps = config.num_updates * config.batch_size * run.num_members
    summary.update(wall_s=wall, compile_s=run.compile_s, env_steps=env_steps, env_steps_per_s=env_steps / wall,
                   updates=config.num_updates, num_seeds=config.num_seeds, num_members=run.num_members,
                   devices=run.n_dev)
    if "yardsticks" not in summary:  # (a report over sizes has its headline cell's)
        summary["yardsticks"] = yardsticks(default_scenarios(config.env, config.target_spread, config.scenario_space))
    runs.write_json(run.out / "summary.json", summary)
    return summary


def _sync(name: str) -> None:
    """With several processes: wait here until every process has come (process 0 wrote first)."""
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        multihost_utils.sync_global_devices(name)


