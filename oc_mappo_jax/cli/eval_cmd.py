"""`oc-mappo eval`: evaluate a training run (--run DIR: every member's last and best checkpoint) or a
planner (--policy random|lawnmower|greedy, or beam: a beam search of --beam-width entries over joint
actions, one offline plan per scenario) on a list of scenarios.

The list: `--scenarios FILE` (a JSON list of EnvParams overrides, e.g.
[{"target_start": [14, 25]}, {"target_start": [20, 20], "time_since_lost": 3}]), else the
scenario space's committed set (256 scenarios on `generalist`), else every target start within
+-target_spread of the nominal one (169 on `various`), else the scenario alone. The
scenario flags (--target-start, --time-since-lost, --p-detect, ...) change the base that the list
starts from; with --run the base is the run's own scenario (--preset is not read), and height,
width and num_uavs cannot change (the fixed networks' input shapes; a --network fleet run flies any
size) and a size outside the accepted range (grid sides 16..48, 2..5 UAVs; docs/model.md) is refused
first. Writes config.json, plans.jsonl (one plan per scenario, in order, each re-scorable with
`rollout`), plan.json (its first line), tracks.png and summary.json.

A set over sizes (the `fleet` space's, `--preset fleet` or `--scenarios fleet`) is evaluated cell
by cell, one compile per (side, fleet) cell (--cells picks some): each cell's files in
cells/SIDExSIDE_uU/, and summary.json's "cells" holds a row per cell. `--run` of a run over sizes
(train_cells), no scenarios or sizes given, is train's own final report cell by cell: the same
table, greedy's and the beam's P beside each cell (training/report.report_over_sizes).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import time

import jax

from ..training import runs
from ..env import get_preset
from .common import HelpFormatter, add_common_args, cell_table, env_from_args, env_overrides


def register(sub) -> None:
    p = sub.add_parser("eval", help="evaluate a trained run or a classic planner", description=__doc__,
                       formatter_class=HelpFormatter)
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--run", metavar="TRAIN_DIR",
                     help="training run directory (every member's last and best checkpoint)")
    src.add_argument("--policy", choices=("random", "lawnmower", "greedy", "beam"),
                     help="planner: a classic closed-loop policy, or beam (the beam search's plan per scenario)")
    add_common_args(p)
    p.set_defaults(seed=None)  # --run: the run's own seed, so the training summary's figures come back
    next(a for a in p._actions if a.dest == "seed").help = (
        "PRNG seed of the evaluation (default: with --run, the run's seed + 2, the key of train's own "
        "summary, so its figures come back; else 0)")
    p.add_argument("--scenarios", metavar="FILE", default=None,
                   help="JSON list of EnvParams overrides, one scenario each, or a scenario space's name for its "
                        "evaluation set (e.g. fleet) (default: the space's set, the +-target-spread square of "
                        "starts, or the scenario alone)")
    p.add_argument("--cells", type=_cells, default=None, metavar="SIDE,U;...",
                   help="a set over sizes (fleet): evaluate only these (side, fleet) cells, in this order (default: "
                        "every cell; with --run, the cells its networks fly)")
    p.add_argument("--num-episodes", "--num-scenarios", dest="num_episodes", type=int, default=None,
                   help="episodes per evaluation, at least one per scenario: each scenario is played "
                        "ceil(N / scenarios) times, a deterministic policy once with that many times the walks "
                        "(default: the run's eval_envs, or 64)")
    p.add_argument("--num-walks", type=int, default=None,
                   help="Monte Carlo target walks per episode (default: the run's eval_walks, or 1000)")
    p.add_argument("--lookahead", type=_steps_or_end, default=None, metavar="K",
                   help="greedy planner: steps looked ahead (default: 3); --run: fly the member's last policy with "
                        "a lookahead of K steps over its critic at every decision (0 = its argmax; 'end': every "
                        "candidate rolled to the episode's end by the policy and scored by its P, no critic; "
                        "'end-by-agent': that rollout agent by agent, the UAVs choosing in turn among their 3 "
                        "actions, the later ones on the policy: 2 + 2U rollouts per decision instead of 3^U; 'end' "
                        "is every joint action up to 3 UAVs and agent by agent above, unless --candidates picks "
                        "some; 'end-joint': every joint action whatever the fleet)")
    p.add_argument("--candidates", type=int, default=0,
                   help="--run --lookahead: joint actions rolled per decision, the policy's likeliest (0 = all 3^U; "
                        "end-by-agent takes only 0: it picks its own)")
    p.add_argument("--propose", choices=("greedy", "lawnmower"), default=None,
                   help="--run --lookahead: a classic planner whose joint action joins the candidates at every "
                        "decision (the critic decides between them)")
    p.add_argument("--beam-width", type=int, default=64, help="beam planner: entries kept per step")
    p.add_argument("--member", type=int, default=0,
                   help="--run: the member (seed) whose plans are written and summarised at the top level; "
                        "every member is evaluated")
    p.add_argument("--checkpoint", choices=("last", "best"), default="last",
                   help="--run: which of the member's policies that is (both are evaluated)")
    p.set_defaults(func=run)


_ENDS = ("end", "end-by-agent", "end-joint")


def _steps_or_end(text: str):
    """--lookahead's value: 'end', 'end-by-agent', 'end-joint' or an int (its range is checked where it is used)."""
    if text in _ENDS:
        return text
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an int, 'end', 'end-by-agent' or 'end-joint', "
                                         f"got {text!r}") from None


