"""Fig. 8: 768 environments x 1 round against 10 environments x 40 rounds, on the fixed scenario.

A round is one episode's worth of steps per environment (`--rollout-steps` = max_steps for 768
environments, 40 x max_steps for 10), so an update of the first samples 768 episodes and one of the
second 400. Both get about the same env-step budget; each trains S seeds as one vmapped run.
Detection probability (argmax policy, predicted) against env-steps and against wall time (the
vmapped run's, all seeds together), seed mean and min-max band; greedy and the beam search (the
best-known plan) on the same scenarios as the yardsticks.

    python experiments/fig08_envs_fixed.py                    # quick preset, 3 seeds, ~92 k env-steps each
    python experiments/fig08_envs_fixed.py --scale paper-cpu  # paper preset, 3 seeds, ~0.55 M env-steps each
    python experiments/fig08_envs_fixed.py --scale paper      # paper preset, 10 seeds, ~2.3 M env-steps each

At paper-cpu two more learners take the paper's claim apart:
- "large_eq" equalises the gradient steps: 768 x 1 with 16 minibatches instead of 8 makes
  12 x 4 x 16 = 768 steps on minibatches of 2,880 samples, where 10 x 40 makes 23 x 4 x 8 = 736 on
  minibatches of 3,000. Same data, same steps, same step size: what is left between the two is
  how many times the policy that collects the data is renewed (12 against 23 updates);
- "large_upd" equalises the updates: the 768 x 1 run continued (`train --resume --num-updates 23`)
  to 10 x 40's 23 updates, and so its gradient steps, on twice the env-steps.

`fig09_envs_various.py` is the same comparison on the varying-target distribution.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import numpy as np

import fig_common as fc

FIGURE = "fig08_envs_fixed"
# per scale: preset, seeds, (envs, rounds, updates) of the two learners, and where given the
# minibatch count of "large_eq" (the large one with as many gradient steps as the small one; with it
# comes "large_upd", the large one continued to the small one's updates)
SCALES = {
    "default": dict(preset="quick", seeds=3, large=(768, 1, 5), small=(10, 40, 10), extra=[]),
    "paper-cpu": dict(preset="paper", seeds=3, large=(768, 1, 12), small=(10, 40, 23), extra=[], equalised=16,
                      expect="about 40 min on 2 idle CPU cores (3 runs of 3 seeds, ~0.55 M env-steps each, and "
                             "one continued for ~0.5 M more)"),
    "paper": dict(preset="paper", seeds=10, large=(768, 1, 50), small=(10, 40, 96), extra=[]),
    "smoke": dict(preset="quick", seeds=1, large=(8, 1, 2), small=(8, 1, 2), extra=fc.SMOKE_TRAIN),  # one run
}


def max_steps(sc: dict) -> int:
    from oc_mappo_jax.env import get_preset

    return 12 if sc["extra"] == fc.SMOKE_TRAIN else get_preset(sc["preset"]).env.max_steps


def learners(sc: dict) -> tuple[str, ...]:
    return ("large", "small", "large_eq", "large_upd") if sc.get("equalised") else ("large", "small")


def train_pair(work, sub: str, sc: dict, seeds: int, scenario: list[str], updates_scale: float = 1.0,
               which=None) -> dict:
    """The learners of Figs. 8/9 -> {"large": run, "small": run[, "large_eq": run, "large_upd": run]}."""
    t = max_steps(sc)
    out = {}
    for which in which or learners(sc):
        if which == "large_upd":
            out[which] = continued(out.get("large") or train_pair(work, sub, sc, seeds, scenario, updates_scale,
                                                                  ("large",))["large"],
                                   max(1, round(sc["small"][2] * updates_scale)))
            continue
        envs, rounds, updates = sc["large" if which == "large_eq" else which]
        updates = max(1, round(updates * updates_scale))
        extra = [*sc["extra"], *scenario, "--num-envs", str(envs), "--rollout-steps", str(rounds * t),
                 "--log-every", str(max(1, updates // 5))]
        minibatches = sc["equalised"] if which == "large_eq" else 8
        if "--num-minibatches" not in extra:
            extra += ["--num-minibatches", str(minibatches)]
        tag = f"_mb{minibatches}" if which == "large_eq" else ""
        out[which] = fc.train(work, f"{sub}/{sc['preset']}_n{envs}x{rounds}{tag}", sc["preset"], seeds, updates,
                              extra)
    return out


def continued(run, updates: int):
    """A copy of the finished `run` trained on to `updates` in all (`train --resume`, bit for bit the
    run's own continuation), next to it as <run>_to<updates>: in the run cache, keyed by the run's own
    key and the updates."""
    run = Path(run)
    stamp = run / "command.json"
    source = stamp.read_text() if stamp.is_file() else run.name

    def resume(out: Path) -> None:  # unfinished until the resumed run writes its own summary.json
        shutil.copytree(run, out, dirs_exist_ok=True,
                        ignore=shutil.ignore_patterns("writer.lock", "command.json", "summary.json"))
        fc.oc(["train", "--resume", str(out), "--num-updates", str(updates)])

    return fc.cached(run.parent, f"{run.name}_to{updates}",
                     ["continue", "--from", source, "--num-updates", str(updates)], make=resume)


def gradient_steps(run) -> int:
    c = fc.config(run)["train"]
    return c["num_updates"] * c["update_epochs"] * c["num_minibatches"]


def figure(args, argv, figure_name: str, sc: dict, scenario: list[str], title: str, t0: float,
           paper: str = "768 GPU environments x 1 round reach the same P as 10 x 40 rounds") -> int:
    seeds = args.seeds or sc["seeds"]
    fc.check_seeds(seeds)
    scale = (args.updates / sc["large"][2]) if args.updates else 1.0  # --updates sets the 768-env run's count
    sub = figure_name.split("_")[0]
    runs = train_pair(args.work, sub, sc, seeds, scenario, scale)
    y = fc.yardsticks(args.work, runs["small"])
    curves = {name: fc.curve(run) for name, run in runs.items()}
    labels = {}
    for name, run in runs.items():
        c = fc.config(run)["train"]
        labels[name] = f"{c['num_envs']} envs x {c['rollout_steps']} steps"
        if "large_eq" in runs:
            labels[name] += f", {c['num_updates']} updates, {gradient_steps(run)} gradient steps"

    plt = fc.pyplot()
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4))
    for name, c in curves.items():
        if name == "large_upd":  # the large run's own curve up to its end, so drawn from there on, dashed
            k = len(curves["large"]["update"]) - 1
            fc.band(a, c["env_steps"][k:], c["values"][k:], labels[name] + ", continued", ls="--")
            continue  # and not against wall time: a continued run's clock restarts with its resume
        fc.band(a, c["env_steps"], c["values"], labels[name])
        fc.band(b, c["wall_s"], c["values"], labels[name])
    for ax, xl in ((a, "env-steps per seed"), (b, f"wall time of the vmapped run, s ({seeds} seeds)")):
        fc.draw_yardsticks(ax, y)
        ax.set_xlabel(xl)
        ax.set_ylabel("predicted P (argmax policy)")
        ax.legend(fontsize=8)
    a.ticklabel_format(axis="x", style="sci", scilimits=(3, 3))
    a.set_title(title)

    final = {n: np.asarray(c["values"][-1]) for n, c in curves.items()}
    wall = {n: fc.summary(r)["wall_s"] for n, r in runs.items()}
    big, small = "large", "small"
    data = {
        "scale": args.scale, "preset": sc["preset"], "scenario_flags": scenario, "seeds": list(range(seeds)),
        "runs": {n: str(r) for n, r in runs.items()}, "configs": {n: fc.config(r) for n, r in runs.items()},
        "greedy": y["greedy"], "yardsticks": y, "curves": curves, "final": {n: v.tolist() for n, v in final.items()},
        "wall_s_runs": wall, "gradient_steps": {n: gradient_steps(r) for n, r in runs.items()},
        "notes": equalised_notes(runs, final) if "large_eq" in runs else "",
        "claims": [
            fc.claim(f"{labels[big]} learns at least as well per env-step as {labels[small]}",
                     paper,
                     f"final P {fc.spread(final[big])} vs {fc.spread(final[small])} ({seeds} seeds, "
                     f"{curves[big]['env_steps'][-1]:.0f} vs {curves[small]['env_steps'][-1]:.0f} env-steps)",
                     bool(final[big].mean() >= final[small].mean() - 0.01),
                     f"{final[big].mean() - final[small].mean():+.3f}"),
            *(equalised_claims(labels, final, seeds) if "large_eq" in runs else []),
            fc.claim("... and in less wall time", "768 x 1 much faster (on a GPU)",
                     f"{wall[big]:.0f} s vs {wall[small]:.0f} s for the whole vmapped run on "
                     f"{__import__('os').cpu_count()} shared CPU cores: not the paper's hardware, not comparable",
                     None, f"{wall[small] / max(wall[big], 1e-9):.2f}x"),
            fc.claim("the learners against the planners on the same scenarios", "(no planner in the paper)",
                     "; ".join(f"{labels[n]} {fc.spread(v)}" for n, v in final.items())
                     + f" vs greedy {y['greedy']:.3f}, beam {y['beam']:.3f}", None,
                     f"{max(v.mean() for v in final.values()) - y['best_known']:+.3f} from the best-known plan "
                     "(the best learner)"),
        ],
    }
    fc.write(args.out_dir, figure_name, fig, data, t0, argv)
    return 0


def equalised_claims(labels: dict, final: dict, seeds: int) -> list[dict]:
    """The experiments behind the first claim: the large learner given the small one's gradient
    steps, and its updates."""
    small, big = final["small"].mean(), final["large"].mean()
    out = []
    for name, what, extra in (("large_eq", "as many gradient steps", "the same env-steps"),
                              ("large_upd", "as many updates", "twice the env-steps")):
        v = final[name].mean()
        out.append(fc.claim(f"... with {what} ({labels[name]}; {extra})", "(the paper does not equalise them)",
                            f"final P {fc.spread(final[name])} vs {fc.spread(final['small'])} ({seeds} seeds; "
                            f"{big:.3f} with its own)", bool(v >= small - 0.01), f"{v - small:+.3f}"))
    return out


def equalised_notes(runs: dict, final: dict) -> str:
    """What the two equalised learners say about the first claim, in the numbers of this run."""
    steps = {n: gradient_steps(r) for n, r in runs.items()}
    p = {n: float(v.mean()) for n, v in final.items()}
    gap = p["small"] - p["large"]

    def share(name):
        return f"{100 * (p[name] - p['large']) / gap:.0f} %" if abs(gap) > 1e-9 else "all"

    text = (f"Why the large learner trails at equal env-steps: an update makes 4 epochs x its minibatches of "
            f"gradient steps whatever its batch, so 768 x 1 makes {steps['large']} steps in its "
            f"{fc.config(runs['large'])['train']['num_updates']} updates where 10 x 40 makes {steps['small']} in "
            f"{fc.config(runs['small'])['train']['num_updates']}. With 16 minibatches ({steps['large_eq']} steps on "
            f"the same data) it scores {p['large_eq']:.3f}, {share('large_eq')} of the gap to 10 x 40's "
            f"{p['small']:.3f}; continued to as many updates ({steps['large_upd']} steps, twice the env-steps) "
            f"{p['large_upd']:.3f}, {share('large_upd')} of it. ")
    if p["large_upd"] >= p["small"] - 0.01:
        return text + ("So what 768 x 1 lacks is updates, not samples: the paper's claim holds per update (768 x 1 "
                       "reaches 10 x 40's P in as many updates, on a batch 1.9 times larger), not per env-step.")
    return text + ("Neither steps nor updates make up the whole gap here, so the paper's claim does not hold at this "
                   "budget on either count.")


def main(argv=None) -> int:
    ap = fc.parser(__doc__, "about 10 min on 2 shared CPU cores (2 runs of 3 seeds, ~92 k env-steps each, quick)",
                   SCALES)
    args, sc, t0 = fc.parse(ap, argv, SCALES)
    return figure(args, argv, FIGURE, sc, [], f"Fig. 8 ({sc['preset']}, fixed scenario)", t0)


if __name__ == "__main__":
    sys.exit(main())
