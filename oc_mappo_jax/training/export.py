"""One member of a training run as a run directory of its own, and a trained policy as a function.

    export_member("runs/paper3", 1, "pretrained/paper")    # `oc-mappo export`
    policy = load_policy("pretrained/paper")                # policy(key, state, params) -> actions [U]

An exported directory is a complete one-member run: config.json (num_seeds 1, plus where it came
from), the member's columns of metrics.jsonl, one checkpoint of its last and best state, and the
report of `oc-mappo train` (summary.json, plans.jsonl, plan.json, tracks.png) made anew on the
run's evaluation set. So everything that reads a run reads it: `eval --run`, `render`,
`train --resume` (to train on from it) and `load_policy`. pretrained/ holds such directories.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import jax

from . import runs
from ..files import json_line
from .checkpoint import Checkpoints
from .loop import load_run
from .report import report, take_member


def _one(tree, i: int):
    return jax.tree.map(lambda x: x[i:i + 1], tree)


def export_member(run_dir, member: int, out) -> dict:
    """Write member `member` of the run in `run_dir` to the new directory `out`. -> its summary."""
    run_dir = Path(run_dir)
    if not runs.is_complete(run_dir):
        raise ValueError(f"--run {run_dir}: no summary.json; not a finished training run")
    config, algo, (state, best), meta = load_run(run_dir)
    labels = meta["labels"]
    if not 0 <= member < len(labels):
        raise ValueError(f"--member: the run has members 0..{len(labels) - 1}, got {member}")
    saved = runs.read_json(run_dir / "config.json")
    with runs.claimed_out_dir(out) as out:
        one = dataclasses.replace(config, num_seeds=1)
        label = labels[member]
        conf = {"train": one.to_dict(), "seed": saved["seed"],
                "exported_from": {"run": str(run_dir), "member": member, **label, "update": int(meta["update"])}}
        if saved.get("hparams"):
            conf["hparams"] = [saved["hparams"][label["setting"]]]
        runs.write_json(out / "config.json", conf)
        # the member's column of every per-member metric; the run-wide ones as they were
        width = len(labels)
        recs = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines() if line.strip()]
        runs.write_atomic(out / "metrics.jsonl", lambda f: f.writelines(
            json_line({k: v[member] if isinstance(v, list) and len(v) == width else v for k, v in r.items()})
            for r in recs))
        state1, best1 = _one(state, member), _one(best, member)
        ckpt = Checkpoints(out / "checkpoints", max_to_keep=1)
        try:
            ckpt.save(int(meta["update"]), (state1, best1), {"update": int(meta["update"]),
                                                               "wall_s": meta.get("wall_s", 0.0)})
        finally:
            ckpt.close()
        summary = report(one, algo, state1, best1, out, saved["seed"], [label])
        summary["exported_from"] = conf["exported_from"]
        runs.write_json(out / "summary.json", summary)
    return summary


def load_policy(path, *, member: int = 0, checkpoint: str = "last", lookahead=None, candidates: int = 0):
    """The argmax policy of a run directory's member (an exported one has member 0 only), as the
    planners' interface: a pure, jittable `policy(key, state, params) -> actions [U]`. With
    `lookahead` (an int K; "end" for the rollout to the episode's end, agent by agent above 3 UAVs;
    "end-joint", "end-by-agent"), that policy flown by planners/lookahead.py over `candidates` joint
    actions (0: all): a MAPPO run's last checkpoint,
    `eval --run --lookahead` in one's own code."""
    if checkpoint not in ("last", "best"):
        raise ValueError(f"checkpoint: 'last' or 'best', got {checkpoint!r}")
    config, algo, (state, best), meta = load_run(path)
    if not 0 <= member < len(meta["labels"]):
        raise ValueError(f"member: {path} has members 0..{len(meta['labels']) - 1}, got {member}")
    if lookahead is None:
        params = algo.policy_params(state) if checkpoint == "last" else best["params"]
        return algo.make_policy(take_member(params, member), True)
    if config.algo != "mappo" or checkpoint != "last":
        raise ValueError(f"lookahead: needs a MAPPO run's last checkpoint (the lookahead reads its critic); "
                         f"got {config.algo}, checkpoint {checkpoint!r}")
    from ..agents.mappo import make_policy_fns
    from ..planners.lookahead import check_lookahead, lookahead_policy, resolve_end
    from .report import lookahead_args

    k, m = check_lookahead(resolve_end(lookahead, candidates, config.env.num_uavs), candidates, config.env.num_uavs)
    _, _, logits_fn, value_fn = make_policy_fns(config)
    return lookahead_policy(logits_fn, value_fn, lookahead_args(state, member), k=k, candidates=m)
