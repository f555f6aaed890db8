"""Where a training run's metrics go besides metrics.jsonl: TensorBoard event files and Weights &
Biases. Neither is needed by default (extras `tracking` and `wandb`).

    with track(out_dir, TrackingOptions(tensorboard=True)):   # what `oc-mappo train --tensorboard` does
        train_run(config, out_dir)

While the block runs, every record the run's `runs.MetricsLog` writes also goes to the sinks:

- TensorBoard (`--tensorboard`): `out_dir/tensorboard/seed_<i>/`, one event file per seed, scalars
  under CleanRL's names (charts/episodic_return, charts/SPS, losses/value_loss, ...; see TAGS) at
  global step = env-steps. Written with TensorBoard's own writer (the `tensorboard` package, no
  TensorFlow). A resumed run writes a restart marker, so TensorBoard drops what the resume redoes.
- Weights & Biases (`--track`): one W&B run per training run (resumed with it: its id is kept in
  `out_dir/wandb_run_id`), config.json as its config, the seed mean of each scalar under the same
  names.
"""

from __future__ import annotations

import contextlib
import dataclasses
import time
from pathlib import Path

import numpy as np

from . import runs

# metrics.jsonl key -> CleanRL-style tag; any other numeric key goes to "metrics/<key>".
TAGS = {
    "episode_return": "charts/episodic_return",
    "detection_prob_predicted": "charts/detection_prob",
    "eval_detection_prob_predicted": "eval/detection_prob_argmax",
    "separation_violations": "charts/separation_violations",
    "env_steps_per_s": "charts/SPS",
    "epsilon": "charts/epsilon",
    "actor_loss": "losses/policy_loss",
    "critic_loss": "losses/value_loss",
    "entropy": "losses/entropy",
    "approx_kl": "losses/approx_kl",
    "clip_frac": "losses/clipfrac",
}
NOT_SCALARS = ("update", "env_steps", "wall_s")


@dataclasses.dataclass(frozen=True)
class TrackingOptions:
    tensorboard: bool = False
    wandb: bool = False
    wandb_project: str = "oc_mappo_jax"
    wandb_entity: str | None = None
    wandb_mode: str | None = None  # "online" | "offline" | "disabled"; None: W&B's own default

    @property
    def any(self) -> bool:
        return self.tensorboard or self.wandb


def scalars(record: dict) -> dict[str, np.ndarray]:
    """tag -> per-seed values [S] of one metrics record (scalars become one seed)."""
    out = {}
    for key, value in record.items():
        if key in NOT_SCALARS or isinstance(value, (str, bool, dict)) or value is None:
            continue
        v = np.atleast_1d(np.asarray(value, np.float64))
        if v.ndim == 1 and np.issubdtype(v.dtype, np.number):
            out[TAGS.get(key, f"metrics/{key}")] = v
    return out


class TensorBoardSink:
    """One event file per seed under `logdir/seed_<i>`, written with TensorBoard's own writer."""

    def __init__(self, logdir: str | Path):
        try:
            from tensorboard.compat.proto.event_pb2 import Event, SessionLog
            from tensorboard.compat.proto.summary_pb2 import Summary
            from tensorboard.summary.writer.event_file_writer import EventFileWriter
        except ImportError:
            raise ValueError("--tensorboard: needs the tensorboard package: pip install 'oc_mappo_jax[tracking]'") \
                from None
        self._Event, self._SessionLog, self._Summary, self._Writer = Event, SessionLog, Summary, EventFileWriter
        self.logdir = Path(logdir)
        self.writers: list = []
        self._restart_at: int | None = None

    def _ensure(self, seeds: int) -> None:
        while len(self.writers) < seeds:
            w = self._Writer(str(self.logdir / f"seed_{len(self.writers)}"))
            if self._restart_at is not None:
                self._mark_restart(w, self._restart_at)
            self.writers.append(w)

    def _mark_restart(self, writer, step: int) -> None:
        writer.add_event(self._Event(wall_time=time.time(), step=step,
                                     session_log=self._SessionLog(status=self._SessionLog.START)))

    def write(self, record: dict) -> None:
        vals = scalars(record)
        if not vals:
            return
        step = int(record.get("env_steps", record.get("update", 0)))
        self._ensure(max(len(v) for v in vals.values()))
        now = time.time()
        for i, w in enumerate(self.writers):
            summary = self._Summary(value=[  # a figure shared by the seeds (e.g. SPS) goes to each
                self._Summary.Value(tag=tag, simple_value=float(v[i] if len(v) > 1 else v[0]))
                for tag, v in vals.items() if len(v) == 1 or i < len(v)])
            w.add_event(self._Event(wall_time=now, step=step, summary=summary))
        for w in self.writers:
            w.flush()

    def restart(self, step: int) -> None:
        """The run goes on from `step` (a resume): TensorBoard drops the events at and after it."""
        self._restart_at = step
        for w in self.writers:
            self._mark_restart(w, step)

    def close(self) -> None:
        for w in self.writers:
            w.close()
        self.writers = []


