"""The sweep's rounds: ask Optuna for up to K trials, group them by their static settings (one
compile each), train each group as one run of K settings x S seeds (`training.loop.train_run` with
`hparams`, into DIR/rounds/<n>/), tell every trial its objective, and rewrite the outputs. When
nothing is left to ask, wait for the trials other workers are running, and retry those of a worker
that died (sweep/workers.py). sweep/study.py opens the study the rounds run on.

The objective is the mean over a trial's seeds of the last argmax policy's predicted P on the run's
evaluation scenarios. A diverged or invalid trial is FAIL and the sweep goes on. A killed sweep
resumed finishes its own RUNNING trials first (from the batch's checkpoint), never redoes a
finished one, and keeps the trial numbers; many processes may share one study through its storage.
The members of a run are mapped one after another by default, so a trial rerun alone
(`oc-mappo train --config DIR/best.json`) gives its recorded figure bit for bit. docs/sweeps.md
has the files, the storages and the measurements."""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import shutil
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..agents.config import HPARAM_FIELDS, TrainConfig
from ..training import runs
from .report import best_trial, finished_trials, json_safe, write_outputs
from .space import DEFAULT_STUDY, Space, optuna_module
from .storage import DEFAULT_GRACE_S
from .study import open_study
from .workers import Heartbeat, Reaper, counted, in_budget, owner


def train_run(*args, **kwargs):
    """training.loop.train_run, imported on first use (so that `oc-mappo --help` stays light)."""
    from ..training.loop import train_run as run

    return run(*args, **kwargs)


def _finite(values) -> bool:
    a = np.asarray([v for v in values if isinstance(v, (int, float)) and not isinstance(v, bool)], np.float64)
    return bool(np.all(np.isfinite(a)))


def _mean(values) -> float:
    return float(np.mean(np.asarray(values, np.float64)))


@dataclasses.dataclass
class _Sweep:
    out: Path
    config: TrainConfig  # the command's config with the space's fixed values
    seed: int
    space: Space
    study: Any
    sweep_id: str
    trials: int
    batch: int
    progress: bool
    stop_after: int | None
    heartbeat: Heartbeat
    reap: Reaper
    started: float = dataclasses.field(default_factory=time.perf_counter)
    trained_here: int = 0
    batches_here: int = 0


def run_sweep(base: TrainConfig, out: str | os.PathLike, *, trials: int, batch: int, seed: int = 0,
              space: dict | None = None, storage: str | None = None, study_name: str = DEFAULT_STUDY,
              sampler: str = "tpe", resume: bool = False, progress: bool = True,
              stop_after: int | None = None, enqueue_base: bool = False,
              grace_period: int = DEFAULT_GRACE_S) -> dict:
    """Run (or with resume=True continue, or with a shared `storage` join) a sweep into `out`.

    base: the training config every trial starts from (its num_updates and num_seeds are each
    trial's budget); space: a space dict (see parse_space; default DEFAULT_SPACE); trials: the
    study's total; batch: trials asked per round and trained together. stop_after: leave, as a
    crash would, after that many batches trained by this call, in the middle (update 1) of the
    next one (for tests). enqueue_base: the study's first trial is `base`'s own value of every
    searched parameter (the defaults, when base is a preset's), so its best is judged against them.
    grace_period: seconds without a heartbeat after which another worker's trials are taken for
    dead and retried. -> {"best": best trial's entry or None, "done": finished trials, "stopped": bool}.
    One writer: the sweep holds DIR's lock (runlock) while it writes DIR, and each batch its run
    directory's (training.loop.train_run); another writer's is runlock.Busy."""
    out = Path(out)
    with contextlib.ExitStack() as held:
        opened = open_study(held, base, out, trials=trials, batch=batch, seed=seed, space=space, storage=storage,
                            study_name=study_name, sampler=sampler, resume=resume, enqueue_base=enqueue_base,
                            grace_period=grace_period)
        study = opened.study
        heartbeat = held.enter_context(Heartbeat(study, opened.store, opened.sweep_id, grace_period))
        reap = Reaper(study, opened.store, opened.sweep_id, grace_period, opened.own_file)
        sw = _Sweep(out, opened.config, seed, opened.space, study, opened.sweep_id, trials, batch, progress,
                    stop_after, heartbeat, reap)
        stopped = _rounds(sw)
        if not stopped:
            write_outputs(study, out, plots=True)
        done = finished_trials(study)
        return {"best": best_trial(done), "done": len(done), "stopped": stopped}