def _cells(text: str) -> tuple[tuple[int, int], ...]:
    """--cells: 'SIDE,U;SIDE,U'."""
    try:
        out = tuple(tuple(int(x) for x in c.split(",")) for c in text.split(";"))
    except ValueError:
        out = ()
    if not out or any(len(c) != 2 for c in out):
        raise argparse.ArgumentTypeError(f"expected 'SIDE,U;SIDE,U', e.g. '24,2;40,4', got {text!r}")
    return out


def _check_args(args) -> None:
    for flag, v in (("--num-episodes", args.num_episodes), ("--num-walks", args.num_walks)):
        if v is not None and v < 1:
            raise ValueError(f"{flag}: must be >= 1, got {v}")
    if args.policy == "greedy" and args.lookahead in _ENDS:
        raise ValueError(f"--lookahead {args.lookahead}: only with --run (the greedy planner looks ahead an int K "
                         "steps)")
    if args.propose and (not args.run or args.lookahead is None):
        raise ValueError("--propose: only with --run and --lookahead K (it adds a candidate to the lookahead)")


def _scenarios(args, base, spread, space):
    from ..scenarios import apply_overrides, scenario_set

    cell = getattr(args, "cell", None)  # one cell of a set over sizes (_eval_cells): base is at its sizes
    if cell is not None:
        name, path, entries = cell
        scen = [apply_overrides(base, e, f"--scenarios {path}, cell {name}, entry {i}") for i, e in enumerate(entries)]
        return scen, {"source": f"cell {name} of {path}", "num_scenarios": len(scen)}
    return scenario_set(base, spread, args.scenarios, spread_given=args.target_spread is not None, space=space)


def _episode_steps(fig: dict, max_steps: int) -> int:
    steps = fig["num_scenarios"] * fig["episodes_per_scenario"] * max_steps
    return steps + (_episode_steps(fig["stochastic"], max_steps) if "stochastic" in fig else 0)


def _run_config(run):
    """The run's TrainConfig from its config.json alone, or None where it is no run (load_run says why)."""
    from pathlib import Path

    from ..agents.config import TrainConfig

    try:
        return TrainConfig.from_dict(runs.read_json(Path(run) / "config.json")["train"])
    except (OSError, KeyError, TypeError, ValueError):
        return None


def _load_run(args):
    from ..scenarios import check_network_fields, check_size_range
    from ..training.loop import load_run

    trained = _run_config(args.run)
    if trained is not None:  # before the checkpoint is restored: a size out of range costs nothing
        check_size_range(trained.env, env_overrides(args))
    config, algo, (state, best), meta = load_run(args.run)
    params = dataclasses.replace(config.env, **env_overrides(args))
    check_network_fields(config.env, params, config.network)
    spread = config.target_spread if args.target_spread is None else args.target_spread
    if spread < 0:
        raise ValueError(f"--target-spread: must be >= 0, got {spread}")
    scenarios, source = _scenarios(args, params, spread, config.scenario_space)
    labels = meta["labels"]
    if not 0 <= args.member < len(labels):
        raise ValueError(f"--member: the run has members 0..{len(labels) - 1}, got {args.member}")
    episodes = args.num_episodes or config.eval_envs
    walks = args.num_walks or config.eval_walks
    seed = meta["seed"] + 2 if args.seed is None else args.seed  # train's report uses seed + 2
    what = {"run": str(args.run), "update": meta["update"], "algo": config.algo, "member": args.member,
            "checkpoint": args.checkpoint}
    return config, algo, state, best, meta, params, spread, scenarios, source, episodes, walks, seed, what