class WandbSink:
    """One W&B run per run directory; the seed mean of each scalar, at step = env-steps."""

    def __init__(self, out: Path, options: TrackingOptions):
        try:
            import wandb
        except ImportError:
            raise ValueError("--track: needs Weights & Biases: pip install 'oc_mappo_jax[wandb]'") from None
        self.wandb, self.out, self.options, self.run = wandb, Path(out), options, None

    def _start(self) -> None:
        id_file = self.out / "wandb_run_id"
        run_id = id_file.read_text().strip() if id_file.is_file() else self.wandb.util.generate_id()
        config = runs.read_json(self.out / "config.json") if (self.out / "config.json").is_file() else {}
        self.run = self.wandb.init(project=self.options.wandb_project, entity=self.options.wandb_entity,
                                   name=self.out.name, dir=str(self.out), config=config, id=run_id,
                                   resume="allow", mode=self.options.wandb_mode)
        id_file.write_text(run_id + "\n")

    def write(self, record: dict) -> None:
        if self.run is None:
            self._start()
        vals = {tag: float(np.mean(v)) for tag, v in scalars(record).items()}
        if vals:
            self.run.log(vals, step=int(record.get("env_steps", record.get("update", 0))))

    def restart(self, step: int) -> None:
        pass  # W&B keeps the steps it has; the resumed run logs from the checkpoint's step on

    def close(self) -> None:
        if self.run is not None:
            self.run.finish()
            self.run = None


@contextlib.contextmanager
def track(out: str | Path, options: TrackingOptions | None):
    """Within the block, the MetricsLog of run directory `out` also writes to the chosen sinks."""
    if options is None or not options.any:
        yield []
        return
    out = Path(out)
    sinks = []
    if options.tensorboard:
        sinks.append(TensorBoardSink(out / "tensorboard"))
    if options.wandb:
        sinks.append(WandbSink(out, options))
    key = out.resolve()
    runs.SINKS[key] = sinks
    try:
        yield sinks
    finally:
        runs.SINKS.pop(key, None)
        for s in sinks:
            s.close()


def add_cli_args(p) -> None:
    """The tracking flags of `oc-mappo train`."""
    g = p.add_argument_group("tracking (besides metrics.jsonl; neither is needed)")
    g.add_argument("--tensorboard", action="store_true",
                   help="also write TensorBoard scalars to OUT/tensorboard/seed_<i> (extra: tracking)")
    g.add_argument("--track", action="store_true", help="also log to Weights & Biases (extra: wandb)")
    g.add_argument("--wandb-project", default="oc_mappo_jax", help="W&B project")
    g.add_argument("--wandb-entity", default=None, help="W&B entity (team or user)")
    g.add_argument("--wandb-mode", choices=("online", "offline", "disabled"), default=None,
                   help="W&B mode (W&B's default: online, or WANDB_MODE)")


def options_from_args(args) -> TrackingOptions:
    return TrackingOptions(tensorboard=bool(getattr(args, "tensorboard", False)),
                           wandb=bool(getattr(args, "track", False)),
                           wandb_project=getattr(args, "wandb_project", "oc_mappo_jax"),
                           wandb_entity=getattr(args, "wandb_entity", None),
                           wandb_mode=getattr(args, "wandb_mode", None))


def read_tensorboard(logdir: str | Path) -> dict[str, list[tuple[int, float]]]:
    """tag -> [(step, value)] of one event directory, read with TensorBoard's own EventAccumulator."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(logdir), size_guidance={"scalars": 0})
    acc.Reload()
    return {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


__all__ = ["TAGS", "TrackingOptions", "TensorBoardSink", "WandbSink", "track", "scalars", "read_tensorboard",
           "add_cli_args", "options_from_args"]
