"""The sweep's rounds: ask Optuna for up to K trials, group them by their static settings (one
compile each), train each group as one run of K settings x S seeds (`training.loop.train_run` with
`hparams`, into DIR/rounds/<n>/), tell every trial its objective, and rewrite the outputs.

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
import json
import math
import os
import secrets
import shutil
import sys
import time
import uuid
from pathlib import Path
from typing import Any

import numpy as np

from ..agents.config import HPARAM_FIELDS, TrainConfig
from ..training import runlock, runs
from .report import best_trial, finished_trials, json_safe, write_outputs
from .space import DEFAULT_SPACE, DEFAULT_STUDY, SAMPLERS, Space, optuna_module, parse_space
from .storage import hide_password, open_storage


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
    base: TrainConfig  # the command's config, before the space's fixed values
    config: TrainConfig  # base with the fixed values
    seed: int
    space: Space
    study: Any
    sweep_id: str
    trials: int
    batch: int
    progress: bool
    stop_after: int | None
    started: float = dataclasses.field(default_factory=time.perf_counter)
    trained_here: int = 0
    batches_here: int = 0


def sweep_spec(base: TrainConfig, seed: int, space_raw: dict, study_name: str, sampler: str,
               enqueue_base: bool = False) -> dict:
    """What makes two sweeps the same study (compared on --resume and when joining a study)."""
    spec = {"base": {"train": base.to_dict(), "seed": seed}, "space": space_raw, "study_name": study_name,
            "sampler": sampler}
    return {**spec, "enqueue_base": True} if enqueue_base else spec


def _base_point(config: TrainConfig, sp: Space) -> dict:
    """config's value of every searched parameter, each checked to lie in its range."""
    point = {}
    for name, d in sp.searched.items():
        v = getattr(config, name)
        v = list(v) if isinstance(v, tuple) else v
        inside = v in d.choices if hasattr(d, "choices") else d.low <= v <= d.high
        if not inside:
            raise ValueError(f"--enqueue-base: the base {name} = {v!r} lies outside the searched range")
        point[name] = v
    return point


def run_sweep(base: TrainConfig, out: str | os.PathLike, *, trials: int, batch: int, seed: int = 0,
              space: dict | None = None, storage: str | None = None, study_name: str = DEFAULT_STUDY,
              sampler: str = "tpe", resume: bool = False, progress: bool = True,
              stop_after: int | None = None, enqueue_base: bool = False) -> dict:
    """Run (or with resume=True continue, or with a shared `storage` join) a sweep into `out`.

    base: the training config every trial starts from (its num_updates and num_seeds are each
    trial's budget); space: a space dict (see parse_space; default DEFAULT_SPACE); trials: the
    study's total; batch: trials asked per round and trained together. stop_after: leave, as a
    crash would, after that many batches trained by this call, in the middle (update 1) of the
    next one (for tests). enqueue_base: the study's first trial is `base`'s own value of every
    searched parameter (the defaults, when base is a preset's), so its best is judged against them.
    -> {"best": best trial's entry or None, "done": finished trials, "stopped": bool}.
    One writer: the sweep holds DIR's lock (runlock) while it writes DIR, and each batch its run
    directory's (training.loop.train_run); another writer's is runlock.Busy."""
    with contextlib.ExitStack() as held:
        return _run_sweep(held, base, Path(out), trials=trials, batch=batch, seed=seed, space=space,
                          storage=storage, study_name=study_name, sampler=sampler, resume=resume,
                          progress=progress, stop_after=stop_after, enqueue_base=enqueue_base)


