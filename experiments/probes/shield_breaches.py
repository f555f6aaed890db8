"""Why a shielded policy still breaches separation: every breach step of the plans a run flew
(its plans.jsonl, one flown plan per scenario), replayed, and sorted by what the one-step shield
(env/dynamics.py `shield`) had to choose from at that step:

- no joint action of the 3^U keeps every pair min_separation apart;
- some do, but each needs a UAV the shield changes to take an unavailable action (into the border
  clip), which the shield never does;
- a safe joint action the shield could fly existed (the shield failed: should never be counted).

    oc-mappo eval --run pretrained/generalist --scenarios oc_mappo_jax/data/anywhere_eval.json \\
        --out runs/generalist_anywhere
    python experiments/probes/shield_breaches.py --plans runs/generalist_anywhere \\
        --out experiments/results/shield_breaches.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

KINDS = ("no_safe_joint_action", "safe_only_into_the_border_clip", "safe_and_allowed_existed")


def breach_kinds(plans_jsonl: Path) -> dict:
    """-> episodes, episodes with a breach, and the breach steps counted by KINDS."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from oc_mappo_jax.env import EnvParams, rollout
    from oc_mappo_jax.env.dynamics import joint_actions, joint_moves

    @jax.jit
    def replay(params, actions):  # one program per scenario shape: the flown steps and every step's choices
        traj = rollout(params, actions)
        _, _, _, avail, breaches = jax.vmap(lambda p, h: joint_moves(p, h, params))(traj.pos[:-1], traj.heading[:-1])
        return traj.violations, traj.actions, avail, breaches

    counts, episodes, breached = dict.fromkeys(KINDS, 0), 0, 0
    for line in plans_jsonl.read_text().splitlines():
        plan = json.loads(line)
        params = EnvParams.from_dict(plan["scenario"])
        violations, flown, avail, breaches = map(np.asarray, replay(params, jnp.asarray(plan["actions"], jnp.int32)))
        episodes += 1
        steps = np.nonzero(violations)[0]
        breached += int(steps.size > 0)
        cand = joint_actions(params.num_uavs)
        for t in steps:
            safe = breaches[t] == 0
            allowed = np.all((cand == flown[t][None]) | avail[t], -1)
            kind = KINDS[0] if not safe.any() else KINDS[1] if not (safe & allowed).any() else KINDS[2]
            counts[kind] += 1
    return {"episodes": episodes, "episodes_with_a_breach": breached, "breach_steps": counts}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--plans", action="append", required=True, metavar="DIR",
                    help="a directory holding a plans.jsonl (an eval or train output; repeatable)")
    ap.add_argument("--out", default=None, help="write the counts to this JSON file")
    args = ap.parse_args(argv)
    missing = [d for d in args.plans if not (Path(d) / "plans.jsonl").is_file()]
    if missing:
        ap.error(f"--plans {missing[0]}: no plans.jsonl there")
    rows = {}
    for d in args.plans:
        rows[d] = breach_kinds(Path(d) / "plans.jsonl")
        print(f"{d}: {rows[d]['episodes']} episodes, {rows[d]['episodes_with_a_breach']} with a breach, "
              f"breach steps {rows[d]['breach_steps']}")
    if args.out:
        from oc_mappo_jax.files import write_results

        write_results(args.out, {"command": "python experiments/probes/shield_breaches.py "
                                 + " ".join(f"--plans {d}" for d in args.plans) + f" --out {args.out}",
                                 "kinds": list(KINDS), "plans": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