def _rounds(sw: _Sweep) -> bool:
    """This worker's own unfinished trials first, then rounds of ask, train, tell; then wait for
    the other workers' trials, retrying the dead ones'. -> stopped (stop_after)."""
    stopped, loose = _finish_pending(sw)
    waiting_shown = False
    while not stopped:
        reaped = sw.reap()
        if reaped:
            _show(sw, f"trials {reaped}: no heartbeat from their worker for {sw.reap.grace} s; queued again")
        asked = _ask(sw, loose)
        loose = []
        if asked:
            for group in _groups(asked):
                stopped = _train_batch(sw, list(enumerate(group)), resumed=False)
                if stopped:
                    break
            if not stopped:
                write_outputs(sw.study, sw.out, plots=False)
            waiting_shown = False
            continue
        others = _running_elsewhere(sw)
        if not others:
            break
        if not waiting_shown:
            _show(sw, f"waiting for trials {others}, run by other workers")
            waiting_shown = True
        time.sleep(sw.heartbeat.interval)
    return stopped


def _running_elsewhere(sw: _Sweep) -> list[int]:
    """Numbers of the study's counted trials, within --trials, that another worker runs or will run."""
    optuna = optuna_module()
    trials = sw.study.get_trials(deepcopy=False)
    live = (optuna.trial.TrialState.RUNNING, optuna.trial.TrialState.WAITING)
    return [t.number for t in counted(trials)[:sw.trials] if t.state in live and owner(t) != sw.sweep_id]


def _static_key(params: dict) -> tuple:
    return tuple(sorted((k, v) for k, v in params.items() if k not in HPARAM_FIELDS))


def _groups(trials: list) -> list[list]:
    """Trials grouped by their static settings (one compile each), in trial-number order."""
    groups: dict[tuple, list] = {}
    for t in sorted(trials, key=lambda t: t.number):
        groups.setdefault(_static_key(t.params), []).append(t)
    return list(groups.values())


def _ask(sw: _Sweep, loose: list) -> list:
    """Up to K trials, within the study's total: this worker's `loose` ones, then WAITING copies of
    dead trials and new ones; each made this worker's (labelled, beating) before it is sampled."""
    optuna = optuna_module()
    asked = []
    for trial in loose:
        _suggest_all(sw, trial)  # a kill inside the sampling leaves some of its parameters unset
        asked.append(trial)
    while len(asked) < sw.batch:
        trials = sw.study.get_trials(deepcopy=False)
        queued = any(t.state == optuna.trial.TrialState.WAITING for t in trials)
        if not queued and len(counted(trials)) >= sw.trials:
            break
        trial = sw.study.ask()
        sw.heartbeat.own(trial)
        if not in_budget(trial.number, sw.study.get_trials(deepcopy=False), sw.trials):
            trial.set_user_attr("over_budget", True)  # another process took the last slot
            _tell(sw, trial, state=optuna.trial.TrialState.PRUNED)
            break
        _suggest_all(sw, trial)
        asked.append(trial)
    return asked


def _suggest_all(sw: _Sweep, trial) -> None:
    """Sample every searched parameter (a WAITING copy keeps the values of the trial it copies)."""
    dist = optuna_module().distributions
    for name, d in sw.space.searched.items():
        if isinstance(d, dist.CategoricalDistribution):
            trial.suggest_categorical(name, d.choices)
        elif isinstance(d, dist.FloatDistribution):
            trial.suggest_float(name, d.low, d.high, log=d.log, step=d.step)
        else:
            trial.suggest_int(name, d.low, d.high, log=d.log, step=d.step)


def _tell(sw: _Sweep, trial, value: float | None = None, state=None) -> None:
    """Tell a trial of this worker, unless a reaper took it for dead meanwhile (this worker held up
    for over the grace period): its copy is another trial, and this result is dropped."""
    optuna = optuna_module()
    running = {t.number for t in sw.study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,))}
    if trial.number not in running:
        _show(sw, f"trial {trial.number}: taken for dead by another worker and queued again; result dropped")
    else:
        sw.study.tell(trial.number, value, state=state, skip_if_finished=True)
    sw.heartbeat.release(trial._trial_id)


