"""Fig. 7: predicted against Monte Carlo detection probability, in `exact` and `paper` Bayes modes.

The agent trained on the varying-start distribution (the best of Fig. 9's learners on equal env-steps, member 0, last
checkpoint; trained there or here) plays N episodes, one on each of N distinct scenarios drawn
from that distribution (target start within the training square, time since lost 0-4), with 1000
simulated target walks against each trajectory. The same agent is played twice: with the exact
single-target posterior (`--bayes exact`, the default) and with the paper's printed per-cell
formula (`--bayes paper`). Each episode's predicted P = 1 - exp(-R/10) is set against its Monte Carlo
estimate; the JSON has every pair, the mean gap and how many pairs lie within 2 Monte Carlo
standard errors. A third panel replays every flown plan and shows the map's mass at each step.

Why they differ: in exact mode the map is the posterior of the one target given no detection, so
prod_t prod_u (1 - up_u) is exactly the chance that the trajectory misses the simulated target
and the two estimates differ only by Monte Carlo noise. The paper's formula updates each scanned
cell as if it held its own target and never renormalises, so the map stops being a distribution
and the predicted P departs from what a simulated target meets.

    python experiments/fig07_predicted_vs_mc.py                # 200 episodes x 1000 walks per mode
    python experiments/fig07_predicted_vs_mc.py --scale paper  # the same on the `various` preset
"""

from __future__ import annotations

import json
import sys

import numpy as np

import fig_common as fc
from fig09_envs_various import various_agent

FIGURE = "fig07_predicted_vs_mc"
SCALES = {"default": dict(episodes=200, walks=1000),
          "paper-cpu": dict(episodes=200, walks=1000,
                            expect="about 3 min on 2 idle CPU cores once Fig. 9's agent is there (else + its 35 min)"),
          "paper": dict(episodes=200, walks=1000),
          "smoke": dict(episodes=12, walks=100)}


def scenarios(base, spread: int, n: int, seed: int = 0) -> list[dict]:
    """n distinct (target start, time since lost) pairs from the training square (with repeats
    only when the square has fewer than n)."""
    rng = np.random.default_rng(seed)
    cells = [(r, c, t) for r, c in fc.square_starts(base, spread) for t in range(5)]
    idx = rng.choice(len(cells), size=n, replace=n > len(cells))
    return [{"target_start": [int(cells[i][0]), int(cells[i][1])], "time_since_lost": int(cells[i][2])} for i in idx]


