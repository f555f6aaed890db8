"""What a run reports: the progress line, metrics.jsonl's records, the final evaluation of every
member's last and best policy (summary.json, plans.jsonl, plan.json, tracks.png), and the planners'
P on the same scenarios beside it (yardsticks)."""

from __future__ import annotations

import collections
import functools
import hashlib
import json
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from ..agents.config import TrainConfig
from ..env import detection_probability, predicted_detection_of_plan
from ..evaluate import evaluate_to_dir, mean_stderr, public
from ..files import read_json, write_json
from ..planners.beam import beam_search, beam_search_batch
from ..planners.classic import get_policy, run_policy
from ..scenarios import default_scenarios, report_cells, stack
from .programs import Algorithm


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


def metric_records(m: dict, done: int, n: int, batch_size: int, t_start: float, steps_per_s: float) -> list[dict]:
    """metrics.jsonl lines for the first n updates of a block (m: metric -> [M, >= n])."""
    recs = []
    for j in range(n):
        rec = {"update": done + j, "env_steps": (done + j + 1) * batch_size,
               "wall_s": time.perf_counter() - t_start, "env_steps_per_s": steps_per_s}
        rec.update({k: np.asarray(v)[:, j].tolist() for k, v in m.items()})
        recs.append(rec)
    return recs


def progress_text(m: dict, evals: np.ndarray, steps_per_s: float) -> str:
    """The progress line: what the learner is doing, beside what it scores."""
    last = lambda k: float(np.mean(m[k][:, -1]))  # noqa: E731  (mean over members, last update)
    text = f"P(train) {last('detection_prob_predicted'):.3f}  P(eval, argmax) {float(evals.mean()):.3f}"
    if "epsilon" in m:
        text += f"  eps {last('epsilon'):.3f}"
    if "entropy" in m:
        text += (f"  ent {last('entropy'):.3f}  kl {last('approx_kl'):.1e}  clip {last('clip_frac'):.2f}"
                 f"  ev {last('explained_variance'):.2f}  V {last('value_mean'):.1f}/{last('return_to_go_mean'):.1f}")
    return text + f"  {steps_per_s:,.0f} env-steps/s"


def take_member(tree, i: int):
    return jax.tree.map(lambda x: x[i], tree)


def lookahead_args(state, i: int) -> tuple:
    """Member i's (actor params, critic params, gamma) of a MAPPO runner state: the args of
    planners/lookahead.lookahead_policy."""
    return take_member(state.params.actor, i), take_member(state.params.critic, i), state.hparams.gamma[i]