def _finish_pending(sw: _Sweep) -> tuple[bool, list]:
    """Claim this worker's trials left RUNNING by its killed predecessor (heartbeats again), continue
    their batches, and return the others (asked, but killed before their batch was written down)
    for the first round. -> (stopped, those trials)."""
    optuna = optuna_module()
    running = (optuna.trial.TrialState.RUNNING,)
    mine = [t for t in sw.study.get_trials(deepcopy=False, states=running) if owner(t) == sw.sweep_id]
    for t in mine:
        sw.heartbeat.claim(t._trial_id)
    if mine:
        sw.heartbeat.beat()
    still = {t.number for t in sw.study.get_trials(deepcopy=False, states=running)}  # not reaped meanwhile
    for t in mine:
        if t.number not in still:
            sw.heartbeat.release(t._trial_id)
    batches: dict[str, list] = {}
    loose = []
    for t in (optuna.trial.Trial(sw.study, t._trial_id) for t in mine if t.number in still):
        name = t.user_attrs.get("batch")
        plan = sw.out / "rounds" / f"{name}.json"
        if name is not None and plan.is_file() and t.number in runs.read_json(plan)["trials"]:
            batches.setdefault(name, []).append(t)
        else:
            loose.append(t)
    for name in sorted(batches, key=int):  # members by their place in the batch (some may be told already)
        order = runs.read_json(sw.out / "rounds" / f"{name}.json")["trials"]
        members = sorted(((order.index(t.number), t) for t in batches[name]), key=lambda m: m[0])
        if _train_batch(sw, members, resumed=True, name=name):
            return True, []
    return False, loose


def _has_checkpoint(run_dir: Path) -> bool:
    from ..training.checkpoint import Checkpoints

    if not (run_dir / "checkpoints").is_dir():
        return False
    ckpt = Checkpoints(run_dir / "checkpoints")
    try:
        return ckpt.latest_step() is not None
    finally:
        ckpt.close()


def _train_batch(sw: _Sweep, members: list, resumed: bool, name: str | None = None) -> bool:
    """Train one batch of trials (same static settings; members = [(index in the batch, trial)])
    as one run, or continue it (resumed), and tell each trial.
    -> True if stopped early (stop_after), False when every trial of the batch was told."""
    optuna = optuna_module()
    group = [t for _, t in members]
    numbers = [t.number for t in group]
    name = name or str(numbers[0])
    run_dir = sw.out / "rounds" / name
    static = {k: v for k, v in group[0].params.items() if k not in HPARAM_FIELDS}
    if resumed:  # every member's settings, also of those told already
        hparams = runs.read_json(sw.out / "rounds" / f"{name}.json")["hparams"]
    else:
        hparams = [{k: float(v) for k, v in t.params.items() if k in HPARAM_FIELDS} for t in group]
        for k, t in members:
            t.set_user_attr("batch", name)
            t.set_user_attr("batch_index", k)
    try:
        config = dataclasses.replace(sw.config, **static)
    except ValueError as e:  # e.g. num_minibatches that does not divide this num_envs x rollout_steps
        for t in group:
            t.set_user_attr("metrics", {"error": str(e), "batch": name})
            _tell(sw, t, state=optuna.trial.TrialState.FAIL)
        _show(sw, f"trials {numbers}: invalid static settings {static}: {e}")
        return False
    (sw.out / "rounds").mkdir(exist_ok=True)
    if not resumed:  # which trials this batch trains: members k * seeds .. (k + 1) * seeds - 1
        runs.write_json(sw.out / "rounds" / f"{name}.json", {"trials": numbers, "static": static,
                                                              "hparams": hparams, "sweep_id": sw.sweep_id})
    stop = None
    if sw.stop_after is not None and sw.batches_here >= sw.stop_after:
        stop = 1
    _show(sw, f"batch {name}: trials {numbers[0]}..{numbers[-1]} ({len(group)} settings x {config.num_seeds} "
              f"seed(s), {config.num_updates} updates{', static ' + str(static) if static else ''})"
              f"{' resumed' if resumed else ''} -> {run_dir}")
    t0 = time.perf_counter()
    if runs.is_complete(run_dir):
        summary = runs.read_json(run_dir / "summary.json")
    elif resumed and _has_checkpoint(run_dir):
        summary = train_run(None, run_dir, resume=True, progress=sw.progress, stop_after=stop)
    else:
        if run_dir.exists():  # killed before its first checkpoint: nothing to continue from
            shutil.rmtree(run_dir)
        summary = train_run(config, run_dir, seed=sw.seed, hparams=hparams, progress=sw.progress,
                            stop_after=stop)
    if not summary:
        return True
    elapsed = time.perf_counter() - t0
    records = runs.MetricsLog(run_dir / "metrics.jsonl").read()
    seeds_n = config.num_seeds
    for k, t in members:
        hp = hparams[k]
        entry = _trial_result(summary, records, k, seeds_n, sw.seed)
        trial_config = {"train": dataclasses.replace(config, **hp).to_dict(), "seed": sw.seed}
        rel = os.path.relpath(run_dir, sw.out)
        entry["metrics"].update(batch=name, batch_trials=len(summary["per_seed"]) // seeds_n, member_first=k * seeds_n,
                                run_dir=rel, batch_elapsed_s=elapsed, compile_s=summary.get("compile_s"))
        for key, value in (("seeds", entry["seeds"]), ("metrics", entry["metrics"]), ("curve", entry["curve"]),
                           ("wall_s", summary.get("wall_s")), ("config", trial_config)):
            t.set_user_attr(key, json_safe(value))
        if entry["ok"]:
            _tell(sw, t, entry["value"])
        else:
            _tell(sw, t, state=optuna.trial.TrialState.FAIL)
    sw.trained_here += len(group)
    sw.batches_here += 1
    _show_progress(sw)
    return False