def _run_sweep(held: contextlib.ExitStack, base: TrainConfig, out: Path, *, trials, batch, seed, space, storage,
               study_name, sampler, resume, progress, stop_after, enqueue_base) -> dict:
    """run_sweep, the lock taken into `held`."""
    optuna = optuna_module()
    for name, v in (("--trials", trials), ("--batch", batch)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ValueError(f"{name}: must be a positive int, got {v!r}")
    if sampler not in SAMPLERS:
        raise ValueError(f"--sampler: unknown {sampler!r}; choose one of {SAMPLERS}")
    if base.algo != "mappo":
        raise ValueError("--algo: sweeps train MAPPO (D3QN has no batched settings)")
    space_raw = DEFAULT_SPACE if space is None else space
    sp = parse_space(space_raw, base)
    if sampler == "grid":
        bad = [n for n, d in sp.searched.items() if not isinstance(d, optuna.distributions.CategoricalDistribution)]
        if bad:
            raise ValueError(f"--sampler grid: every searched parameter must be categorical; {bad} are ranges")
    config = dataclasses.replace(base, **sp.fixed) if sp.fixed else base
    base_point = _base_point(config, sp) if enqueue_base else None  # out of range: fails before any write
    spec = sweep_spec(base, seed, space_raw, study_name, sampler, enqueue_base)
    meta_path = out / "sweep.json"
    if resume:
        if not meta_path.is_file():
            raise ValueError(f"--resume {out}: no sweep.json there; not a sweep directory")
        held.enter_context(runlock.hold(out))
        saved = runs.read_json(meta_path)
        diff = _spec_diff(saved["spec"], spec)
        if diff:
            raise ValueError(f"--resume {out}: the given options differ from its sweep.json in {', '.join(diff)}")
        if storage is None and saved.get("storage") is not None:
            raise ValueError(f"--resume {out}: the sweep used --storage {saved['storage']}; give it again")
        sweep_id = saved["sweep_id"]
        store = open_storage(storage, out)
    else:
        if meta_path.exists():
            raise ValueError(f"--out {out}: holds a sweep already; add --resume to continue it")
        store = open_storage(storage, out) if storage is not None else None  # fail before making DIR
        runs.prepare_out_dir(out)
        held.enter_context(runlock.hold(out))
        if any(p.name != runlock.LOCK_FILE for p in out.iterdir()):  # a writer came and went meanwhile
            raise ValueError(f"--out {out}: directory exists and is not empty; choose a new one")
        store = store or open_storage(None, out)
        sweep_id = uuid.uuid4().hex
        runs.write_json(meta_path, {"sweep_id": sweep_id, "spec": spec,
                                    "storage": None if storage is None else hide_password(storage)})
    # the creator samples reproducibly from --seed; a process joining or resuming the study draws its
    # own seed, so that two processes do not propose the same points
    fresh = _make_sampler(optuna, sampler, sp, secrets.randbits(31), batch, trials)
    if resume:
        try:
            study = optuna.load_study(storage=store, study_name=study_name, sampler=fresh)
        except KeyError:
            raise ValueError(f"--resume {out}: no study {study_name!r} in that storage; give the sweep's "
                             "--storage and --study-name") from None
    else:
        try:
            study = optuna.create_study(storage=store, study_name=study_name, direction="maximize",
                                        sampler=_make_sampler(optuna, sampler, sp, seed, batch, trials))
        except optuna.exceptions.DuplicatedStudyError:
            study = optuna.load_study(storage=store, study_name=study_name, sampler=fresh)
        if base_point is not None and not study.get_trials(deepcopy=False):
            study.enqueue_trial(base_point, skip_if_exists=True)
    if study.direction != optuna.study.StudyDirection.MAXIMIZE:
        raise ValueError(f"--study-name {study_name}: that study exists in the storage and is not a sweep's")
    stored_spec = study.user_attrs.get("sweep")
    if stored_spec is None:
        study.set_user_attr("sweep", spec)
    elif _spec_diff(stored_spec, spec):
        raise ValueError(f"--study-name {study_name}: the study in that storage was made with other sweep "
                         f"settings ({', '.join(_spec_diff(stored_spec, spec))} differ)")
    sw = _Sweep(out, base, config, seed, sp, study, sweep_id, trials, batch, progress, stop_after)
    stopped = _finish_pending(sw)
    while not stopped:
        asked = _ask(sw, optuna)
        if not asked:
            break
        for group in _groups(asked):
            stopped = _train_batch(sw, list(enumerate(group)), resumed=False)
            if stopped:
                break
        if not stopped:
            write_outputs(study, out, plots=False)
    if not stopped:
        write_outputs(study, out, plots=True)
    done = finished_trials(study)
    best = best_trial(done)
    return {"best": best, "done": len(done), "stopped": stopped}


def _spec_diff(a: dict, b: dict) -> list[str]:
    """Names of what differs between two sweep specs (train fields one by one)."""
    a, b = json.loads(json.dumps(a)), json.loads(json.dumps(b))  # the same JSON types on both sides
    out = []
    ta, tb = a.get("base", {}).get("train", {}), b.get("base", {}).get("train", {})
    out += [k for k in sorted(set(ta) | set(tb)) if ta.get(k) != tb.get(k)]
    if a.get("base", {}).get("seed") != b.get("base", {}).get("seed"):
        out.append("seed")
    out += [k for k in ("space", "study_name", "sampler") if a.get(k) != b.get(k)]
    return out


def _make_sampler(optuna, name: str, sp: Space, seed: int, batch: int, trials: int):
    if name == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    if name == "grid":
        class Grid(optuna.samplers.GridSampler):
            def after_trial(self, study, trial, state, values):  # no study.stop(): the sweep counts its trials
                pass

        return Grid({n: list(d.choices) for n, d in sp.searched.items()}, seed=seed)
    # TPE: random for the first trials, then model-based; constant_liar keeps the K trials of one
    # batch (asked before any of them is told) apart
    startup = min(10, max(batch, trials // 2))
    return optuna.samplers.TPESampler(seed=seed, n_startup_trials=startup, constant_liar=True)


def _ask(sw: _Sweep, optuna) -> list:
    """Up to K new trials, within the study's total; each labelled with this sweep's id at once."""
    asked = []
    while len(asked) < sw.batch:
        if len(sw.study.get_trials(deepcopy=False)) - _over_budget(sw.study) >= sw.trials:
            break
        trial = sw.study.ask(dict(sw.space.searched))
        if trial.number >= sw.trials + _over_budget(sw.study):  # another process took the last slot
            trial.set_user_attr("over_budget", True)
            sw.study.tell(trial, state=optuna.trial.TrialState.PRUNED)
            break
        trial.set_user_attr("sweep_id", sw.sweep_id)
        asked.append(trial)
    return asked


def _over_budget(study) -> int:
    return sum(1 for t in study.get_trials(deepcopy=False) if t.user_attrs.get("over_budget"))


def _static_key(params: dict) -> tuple:
    return tuple(sorted((k, v) for k, v in params.items() if k not in HPARAM_FIELDS))


def _groups(trials: list) -> list[list]:
    """Trials grouped by their static settings (one compile each), in trial-number order."""
    groups: dict[tuple, list] = {}
    for t in sorted(trials, key=lambda t: t.number):
        groups.setdefault(_static_key(t.params), []).append(t)
    return list(groups.values())


def _finish_pending(sw: _Sweep) -> bool:
    """Train and tell this sweep's trials left RUNNING by a killed process. -> stopped."""
    optuna = optuna_module()
    mine = [optuna.trial.Trial(sw.study, t._trial_id)
            for t in sw.study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,))
            if t.user_attrs.get("sweep_id") == sw.sweep_id]
    batches: dict[str, list] = {}
    loose = []
    for t in mine:
        name = t.user_attrs.get("batch")
        (batches.setdefault(name, []) if name is not None else loose).append(t)
    for name in sorted(batches, key=int):  # members by their place in the batch (some may be told already)
        if _train_batch(sw, sorted(((t.user_attrs["batch_index"], t) for t in batches[name]), key=lambda m: m[0]),
                        resumed=True, name=name):
            return True
    for group in _groups(loose):  # asked but killed before their batch was set up
        if _train_batch(sw, list(enumerate(group)), resumed=False):
            return True
    return False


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
    hparams = [{k: float(v) for k, v in t.params.items() if k in HPARAM_FIELDS} for t in group]
    if not resumed:
        for k, t in members:
            t.set_user_attr("batch", name)
            t.set_user_attr("batch_index", k)
    try:
        config = dataclasses.replace(sw.config, **static)
    except ValueError as e:  # e.g. num_minibatches that does not divide this num_envs x rollout_steps
        for t in group:
            t.set_user_attr("metrics", {"error": str(e), "batch": name})
            sw.study.tell(t.number, state=optuna.trial.TrialState.FAIL)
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
        if [k for k, _ in members] != list(range(len(members))):
            raise RuntimeError(f"batch {run_dir}: some of its trials are told but its run is lost")
        if run_dir.exists():  # killed before its first checkpoint: nothing to continue from
            shutil.rmtree(run_dir)
        summary = train_run(config, run_dir, seed=sw.seed, hparams=hparams, progress=sw.progress,
                            stop_after=stop)
    if not summary:
        return True
    elapsed = time.perf_counter() - t0
    records = runs.MetricsLog(run_dir / "metrics.jsonl").read()
    seeds_n = config.num_seeds
    for (k, t), hp in zip(members, hparams):
        entry = _trial_result(summary, records, k, seeds_n, sw.seed)
        trial_config = {"train": dataclasses.replace(config, **hp).to_dict(), "seed": sw.seed}
        rel = os.path.relpath(run_dir, sw.out)
        entry["metrics"].update(batch=name, batch_trials=len(summary["per_seed"]) // seeds_n, member_first=k * seeds_n,
                                run_dir=rel, batch_elapsed_s=elapsed, compile_s=summary.get("compile_s"))
        for key, value in (("seeds", entry["seeds"]), ("metrics", entry["metrics"]), ("curve", entry["curve"]),
                           ("wall_s", summary.get("wall_s")), ("config", trial_config)):
            t.set_user_attr(key, json_safe(value))
        if entry["ok"]:
            sw.study.tell(t.number, entry["value"])
        else:
            sw.study.tell(t.number, state=optuna.trial.TrialState.FAIL)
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