def report(config: TrainConfig, algo: Algorithm, state, best: dict, out: Path, seed: int,
           labels: list[dict], *, scenarios=None, num_episodes: int | None = None, num_walks: int | None = None,
           key=None, headline: tuple[int, str] = (0, "last"), sampled: bool | None = None) -> dict:
    """Evaluate every member's last and best policy (argmax, and sampled where the algorithm has
    one) on `scenarios` (default: scenarios.default_scenarios of the run's env, spread and space, its
    evaluation set; the training loop kept its best policy by selection_scenarios, the space's
    validation set where it has one) with num_episodes / num_walks (default: the config's
    eval_envs / eval_walks) and the key PRNGKey(seed + 2) unless given. The headline policy
    (member, "last" | "best") writes plans.jsonl, plan.json and tracks.png and is the top level.
    -> summary figures: the headline at top level, every member under per_seed (its best policy
    under "best"), and the spread over members under over_seeds. sampled=False: the argmax policy
    alone, where the algorithm has a sampled one too (default: both)."""
    scenarios = (default_scenarios(config.env, config.target_spread, config.scenario_space) if scenarios is None
                 else scenarios)
    make = algo.make_policy
    common = dict(stochastic=algo.sampled_eval and sampled is not False, num_episodes=num_episodes or config.eval_envs,
                  num_walks=num_walks or config.eval_walks,
                  key=jax.random.PRNGKey(seed + 2) if key is None else key)
    head_i, head_which = headline
    title = f"{config.algo.upper()} ({config.preset}, argmax"
    per_seed = []
    for i, label in enumerate(labels):
        last = evaluate_to_dir(out, scenarios, make, take_member(algo.policy_params(state), i), title=title + ")",
                               write_files=(i, "last") == (head_i, head_which), **common)
        best_fig = evaluate_to_dir(out, scenarios, make, take_member(best["params"], i),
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


def report_over_sizes(config: TrainConfig, algo: Algorithm, state, best: dict, out: Path, seed: int,
                      labels: list[dict], *, base=None, cells=None, **kw) -> dict | None:
    """The final report of a run over sizes (scenarios.report_cells: its trained cells, then, for the
    fleet networks, the sizes never trained), cell by cell, each cell's scenarios flown at its own
    size: `report` of each cell (files in cells/NAME/; the argmax policies alone), beside the
    planners' P on the same scenarios (`yardsticks`, the beam up to BEAM_MAX_UAVS). The headline
    cell, the run's padded shapes' own (side, fleet) where it trained it (else its first trained
    cell), is the top level (its sampled policy too) and writes its files there, as `report` of a
    run of one size does. kw: report's; `base`: the env the cells are set on (default: the run's);
    `cells`: report_cells' answer, where the caller has it.
    -> the summary with "cells", a row per cell (`cell_row`), or None where the run is not over
    sizes."""
    base = config.env if base is None else base
    if cells is None:
        cells = report_cells(base, config.scenario_space, config.train_cells, config.network)
    if not cells:
        return None
    trained = [(r["side"], r["num_uavs"]) for r, _ in cells if r["trained"]]
    head = (config.env.height, config.env.num_uavs)
    head = head if head in trained else trained[0]
    summary, rows = None, []
    for rec, scen in cells:
        is_head = (rec["side"], rec["num_uavs"]) == head
        where = out if is_head else out / "cells" / rec["cell"]
        where.mkdir(parents=True, exist_ok=True)
        fig = report(config, algo, state, best, where, seed, labels, scenarios=scen,
                     sampled=None if is_head else False, **kw)
        ys = yardsticks(scen, beam=rec["num_uavs"] <= BEAM_MAX_UAVS)
        rows.append(cell_row(rec, fig, ys))
        if is_head:
            summary = {**fig, "yardsticks": ys, "headline_cell": rec["cell"]}
    summary["cells"] = rows
    return summary


# the figures of a cell's row (the headline policy's): P, its Monte Carlo twin, breaches per episode
CELL_ROW = ("detection_prob_predicted", "detection_prob_monte_carlo", "stderr", "separation_violations",
            "shielded_steps", "num_scenarios")


def cell_row(rec: dict, fig: dict, ys: dict) -> dict:
    """One row of the per-cell table: the cell, the headline policy's figures, every member's
    predicted P (its headline checkpoint), greedy's and the beam's P (None where not afforded)."""
    which = fig["checkpoint"]
    per = [r if which == "last" else r["best"] for r in fig["per_seed"]]
    return {**rec, **{k: fig[k] for k in CELL_ROW if k in fig},
            "per_seed_predicted": [r["detection_prob_predicted"] for r in per],
            "greedy": ys["greedy"]["detection_prob_predicted"],
            "beam": ys["beam"]["detection_prob_predicted"] if "beam" in ys else None}


GREEDY_LOOKAHEAD = 3  # greedy's default horizon, as `eval --policy greedy` flies it
BEAM_WIDTH = 64  # the beam of `eval --policy beam`'s default width
# the fleets the beam is afforded for in a report over sizes: its children per step grow as 3^U
# (width 64 x 27 joint actions at 3 UAVs, x 243 at 5)
BEAM_MAX_UAVS = 3
_YARDSTICKS: collections.OrderedDict = collections.OrderedDict()  # scenario list -> figures, latest 8


@functools.lru_cache(maxsize=1)
def _planner_code() -> str:
    """A digest of the code the yardsticks come from: a stored figure is read only by the same code."""
    root = Path(__file__).resolve().parent.parent
    digest = hashlib.sha256()
    for path in sorted([*(root / "env").glob("*.py"), *(root / "planners").glob("*.py"), Path(__file__)]):
        digest.update(path.read_bytes())
    return digest.hexdigest()


def _compilation_cache_dir() -> str | None:
    return jax.config.jax_compilation_cache_dir


def _stored(key: str) -> Path | None:
    """Where the figures for `key` are kept across processes: beside JAX's compilation cache, so
    OC_MAPPO_COMPILE_CACHE=off (or no cache) keeps nothing on disk."""
    cache = _compilation_cache_dir()
    if not cache:
        return None
    name = hashlib.sha256((_planner_code() + key).encode()).hexdigest()
    return Path(cache).with_name(Path(cache).name + "-yardsticks") / f"{name}.json"


def _compute_yardsticks(scenarios, beam: bool = True) -> dict:
    greedy = get_policy("greedy", scenarios[0], k=GREEDY_LOOKAHEAD)

    def both(scen):
        greedy_p = jax.vmap(lambda s: detection_probability(run_policy(greedy, s, jax.random.PRNGKey(0))[1]))(scen)
        if not beam:
            return greedy_p, jnp.zeros(())
        if len(scenarios) <= 8:  # one vmap: beam_search_batch's lax.map would trace the search twice
            plans, _ = jax.vmap(lambda p: beam_search(p, BEAM_WIDTH))(scen)
        else:
            plans, _ = beam_search_batch(scen, width=BEAM_WIDTH)
        return greedy_p, jax.vmap(predicted_detection_of_plan)(scen, plans)

    greedy_p, beam_p = (float(np.mean(x)) for x in jax.jit(both)(stack(scenarios)))
    out = {"greedy": {"detection_prob_predicted": greedy_p, "lookahead": GREEDY_LOOKAHEAD},
           "num_scenarios": len(scenarios)}
    if beam:
        out["beam"] = {"detection_prob_predicted": beam_p, "width": BEAM_WIDTH}
    return out


def yardsticks(scenarios, beam: bool = True) -> dict:
    """Greedy's and the width-64 beam's predicted P, the mean over `scenarios` (the list the run's
    policy was reported on), as `eval --policy greedy` / `--policy beam` score them: each plan as
    flown, re-scored by rollout. Both are deterministic, so the figures are kept for the next run on
    the same scenarios: in this process (a sweep's batches pay once) and beside the compilation
    cache, keyed by the scenarios and the planners' code (a machine's runs of one preset pay once).
    beam=False: greedy's alone (no "beam"), where the beam is not afforded."""
    key = json.dumps([s.to_dict() for s in scenarios], sort_keys=True) + ("" if beam else " greedy")
    if key not in _YARDSTICKS:
        path = _stored(key)
        try:
            figures = read_json(path) if path is not None and path.exists() else None
        except (OSError, ValueError):  # a damaged file is computed again and replaced
            figures = None
        if not (isinstance(figures, dict) and {"greedy", *(("beam",) if beam else ())} <= figures.keys()):
            figures = _compute_yardsticks(scenarios) if beam else _compute_yardsticks(scenarios, beam=False)
            if path is not None:
                try:
                    path.parent.mkdir(parents=True, exist_ok=True)
                    write_json(path, figures)
                except OSError:  # a read-only or full cache costs the next run the computation, nothing else
                    pass
        _YARDSTICKS[key] = figures
        while len(_YARDSTICKS) > 8:
            _YARDSTICKS.popitem(last=False)
    return _YARDSTICKS[key]
