"""Many workers on one study, any of which may die: who owns a RUNNING trial, the heartbeats that
say its owner is alive, and the reaper that fails and queues again the trials of a dead one.

A worker (one sweep directory, one `sweep_id`) labels each trial it asks with its id and the trial's
own number; a WAITING copy of a dead trial (Optuna's retry callback copies the user attributes)
keeps the old label under a new number, so it is nobody's until a worker asks it and labels it.

Heartbeats: on a database storage, Optuna's (one row per trial, stamped with the database server's
clock, so that the clocks of the machines do not matter); on a journal file, one study attribute per
worker whose value changes at every beat, judged by the reaper's own clock from the moment it saw
the value change last. A trial is dead when its owner's heartbeat has not moved for the grace
period; an unlabelled trial (its worker died inside `ask`, before labelling it) when it started
longer than the grace period ago, or at once in the sweep's own study file, which no other worker
opens. Dead trials are FAIL and come back as WAITING copies (storage.retry_callback); the copies
take their places in the study's count (report.superseded)."""

from __future__ import annotations

import sys
import threading
import time
from datetime import datetime

from .report import superseded
from .space import optuna_module
from .storage import heartbeat_interval, one_line, retry_callback

BEAT_ATTR = "heartbeat:"  # + sweep_id: a journal worker's heartbeat, a study user attribute


def has_db_heartbeats(store) -> bool:
    return isinstance(store, optuna_module().storages.RDBStorage)


def owner(trial) -> str | None:
    """The sweep_id of the worker that asked this trial, or None (unlabelled, or a copy of a dead one)."""
    a = trial.user_attrs
    return a.get("sweep_id") if a.get("sweep_trial") == trial.number else None


def counted(trials) -> list:
    """The trials that count toward --trials, by number: all but the over-budget ones and those that
    died and were queued again (their copies count instead)."""
    gone = superseded(trials)
    return sorted((t for t in trials if not t.user_attrs.get("over_budget") and t.number not in gone),
                  key=lambda t: t.number)


def in_budget(number: int, trials, total: int) -> bool:
    """Whether trial `number` is among the first `total` counted trials."""
    return sum(1 for t in counted(trials) if t.number < number) < total


class Heartbeat:
    """Beats for this worker's RUNNING trials, from a thread, every heartbeat_interval(grace) s."""

    def __init__(self, study, store, sweep_id: str, grace_period: int):
        self.study, self.store, self.sweep_id = study, store, sweep_id
        self.interval = heartbeat_interval(grace_period)
        self._ids: set[int] = set()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="sweep-heartbeat", daemon=True)

    def __enter__(self) -> Heartbeat:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()

    def own(self, trial) -> None:
        """Make a trial just asked this worker's: beat for it, then label it (in that order, so that a
        death between the two leaves a trial that one of the two rules of the reaper finds)."""
        with self._lock:
            self._ids.add(trial._trial_id)
        self.beat([trial._trial_id])
        a = trial.user_attrs
        if a.get("batch") is not None:  # a copy of a dead trial: its batch was the dead worker's
            trial.set_user_attr("batch", None)
        trial.set_user_attr("sweep_id", self.sweep_id)
        trial.set_user_attr("sweep_trial", trial.number)

    def claim(self, trial_id: int) -> None:
        """Beat again for a trial of this worker left RUNNING by its killed predecessor."""
        with self._lock:
            self._ids.add(trial_id)

    def release(self, trial_id: int) -> None:
        with self._lock:
            self._ids.discard(trial_id)

    def beat(self, ids: list[int] | None = None) -> None:
        """One heartbeat now: for each of `ids` (default: all of this worker's running trials)."""
        with self._lock:
            ids = sorted(self._ids) if ids is None else ids
        if has_db_heartbeats(self.store):
            for trial_id in ids:
                self.store.record_heartbeat(trial_id)
        else:
            self.study.set_user_attr(BEAT_ATTR + self.sweep_id, f"{time.time():.6f}:{len(ids)}")

    def _run(self) -> None:
        told = False
        while not self._stop.wait(self.interval):
            try:
                self.beat()
            except Exception as e:  # noqa: BLE001  (the database away for a moment: beat at the next turn)
                if not told:
                    print(f"sweep: a heartbeat failed ({one_line(e)}); trying again every {self.interval} s",
                          file=sys.stderr, flush=True)
                    told = True


class Reaper:
    """Finds the study's dead trials, fails them and queues their copies. -> the numbers reaped."""

    def __init__(self, study, store, sweep_id: str, grace_period: int, own_file: bool):
        self.study, self.store, self.sweep_id, self.grace = study, store, sweep_id, grace_period
        self.orphan_age = 0 if own_file else grace_period
        self._seen: dict[str, tuple[object, float]] = {}  # worker -> (its beat, when it last changed here)

    def __call__(self) -> list[int]:
        optuna = optuna_module()
        reaped = []
        if has_db_heartbeats(self.store):
            before = {t.number for t in self.study.get_trials(deepcopy=False,
                                                             states=(optuna.trial.TrialState.FAIL,))}
            optuna.storages.fail_stale_trials(self.study)
            reaped += [t.number for t in self.study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.FAIL,))
                       if t.number not in before]
        running = self.study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,))
        beats = None if has_db_heartbeats(self.store) else self._journal_beats()
        for t in running:
            who = owner(t)
            if who is None:
                dead = (datetime.now() - t.datetime_start).total_seconds() > self.orphan_age
            else:
                dead = beats is not None and who != self.sweep_id and who in beats[1]
            if dead and self._fail(t):
                reaped.append(t.number)
        return sorted(reaped)

    def _journal_beats(self) -> tuple[dict, set]:
        """-> (beats, the workers whose beat has not changed for the grace period, by this clock)."""
        now = time.monotonic()
        attrs = self.study.user_attrs
        workers = {owner(t) for t in self.study.get_trials(deepcopy=False) if owner(t) is not None}
        silent = set()
        for w in workers:
            beat = attrs.get(BEAT_ATTR + w)
            last = self._seen.get(w)
            if last is None or last[0] != beat:
                self._seen[w] = (beat, now)
            elif now - last[1] > self.grace:
                silent.add(w)
        return attrs, silent

    def _fail(self, frozen) -> bool:
        """FAIL one RUNNING trial and queue its copy; False when another reaper (or its owner's tell) was first."""
        optuna = optuna_module()
        try:
            if not self.store.set_trial_state_values(frozen._trial_id, optuna.trial.TrialState.FAIL):
                return False
        except optuna.exceptions.UpdateFinishedTrialError:
            return False
        retry_callback()(self.study, self.store.get_trial(frozen._trial_id))
        return True