def _eval_run(args, held):
    from ..training.report import report

    if args.lookahead is not None:
        return _eval_lookahead(args, held)
    over_sizes = _eval_over_sizes(args, held)
    if over_sizes is not None:
        return over_sizes
    config, algo, state, best, meta, params, spread, scenarios, source, episodes, walks, seed, what = _load_run(args)
    labels = meta["labels"]
    out = _write_config(args, held, what, params, spread, source, episodes, walks, seed)
    summary = report(config, algo, state, best, out, meta["seed"], labels, scenarios=scenarios,
                     num_episodes=episodes, num_walks=walks, key=jax.random.PRNGKey(seed),
                     headline=(args.member, args.checkpoint))
    steps = sum(_episode_steps(r, params.max_steps) + _episode_steps(r["best"], params.max_steps)
                for r in summary["per_seed"])
    title = f"{config.algo.upper()} from {args.run} (member {args.member}, {args.checkpoint}, argmax)"
    return out, summary, what, steps, title


def _eval_over_sizes(args, held):
    """--run of a run over sizes (train_cells, or a cell of a set over sizes), no scenarios or sizes
    given: train's own final report, cell by cell (training/report.report_over_sizes), or None."""
    from ..scenarios import CELL_FIELDS, report_cells
    from ..training.loop import load_run
    from ..training.report import report_over_sizes

    trained = _run_config(args.run)
    given = args.scenarios is not None or args.target_spread is not None or args.cells is not None
    if trained is None or given or any(getattr(args, f, None) is not None for f in CELL_FIELDS):
        return None
    params = dataclasses.replace(trained.env, **env_overrides(args))
    cells = report_cells(params, trained.scenario_space, trained.train_cells, trained.network)
    if not cells:
        return None
    config, algo, (state, best), meta = load_run(args.run)
    labels = meta["labels"]
    if not 0 <= args.member < len(labels):
        raise ValueError(f"--member: the run has members 0..{len(labels) - 1}, got {args.member}")
    episodes, walks = args.num_episodes or config.eval_envs, args.num_walks or config.eval_walks
    seed = meta["seed"] + 2 if args.seed is None else args.seed  # train's report uses seed + 2
    what = {"run": str(args.run), "update": meta["update"], "algo": config.algo, "member": args.member,
            "checkpoint": args.checkpoint}
    source = {"source": f"the run's report over sizes: {len(cells)} cells, each at its own size",
              "cells": [rec for rec, _ in cells], "num_scenarios": sum(len(s) for _, s in cells)}
    out = _write_config(args, held, what, params, config.target_spread, source, episodes, walks, seed)
    summary = report_over_sizes(config, algo, state, best, out, meta["seed"], labels, base=params, cells=cells,
                                num_episodes=episodes, num_walks=walks, key=jax.random.PRNGKey(seed),
                                headline=(args.member, args.checkpoint))
    steps = sum(r["num_scenarios"] * s[0].max_steps for r, (_, s) in zip(summary["cells"], cells))  # the headline's
    title = (f"{config.algo.upper()} from {args.run} (member {args.member}, {args.checkpoint}, argmax, "
             f"cell {summary['headline_cell']})")
    return out, summary, what, steps, title