def main(argv=None) -> int:
    ap = fc.parser(__doc__, "about 2 min on 2 shared CPU cores once Fig. 9's agent is there (else + its training)",
                   SCALES)
    args, sc, t0 = fc.parse(ap, argv, SCALES)
    run, spread = various_agent(args.work, args.scale)
    from oc_mappo_jax.env import EnvParams

    base = EnvParams.from_dict(fc.config(run)["train"]["env"])
    scen = scenarios(base, spread, sc["episodes"])
    work = fc.Path(args.work) / "fig07"
    work.mkdir(parents=True, exist_ok=True)
    scen_file = work / f"scenarios_{args.scale}.json"
    scen_file.write_text(json.dumps(scen))
    modes = {}
    for bayes in ("exact", "paper"):
        d = fc.cached(args.work, f"fig07/{args.scale}_{bayes}",
                      ["eval", "--run", str(run), "--scenarios", str(scen_file), "--bayes", bayes,
                       "--num-episodes", str(len(scen)), "--num-walks", str(sc["walks"])])
        lines = [json.loads(x) for x in (d / "plans.jsonl").read_text().splitlines()]
        pred = np.array([x["detection_prob_predicted"] for x in lines])
        mc = np.array([x["detection_prob_monte_carlo"] for x in lines])
        se = np.sqrt(np.clip(mc * (1 - mc), 1e-12, None) / sc["walks"])
        modes[bayes] = {"eval": str(d), "predicted": pred.tolist(), "monte_carlo": mc.tolist(),
                        "mean_gap": float(np.mean(pred - mc)), "mean_abs_gap": float(np.mean(np.abs(pred - mc))),
                        "max_abs_gap": float(np.max(np.abs(pred - mc))),
                        "within_2se": float(np.mean(np.abs(pred - mc) <= 2 * se + 1e-9)),
                        "mean_predicted": float(pred.mean()), "mean_monte_carlo": float(mc.mean()),
                        "map_mass": map_mass(lines, bayes)}

    plt = fc.pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.6))
    axes[1].sharex(axes[0])
    axes[1].sharey(axes[0])
    lo = min(min(m["predicted"] + m["monte_carlo"]) for m in modes.values())
    for ax, (bayes, m) in zip(axes, modes.items()):
        ax.plot([lo, 1], [lo, 1], "k--", lw=1, label="predicted = Monte Carlo")
        ax.scatter(m["monte_carlo"], m["predicted"], s=10, alpha=0.6)
        ax.set_title(f"bayes={bayes}: mean gap {m['mean_gap']:+.3f}, {100 * m['within_2se']:.0f}% within 2 s.e.")
        ax.set_xlabel(f"Monte Carlo P ({sc['walks']} walks)")
        ax.legend(fontsize=8, loc="upper left")
    axes[0].set_ylabel("predicted P = 1 - exp(-R/10)")
    for bayes, m in modes.items():
        mass = m["map_mass"]
        steps = np.arange(len(mass["mean"]))
        line, = axes[2].plot(steps, mass["mean"], label=f"bayes={bayes} (mean over episodes)")
        axes[2].fill_between(steps, mass["min"], mass["max"], color=line.get_color(), alpha=0.2)
    axes[2].set_xlabel("step")
    axes[2].set_ylabel("mass of the map (sum of its cells)")
    axes[2].set_title("what the map holds: the target's whole probability, or less", fontsize=10)
    axes[2].legend(fontsize=8)
    fig.suptitle(f"Fig. 7: {len(scen)} episodes of the various-trained agent", fontsize=10)

    ex, pa = modes["exact"], modes["paper"]
    lost = 1 - pa["map_mass"]["mean"][-1]
    direction = "under" if pa["mean_gap"] < 0 else "over"
    notes = (f"Why: in exact mode the map is the one target's posterior given no detection, so the predicted P is "
             f"the trajectory's true detection probability and differs from Monte Carlo by walk noise only "
             f"(mean |gap| {ex['mean_abs_gap']:.4f}, {100 * ex['within_2se']:.0f}% of episodes within 2 s.e.). "
             f"The paper's Eq. 2 updates each scanned cell on its own, TPM' = TPM (1-tp) / ((1-tp) TPM + tp (1-TPM)), "
             f"and never renormalises the map: after a scan without detection the scanned cells lose mass and "
             f"the unscanned ones do not gain it, so the map holds less than the whole probability and every later "
             f"scan finds less than there is: P is {direction}-predicted by {abs(pa['mean_gap']):.3f} on average "
             f"(predicted {pa['mean_predicted']:.3f} against Monte Carlo {pa['mean_monte_carlo']:.3f}).")
    data = {
        "scale": args.scale, "agent": str(run), "agent_config": fc.config(run), "member": 0, "checkpoint": "last",
        "episodes": len(scen), "walks": sc["walks"], "scenarios": scen, "modes": modes, "notes": notes,
        "claims": [
            fc.claim("predicted P matches Monte Carlo (Fig. 7), exact Bayes", "the two curves lie on each other",
                     f"mean gap {ex['mean_gap']:+.4f}, mean |gap| {ex['mean_abs_gap']:.4f}, "
                     f"{100 * ex['within_2se']:.0f}% of {len(scen)} episodes within 2 s.e.",
                     bool(ex["within_2se"] >= 0.9), f"{ex['mean_abs_gap']:.4f} mean |gap|"),
            fc.claim("the same with the paper's Bayes formula (Eq. 2)", "the two curves lie on each other",
                     f"mean gap {pa['mean_gap']:+.4f}, mean |gap| {pa['mean_abs_gap']:.4f}, "
                     f"{100 * pa['within_2se']:.0f}% within 2 s.e.",
                     bool(pa["within_2se"] >= 0.9), f"{pa['mean_abs_gap']:.4f} mean |gap|"),
            fc.claim("... because Eq. 2 loses the map's mass: what it holds after the last step",
                     "(the paper's map is a distribution)",
                     f"{pa['map_mass']['mean'][-1]:.3f} on average ({pa['map_mass']['min'][-1]:.3f}-"
                     f"{pa['map_mass']['max'][-1]:.3f}) against exact Bayes' {ex['map_mass']['mean'][-1]:.3f}",
                     None, f"{100 * lost:.1f} % lost"),
        ],
    }
    fc.write(args.out_dir, FIGURE, fig, data, t0, argv)
    return 0


def map_mass(lines: list[dict], bayes: str) -> dict:
    """The map's total mass (the sum of its cells: with reflecting borders nothing leaves the grid)
    at every step of each episode's flown plan, replayed under `bayes` -> {"mean", "min", "max"}
    over the episodes, per step."""
    import jax

    from oc_mappo_jax.env import EnvParams, rollout
    from oc_mappo_jax.scenarios import stack

    batch = stack([EnvParams.from_dict(x["scenario"]).replace(bayes=bayes) for x in lines])
    # jitted: one compile per mode, where op by op each of the replay's operations compiles on its own
    traj = jax.jit(jax.vmap(rollout))(batch, np.asarray([x["actions"] for x in lines], np.int32))
    mass = np.asarray(traj.tpm.sum((-2, -1)), np.float64)
    return {"mean": mass.mean(0).tolist(), "min": mass.min(0).tolist(), "max": mass.max(0).tolist()}


if __name__ == "__main__":
    sys.exit(main())