def _trial_result(summary: dict, records: list[dict], k: int, seeds_n: int, seed: int) -> dict:
    """Trial k of a batch: its objective, per-seed figures, metrics, learning curve and health."""
    lo, hi = k * seeds_n, (k + 1) * seeds_n
    per = summary["per_seed"][lo:hi]
    if [p.get("setting", 0) for p in per] != [k] * seeds_n:
        raise AssertionError(f"summary per_seed order: members {lo}..{hi - 1} are not setting {k}")
    figures = []
    for p in per:
        figures += [p["detection_prob_predicted"], p["detection_prob_monte_carlo"],
                    p["best"]["detection_prob_predicted"], p["best"]["detection_prob_monte_carlo"]]
    ok = _finite(figures)
    bad_metric = None
    for r in records:
        for key, v in r.items():
            if isinstance(v, list) and not _finite(v[lo:hi]):
                bad_metric = bad_metric or f"{key} at update {r.get('update')}"
    ok = ok and bad_metric is None
    seeds = [{"seed": seed, "seed_index": p.get("seed_index", s),
              "detection_prob_predicted": p["detection_prob_predicted"],
              "detection_prob_monte_carlo": p["detection_prob_monte_carlo"], "stderr": p.get("stderr"),
              "best_detection_prob_predicted": p["best"]["detection_prob_predicted"],
              "best_detection_prob_monte_carlo": p["best"]["detection_prob_monte_carlo"],
              "best_update": p["best"].get("update")} for s, p in enumerate(per)]
    value = _mean([s["detection_prob_predicted"] for s in seeds])
    metrics = {
        "detection_prob_predicted": value,
        "detection_prob_monte_carlo": _mean([s["detection_prob_monte_carlo"] for s in seeds]),
        "best_detection_prob_predicted": _mean([s["best_detection_prob_predicted"] for s in seeds]),
        "best_detection_prob_monte_carlo": _mean([s["best_detection_prob_monte_carlo"] for s in seeds]),
        "separation_violations": _mean([p.get("separation_violations", float("nan")) for p in per]),
        "diverged": not ok,
    }
    if bad_metric:
        metrics["first_non_finite"] = bad_metric
    last = records[-1] if records else {}
    for key in ("entropy", "approx_kl", "explained_variance", "episode_return"):
        if isinstance(last.get(key), list):
            metrics[f"final_{key}"] = _mean(last[key][lo:hi])
    curve = {"update": [], "train": [], "eval_update": [], "eval": []}
    for r in records:
        if isinstance(r.get("detection_prob_predicted"), list):
            curve["update"].append(r["update"] + 1)
            curve["train"].append(_mean(r["detection_prob_predicted"][lo:hi]))
        if isinstance(r.get("eval_detection_prob_predicted"), list):
            curve["eval_update"].append(r["update"] + 1)
            curve["eval"].append(_mean(r["eval_detection_prob_predicted"][lo:hi]))
    return {"ok": ok and math.isfinite(value), "value": value, "seeds": seeds, "metrics": metrics, "curve": curve}


# ------------------------------------------------------------------------------------- progress


def _show(sw: _Sweep, text: str) -> None:
    if sw.progress:
        print(f"sweep: {text}", file=sys.stderr, flush=True)


def _fmt_s(s: float) -> str:
    s = int(round(s))
    return f"{s // 3600}h{s % 3600 // 60:02d}m" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"


def _show_progress(sw: _Sweep) -> None:
    done = finished_trials(sw.study)
    failed = sum(1 for t in done if t["state"] == "FAIL")
    best = best_trial(done)
    elapsed = time.perf_counter() - sw.started
    left = max(0, sw.trials - len(done))
    eta = _fmt_s(left * elapsed / sw.trained_here) if sw.trained_here else "?"
    best_s = f"best {best['value']:.4f} (trial {best['number']})" if best else "best -"
    _show(sw, f"{len(done)}/{sw.trials} trials done ({failed} failed), {best_s}, {_fmt_s(elapsed)} here, "
              f"ETA {eta} (this process alone)")