def _eval_lookahead(args, held):
    from ..agents.mappo import make_policy_fns
    from ..evaluate import evaluate_to_dir, public
    from ..planners.classic import get_policy
    from ..planners.lookahead import check_lookahead, lookahead_policy, resolve_end
    from ..training.report import lookahead_args

    config, _, state, _, _, params, spread, scenarios, source, episodes, walks, seed, what = _load_run(args)
    if config.algo != "mappo":
        raise ValueError(f"--lookahead: needs a MAPPO run (the lookahead reads its critic); "
                         f"{args.run} is {config.algo}")
    if args.checkpoint != "last":
        raise ValueError("--lookahead --checkpoint best: a run keeps no critic of its best policy; the lookahead "
                         "flies the last checkpoint's actor with its critic")
    k, m = check_lookahead(resolve_end(args.lookahead, args.candidates, params.num_uavs), args.candidates,
                           params.num_uavs)
    _, _, logits_fn, value_fn = make_policy_fns(config)
    i = args.member
    policy_args = lookahead_args(state, i)
    what.update(lookahead=k, candidates=m, propose=args.propose)
    propose = get_policy(args.propose, params) if args.propose else None
    out = _write_config(args, held, what, params, spread, source, episodes, walks, seed)
    ahead = {"end": "a rollout to the end", "end-by-agent": "a rollout to the end, agent by agent"}.get(
        k, f"lookahead {k}")
    title = (f"MAPPO from {args.run} (member {i}, last) + {ahead}, {m} candidates"
             + (f" + {args.propose}'s" if args.propose else ""))

    def make(a, det):
        return lookahead_policy(logits_fn, value_fn, a, k=k, candidates=m, propose=propose)

    summary = evaluate_to_dir(out, scenarios, make,
                              policy_args, deterministic=True, num_episodes=episodes, num_walks=walks,
                              key=jax.random.PRNGKey(seed), title=title)
    return out, public(summary), what, _episode_steps(summary, params.max_steps), title


def _eval_policy(args, held):
    from ..evaluate import evaluate_to_dir, public
    from ..planners.classic import get_policy

    params, spread = env_from_args(args)
    scenarios, source = _scenarios(args, params, spread, get_preset(args.preset).space)
    if args.policy == "beam":
        return _eval_beam(args, held, params, spread, scenarios, source)
    kw = {"k": 3 if args.lookahead is None else args.lookahead} if args.policy == "greedy" else {}
    policy = get_policy(args.policy, params, **kw)
    episodes, walks = args.num_episodes or 64, args.num_walks or 1000
    seed = 0 if args.seed is None else args.seed
    what = {"policy": args.policy}
    out = _write_config(args, held, what, params, spread, source, episodes, walks, seed)
    title = f"{args.policy} planner"
    summary = evaluate_to_dir(out, scenarios, lambda a, det: policy, None, deterministic=args.policy != "random",
                              num_episodes=episodes, num_walks=walks, key=jax.random.PRNGKey(seed), title=title)
    return out, public(summary), what, _episode_steps(summary, params.max_steps), title


def _eval_beam(args, held, params, spread, scenarios, source):
    import jax.numpy as jnp

    from ..evaluate import counts, public, score_plans, write_evaluation

    from ..scenarios import stack
    from ..planners.beam import beam_search_batch, check_width

    width = check_width(args.beam_width)
    episodes, walks = args.num_episodes or 64, args.num_walks or 1000
    seed = 0 if args.seed is None else args.seed
    what = {"policy": "beam", "beam_width": width}
    out = _write_config(args, held, what, params, spread, source, episodes, walks, seed)
    batch = stack(scenarios)
    t0 = time.perf_counter()
    search = beam_search_batch.lower(batch, width=width).compile()
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    plans, found = jax.block_until_ready(search(batch))
    search_s = time.perf_counter() - t0
    # a plan is deterministic: played once, scored with every episode's walks (evaluate.counts)
    ev = score_plans(scenarios, plans, jax.random.PRNGKey(seed), counts(len(scenarios), episodes, walks, True)[1])
    title = f"beam search, width {width}"
    write_evaluation(out, ev, title)
    summary = public(ev.figures())
    summary.update(beam_p_mean=float(jnp.mean(found)), search_s=search_s, compile_s=compile_s,
                   search_s_per_scenario=search_s / len(scenarios))
    steps = len(scenarios) * params.max_steps * width * 3 ** params.num_uavs  # children scored
    return out, summary, what, steps, title


def _write_config(args, held, what, params, spread, source, episodes, walks, seed):
    """--out created and locked (held to the end of the command, see run), with its config.json."""
    out = held.enter_context(runs.claimed_out_dir(args.out))
    runs.write_json(out / "config.json", {"eval": what, "env": params.to_dict(), "target_spread": spread,
                                          "scenarios": source, "num_episodes": episodes, "num_walks": walks,
                                          "seed": seed})
    return out


