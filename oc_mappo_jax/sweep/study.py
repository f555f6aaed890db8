"""A sweep's study, opened: its options checked, DIR made (or, on --resume, DIR's sweep.json
compared), the storage opened and the study created, joined or loaded, and its settings compared
with those of the sweep that made it. sweep/loop.py runs the rounds on what `open_study` returns."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import secrets
import uuid
from pathlib import Path
from typing import Any

from ..agents.config import TrainConfig
from ..training import runlock, runs
from .space import DEFAULT_SPACE, SAMPLERS, Space, optuna_module, parse_space
from .storage import hide_password, open_storage


@dataclasses.dataclass(frozen=True)
class OpenedStudy:
    study: Any
    store: Any  # the storage object opened (an RDBStorage or a JournalStorage)
    sweep_id: str  # this sweep directory's id: the label of the trials it asks
    space: Space
    config: TrainConfig  # the command's config with the space's fixed values
    own_file: bool  # the study lives in DIR/study.db, which no other sweep opens


def sweep_spec(base: TrainConfig, seed: int, space_raw: dict, study_name: str, sampler: str,
               enqueue_base: bool = False) -> dict:
    """What makes two sweeps the same study (compared on --resume and when joining a study)."""
    spec = {"base": {"train": base.to_dict(), "seed": seed}, "space": space_raw, "study_name": study_name,
            "sampler": sampler}
    return {**spec, "enqueue_base": True} if enqueue_base else spec


def base_point(config: TrainConfig, sp: Space) -> dict:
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


def open_study(held: contextlib.ExitStack, base: TrainConfig, out: Path, *, trials: int, batch: int, seed: int,
               space: dict | None, storage: str | None, study_name: str, sampler: str, resume: bool,
               enqueue_base: bool, grace_period: int) -> OpenedStudy:
    """Check the options, take DIR's lock into `held` and open the study (see the module's doc).
    Every refusal is a one-line ValueError, raised before anything is written where it can be."""
    optuna = optuna_module()
    for name, v in (("--trials", trials), ("--batch", batch), ("--grace-period", grace_period)):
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
    first = base_point(config, sp) if enqueue_base else None  # out of range: fails before any write
    spec = sweep_spec(base, seed, space_raw, study_name, sampler, enqueue_base)
    meta_path = out / "sweep.json"
    if resume:
        if not meta_path.is_file():
            raise ValueError(f"--resume {out}: no sweep.json there; not a sweep directory")
        held.enter_context(runlock.hold(out))
        saved = runs.read_json(meta_path)
        diff = spec_diff(saved["spec"], spec)
        if diff:
            raise ValueError(f"--resume {out}: the given options differ from its sweep.json in {', '.join(diff)}")
        if storage is None and saved.get("storage") is not None:
            raise ValueError(f"--resume {out}: the sweep used --storage {saved['storage']}; give it again")
        sweep_id = saved["sweep_id"]
        store = open_storage(storage, out, grace_period)
    else:
        if meta_path.exists():
            raise ValueError(f"--out {out}: holds a sweep already; add --resume to continue it")
        store = open_storage(storage, out, grace_period) if storage is not None else None  # fail before making DIR
        runs.prepare_out_dir(out)
        held.enter_context(runlock.hold(out))
        if any(p.name != runlock.LOCK_FILE for p in out.iterdir()):  # a writer came and went meanwhile
            raise ValueError(f"--out {out}: directory exists and is not empty; choose a new one")
        store = store or open_storage(None, out, grace_period)
        sweep_id = uuid.uuid4().hex
        runs.write_json(meta_path, {"sweep_id": sweep_id, "spec": spec,
                                    "storage": None if storage is None else hide_password(storage)})
    # the creator samples reproducibly from --seed; a process joining or resuming the study draws its
    # own seed, so that two processes do not propose the same points. Not the grid: a trial records
    # its point as an index into the grid as the seed shuffled it, so every worker needs the same
    # shuffle (a retried trial's index, read with another, is another point)
    fresh = make_sampler(optuna, sampler, sp, seed if sampler == "grid" else secrets.randbits(31), batch, trials)
    if resume:
        try:
            study = optuna.load_study(storage=store, study_name=study_name, sampler=fresh)
        except KeyError:
            raise ValueError(f"--resume {out}: no study {study_name!r} in that storage; give the sweep's "
                             "--storage and --study-name") from None
    else:
        try:
            study = optuna.create_study(storage=store, study_name=study_name, direction="maximize",
                                        sampler=make_sampler(optuna, sampler, sp, seed, batch, trials))
        except optuna.exceptions.DuplicatedStudyError:
            study = optuna.load_study(storage=store, study_name=study_name, sampler=fresh)
        if first is not None and not study.get_trials(deepcopy=False):
            study.enqueue_trial(first, skip_if_exists=True)
    if study.direction != optuna.study.StudyDirection.MAXIMIZE:
        raise ValueError(f"--study-name {study_name}: that study exists in the storage and is not a sweep's")
    stored_spec = study.user_attrs.get("sweep")
    if stored_spec is None:
        study.set_user_attr("sweep", spec)
    elif spec_diff(stored_spec, spec):
        raise ValueError(f"--study-name {study_name}: the study in that storage was made with other sweep "
                         f"settings ({', '.join(spec_diff(stored_spec, spec))} differ)")
    return OpenedStudy(study, store, sweep_id, sp, config, storage is None)


def spec_diff(a: dict, b: dict) -> list[str]:
    """Names of what differs between two sweep specs (train fields one by one)."""
    a, b = json.loads(json.dumps(a)), json.loads(json.dumps(b))  # the same JSON types on both sides
    out = []
    ta, tb = a.get("base", {}).get("train", {}), b.get("base", {}).get("train", {})
    out += [k for k in sorted(set(ta) | set(tb)) if ta.get(k) != tb.get(k)]
    if a.get("base", {}).get("seed") != b.get("base", {}).get("seed"):
        out.append("seed")
    out += [k for k in ("space", "study_name", "sampler") if a.get(k) != b.get(k)]
    return out


def make_sampler(optuna, name: str, sp: Space, seed: int, batch: int, trials: int):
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
