"""Planning at the limit: the beam search's P against its width, and a trained policy's P with a
lookahead over its critic against the lookahead's depth K and candidates M.

    python experiments/planning.py --run runs/paper3              # a trained paper run; ~15 min on 2 loaded cores
    python experiments/planning.py --quick                         # a smoke run (small widths, no run)

- Beam (planners/beam.py) on the paper and quick presets at widths 8 ... 512: P (re-scored by
  rollout), compile seconds, and the search's wall seconds per scenario once compiled (one
  scenario per call, the best of 2 timed calls). At the yardstick width (64) also the weighted rankings
  (surviving mass + pull * distance) the lexicographic one replaced, and greedy's P.
- Lookahead (planners/lookahead.py) over every member of the paper run, last checkpoint: P of the
  paper scenario for each (K, M) (K = "end": the rollout to the episode's end), the mean over
  members with each member's, and ms per decision step for a batch of 256 copies of it with member
  0 (one vmapped episode each, 60 steps, so the batch is 256 independent searches; one timed call
  after a warm-up, / 60).

Every entry records the load average when it was measured (others share the cores). Writes
results/planning.json.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import jax
import numpy as np

from oc_mappo_jax import files as runs
from oc_mappo_jax.bench.common import best_time, machine
from oc_mappo_jax.env import detection_probability, get_preset, rollout
from oc_mappo_jax.scenarios import stack
from oc_mappo_jax.planners import run_policy
from oc_mappo_jax.planners.beam import beam_search

import fig_common as fc

HERE = Path(__file__).resolve().parent
WIDTHS = (8, 16, 32, 64, 128, 256, 512)
LOOKAHEADS = ((0, 0), (1, 3), (2, 3), (3, 3), (5, 3), (8, 3), (3, 9), (1, 27), ("end", 0))  # "end": the rollout
_rescore = jax.jit(lambda p, a: detection_probability(rollout(p, a)))


def load() -> float:
    return round(os.getloadavg()[0], 2)


def beam_entry(params, width: int, pull=None) -> dict:
    fn = jax.jit(lambda p: beam_search(p, width, True, pull))
    t0 = time.perf_counter()
    compiled = fn.lower(params).compile()
    compile_s = time.perf_counter() - t0
    wall, (plan, p) = best_time(compiled, params, repeats=2)
    return {"width": width, "pull": pull, "p": float(p), "p_rescored": float(_rescore(params, plan)),
            "compile_s": compile_s, "s_per_scenario": wall, "load_average": load()}


def scored(traj):
    """(predicted P, separation breaches) of one played episode."""
    return detection_probability(traj), traj.violations.sum()


def lookahead_entries(run_dir: str, specs, batch: int) -> dict:
    from oc_mappo_jax.agents.mappo import make_policy_fns
    from oc_mappo_jax.training.loop import load_run
    from oc_mappo_jax.training.report import lookahead_args
    from oc_mappo_jax.planners.lookahead import lookahead_policy

    config, _, (state, _), meta = load_run(run_dir)
    _, _, logits_fn, value_fn = make_policy_fns(config)
    n_members = state.hparams.gamma.shape[0]
    members = [lookahead_args(state, i) for i in range(n_members)]
    params = config.env
    scen = stack([params] * batch)
    keys = jax.random.split(jax.random.PRNGKey(0), batch)
    rows = []
    for k, m in specs:
        def play(a, sc, ks, k=k, m=m):
            pol = lookahead_policy(logits_fn, value_fn, a, k=k, candidates=m)
            return jax.vmap(lambda one, key: scored(run_policy(pol, one, key)[1]))(sc, ks)

        fn = jax.jit(play)
        t0 = time.perf_counter()
        compiled = fn.lower(members[0], scen, keys).compile()
        compile_s = time.perf_counter() - t0
        wall, (p, breaches) = best_time(compiled, members[0], scen, keys, repeats=1)
        # the other members on the one scenario (a batch of 1: the timing is member 0's)
        one = jax.jit(lambda a, k=k, m=m: scored(
            run_policy(lookahead_policy(logits_fn, value_fn, a, k=k, candidates=m), params, keys[0])[1]))
        figs = [(float(p[0]), float(breaches[0]))] + [tuple(map(float, one(a))) for a in members[1:]]
        per_member = [f[0] for f in figs]
        rows.append({"k": k, "candidates": m or 3**params.num_uavs, "p": float(np.mean(per_member)),
                     "p_members": per_member, "p_min": min(per_member), "p_max": max(per_member),
                     "breaches_members": [f[1] for f in figs],
                     "compile_s": compile_s, "ms_per_step": 1000 * wall / params.max_steps, "batch": batch,
                     "load_average": load()})
        print(f"  lookahead K={k} M={rows[-1]['candidates']}: P {rows[-1]['p']:.4f} over {n_members} members "
              f"({rows[-1]['p_min']:.4f}-{rows[-1]['p_max']:.4f}), {rows[-1]['ms_per_step']:.1f} ms/step for "
              f"{batch} (load {rows[-1]['load_average']})", flush=True)
    return {"run": str(run_dir), "preset": config.preset, "update": int(np.max(meta["update"])),
            "members": n_members, "checkpoint": "last", "gamma": float(members[0][2]), "entries": rows}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run", default=None, help="a trained paper-preset MAPPO run directory (omit: no lookahead)")
    ap.add_argument("--quick", action="store_true", help="smoke run: widths 8 and 16 on quick only")
    ap.add_argument("--batch", type=int, default=256, help="scenarios per lookahead timing batch")
    ap.add_argument("--lookahead-only", action="store_true",
                    help="with --run: measure the lookahead alone and replace that part of --out, keeping its beam "
                         "entries (each part records its own command and machine)")
    ap.add_argument("--out", default=str(HERE / "results" / "planning.json"))
    args = ap.parse_args(argv)
    fc.check_paths(args, args.out)
    t_start = time.perf_counter()
    command = fc.command("planning.py", argv)
    if args.lookahead_only:
        if not args.run:
            ap.error("--lookahead-only: needs --run")
        res = runs.read_json(args.out)
        res["lookahead"] = {"command": command, "machine": machine(),
                            **lookahead_entries(args.run, LOOKAHEADS, args.batch)}
        res["lookahead"]["machine"]["load_average_end"] = list(os.getloadavg())
        res["lookahead"]["wall_s"] = time.perf_counter() - t_start
        fc.write_results(args.out, res)
        return 0
    presets = ("quick",) if args.quick else ("paper", "quick")
    widths = (8, 16) if args.quick else WIDTHS
    res = {"command": command, "machine": machine(), "beam": {}, "greedy": {}, "pull_at_64": {}}
    for name in presets:
        params = get_preset(name).env
        res["greedy"][name] = fc.score_planner("greedy", [params])["p"][0]
        res["beam"][name] = []
        for w in widths:
            res["beam"][name].append(beam_entry(params, w))
            e = res["beam"][name][-1]
            print(f"{name} beam W={w}: P {e['p']:.4f} (greedy {res['greedy'][name]:.4f}), {e['s_per_scenario']:.3f} s "
                  f"per scenario, compile {e['compile_s']:.0f} s (load {e['load_average']})", flush=True)
        if not args.quick:
            res["pull_at_64"][name] = [beam_entry(params, fc.BEAM_WIDTH, pull) for pull in (1e-4, 1e-3, 1e-2)]
            print(f"{name} W={fc.BEAM_WIDTH} weighted pulls: " + ", ".join(f"{e['pull']:g} -> {e['p']:.4f}"
                                                             for e in res["pull_at_64"][name]), flush=True)
    if args.run:
        res["lookahead"] = lookahead_entries(args.run, LOOKAHEADS, args.batch)
    res["wall_s"] = time.perf_counter() - t_start
    res["machine"]["load_average_end"] = list(os.getloadavg())
    fc.write_results(args.out, res)
    return 0


if __name__ == "__main__":
    sys.exit(main())