def _scenarios_path(args):
    """--scenarios as given, or, for a scenario space's name (and no file of that name), its set."""
    from pathlib import Path

    from ..env import SPACES
    from ..scenarios import space_eval_file

    text = args.scenarios
    if text is None or text not in SPACES or Path(text).exists():
        return text
    path = space_eval_file(text)
    if path is None:
        raise ValueError(f"--scenarios {text}: the {text!r} space has no committed evaluation set; give a FILE")
    return path


def _cell_set(args):
    """(path, its JSON object) where the evaluation reads a set over sizes cell by cell, else None:
    --scenarios naming one, or (no --run, no --target-spread) the preset's space's set."""
    from ..scenarios import read_cell_set, space_eval_file

    path = args.scenarios
    if path is None and not args.run and args.target_spread is None:
        path = space_eval_file(get_preset(args.preset).space)
    obj = None if path is None else read_cell_set(path)
    if obj is None and args.cells is not None:
        raise ValueError("--cells: picks cells of a set over sizes; give --scenarios fleet (or, without --run, "
                         "--preset fleet)")
    return None if obj is None else (path, obj)


def _flyable(args, cells: list[dict]) -> list[dict]:
    """--run without --cells: the cells whose sizes its networks fly (one-line error where none is)."""
    import types

    from ..scenarios import check_network_fields
    from ..training.loop import load_run

    config = _run_config(args.run) or load_run(args.run)[0]
    trained = config.env
    ok = []
    for c in cells:
        try:
            check_network_fields(trained, types.SimpleNamespace(**c["env"]), config.network)  # the sizes alone
        except ValueError:
            continue
        ok.append(c)
    if not ok:
        raise ValueError(f"--run {args.run}: its networks fly {trained.height}x{trained.width} grids with "
                         f"{trained.num_uavs} UAVs; the set over sizes has no such cell (name one with --cells "
                         "to see why not)")
    return ok


def _check_cells(args, path, cells: list[dict]) -> None:
    """What would refuse a cell, checked before --out is made: its sizes (--run: the accepted range, then
    the networks'), its scenarios, the beam's width, the lookahead's arguments."""
    import types

    from ..planners.beam import check_width
    from ..planners.lookahead import check_lookahead, resolve_end
    from ..scenarios import check_network_fields, check_size_range, load_cells

    if args.run:
        from ..training.loop import load_run

        config = _run_config(args.run) or load_run(args.run)[0]
        base = config.env
        for c in cells:
            check_size_range(base, c["env"])
            check_network_fields(base, types.SimpleNamespace(**c["env"]), config.network)
        if args.lookahead is not None:
            if config.algo != "mappo" or args.checkpoint != "last":
                raise ValueError("--lookahead: needs a MAPPO run's last checkpoint (it reads the critic)")
            for c in cells:
                u = c["num_uavs"]
                check_lookahead(resolve_end(args.lookahead, args.candidates, u), args.candidates, u)
    else:
        base = env_from_args(args)[0]
    load_cells(path, base, [(c["side"], c["num_uavs"]) for c in cells])
    if args.policy == "beam":
        check_width(args.beam_width)


def _eval_cells(args, held, path, obj):
    """The set over sizes, cell by cell: each cell's evaluation in cells/NAME/, a row per cell."""
    from ..scenarios import CELL_FIELDS, cell_name
    from ..training.report import CELL_ROW

    given = [f for f in CELL_FIELDS if getattr(args, f, None) is not None]
    if given:
        raise ValueError(f"--{given[0].replace('_', '-')}: a set over sizes gives each cell its own; pick cells with "
                         "--cells")
    by_size = {(c["side"], c["num_uavs"]): c for c in obj["cells"]}
    missing = [list(s) for s in args.cells or () if s not in by_size]
    if missing:
        raise ValueError(f"--cells: {path} holds no cell {missing}; it holds {[list(s) for s in by_size]}")
    cells = [by_size[s] for s in args.cells] if args.cells else list(by_size.values())
    if args.run and not args.cells:
        cells = _flyable(args, cells)
    _check_cells(args, path, cells)
    out = held.enter_context(runs.claimed_out_dir(args.out))
    rows, steps, title = [], 0, ""
    for c in cells:
        name = cell_name(c)
        ns = argparse.Namespace(**vars(args))
        env = c["env"]
        ns.height, ns.width, ns.num_uavs, ns.max_steps = env["height"], env["width"], env["num_uavs"], env["max_steps"]
        ns.target_start, ns.uav_headings = tuple(env["target_start"]), tuple(env["uav_headings"])
        ns.uav_starts = tuple(map(tuple, env["uav_starts"]))
        ns.out, ns.cell = out / "cells" / name, (name, path, c["scenarios"])
        t0 = time.perf_counter()
        with contextlib.ExitStack() as cell_held:
            c_out, summary, what, c_steps, title = (_eval_run if args.run else _eval_policy)(ns, cell_held)
            runs.write_json(c_out / "summary.json", {**summary, **what, "wall_s": time.perf_counter() - t0})
        steps += c_steps
        row = {"cell": name, "side": c["side"], "num_uavs": c["num_uavs"], "trained": c["trained"],
               **{k: summary[k] for k in CELL_ROW if k in summary}, "wall_s": time.perf_counter() - t0}
        rows.append(row)
        print(f"  {name}{'' if c['trained'] else ' (untrained)'}: predicted {row['detection_prob_predicted']:.3f}, "
              f"Monte Carlo {row['detection_prob_monte_carlo']:.3f} +- {row['stderr']:.3f}, separation violations "
              f"{row['separation_violations']:.2f}")
    n = sum(r["num_scenarios"] for r in rows)

    def mean(k):
        return sum(r[k] * r["num_scenarios"] for r in rows) / n

    summary = {k: mean(k) for k in ("detection_prob_predicted", "detection_prob_monte_carlo", "separation_violations",
                                    "shielded_steps")}
    summary.update(stderr=sum((r["stderr"] * r["num_scenarios"]) ** 2 for r in rows) ** 0.5 / n, num_scenarios=n,
                   cells=rows, scenarios=f"{len(rows)} cells of {path}")
    what = {"run": str(args.run)} if args.run else {"policy": args.policy}
    runs.write_json(out / "config.json", {"eval": {**what, "cells": [r["cell"] for r in rows]}, "scenarios": str(path),
                                          "num_episodes": args.num_episodes, "num_walks": args.num_walks,
                                          "seed": args.seed})
    return out, summary, what, steps, f"{title.split(' (')[0]}, {len(rows)} cell{'s' if len(rows) > 1 else ''}"


def run(args) -> int:
    _check_args(args)
    args.scenarios = _scenarios_path(args)
    t0 = time.perf_counter()
    with contextlib.ExitStack() as held:  # --out's lock, from its creation to its summary.json
        cells = _cell_set(args)
        if cells is not None:
            out, summary, what, env_steps, title = _eval_cells(args, held, *cells)
        else:
            out, summary, what, env_steps, title = (_eval_run if args.run else _eval_policy)(args, held)
        wall = time.perf_counter() - t0
        summary.update(what, wall_s=wall, env_steps=env_steps, env_steps_per_s=env_steps / wall)
        runs.write_json(out / "summary.json", summary)
    print(f"{title}: predicted {summary['detection_prob_predicted']:.3f}, Monte Carlo "
          f"{summary['detection_prob_monte_carlo']:.3f} +- {summary['stderr']:.3f} over {summary['num_scenarios']} "
          f"scenario(s), separation violations {summary['separation_violations']:.2f}"
          + (f", shielded steps {summary['shielded_steps']:.2f}" if summary.get("shielded_steps") else "")
          + f", {wall:.1f} s -> {out}")
    if "headline_cell" in summary:
        print("  cell by cell, predicted P, each cell at its own size (summary.json \"cells\"):")
        print(cell_table(summary["cells"]))
    if "over_seeds" in summary and summary["over_seeds"]["num_members"] > 1:
        o = summary["over_seeds"]
        for which in ("last", "best"):
            f = o[f"detection_prob_monte_carlo_{which}"]
            print(f"  {o['num_members']} members, {which}: Monte Carlo mean {f['mean']:.3f} (min {f['min']:.3f}, "
                  f"max {f['max']:.3f}) +- {f['stderr']:.3f}")
    return 0
