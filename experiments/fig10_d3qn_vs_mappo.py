"""Fig. 10: D3QN against OC-MAPPO by wall-clock training time.

Both learn the OC reward on the same scenario, S seeds as one vmapped run each (`oc-mappo train
--algo d3qn` / the default MAPPO), and are evaluated the same way (argmax / greedy-Q policy,
predicted P, every block of updates). Plotted against the wall time of the vmapped run: the mean
over seeds with its min-max band, and the best seed's curve (the paper plots the best and the mean
detection probability). Greedy dashed, the beam search (the best-known plan) dotted. The MAPPO run
is the one of Fig. 6 when the command is the same (reused, not retrained).

    python experiments/fig10_d3qn_vs_mappo.py                    # quick preset, 3 seeds, 30 updates each,
                                                                 # and D3QN on for 200 updates (past MAPPO's)
    python experiments/fig10_d3qn_vs_mappo.py --scale paper-cpu  # paper preset, 3 seeds, D3QN on 10 envs, 250
    python experiments/fig10_d3qn_vs_mappo.py --scale paper      # paper preset, 10 seeds, D3QN on 10 envs
"""

from __future__ import annotations

import sys

import numpy as np

import fig_common as fc

FIGURE = "fig10_d3qn_vs_mappo"
# long: D3QN's updates for the equal-wall-time run, about MAPPO's wall time at that scale (D3QN's
# update is 3-4x cheaper on 2 CPU cores: 26 s against 75 s for 30 quick updates, idle)
SCALES = {"default": dict(preset="quick", seeds=3, updates=30, log_every=3, extra=[], d3qn=[], long=200),
          "paper-cpu": dict(preset="paper", seeds=3, updates=70, log_every=5, extra=[], d3qn=["--num-envs", "10"],
                            long=250, expect="about 15 min on 2 idle CPU cores once Fig. 6's MAPPO run is there (the "
                                             "two D3QN runs of 3 seeds)"),
          "paper": dict(preset="paper", seeds=10, updates=70, log_every=5, extra=[], d3qn=["--num-envs", "10"],
                        long=250),
          # smoke: 32 envs, so that the long run's buffer passes learning_starts (tests/test_d3qn.py trains it too)
          "smoke": dict(preset="quick", seeds=1, updates=2, log_every=1, extra=fc.SMOKE_TRAIN,
                        d3qn=["--num-envs", "32"], long=4)}


def main(argv=None) -> int:
    ap = fc.parser(__doc__, "about 6 min on 2 idle CPU cores when Fig. 6's MAPPO run is there (the two D3QN "
                            "runs), about 10 min without", SCALES)
    args, sc, t0 = fc.parse(ap, argv, SCALES)
    seeds, updates = fc.budget(args, sc)
    log = fc.train_flags(sc, updates)
    runs = {"mappo": fc.train(args.work, f"fig06/{sc['preset']}_oc", sc["preset"], seeds, updates, log),
            "d3qn": fc.train(args.work, f"fig10/{sc['preset']}_d3qn", sc["preset"], seeds, updates,
                             [*log, "--algo", "d3qn", *sc["d3qn"]])}
    long_log = fc.train_flags(sc, sc["long"])
    runs["d3qn_long"] = fc.train(args.work, f"fig10/{sc['preset']}_d3qn_long", sc["preset"], seeds, sc["long"],
                                 [*long_log, "--algo", "d3qn", *sc["d3qn"]])
    y = fc.yardsticks(args.work, runs["mappo"])
    p_greedy = y["greedy"]
    curves = {n: fc.curve(r) for n, r in runs.items()}

    plt = fc.pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for n, label in (("mappo", "OC-MAPPO"), ("d3qn", f"D3QN, {updates} updates"),
                     ("d3qn_long", f"D3QN, {sc['long']} updates")):
        c = curves[n]
        line = fc.band(ax, c["wall_s"], c["values"], f"{label}, mean", ls="-" if n != "d3qn_long" else "-.")
        v = np.asarray(c["values"])
        ax.plot(c["wall_s"], v[:, int(np.argmax(v[-1]))], color=line.get_color(), ls=":", label=f"{label}, best seed")
    fc.draw_yardsticks(ax, y)
    ax.set_xlabel(f"wall time of the vmapped training run, s ({seeds} seeds)")
    ax.set_ylabel("predicted P (argmax / greedy-Q policy)")
    ax.set_title(f"Fig. 10 ({sc['preset']}): D3QN vs OC-MAPPO")
    ax.legend(fontsize=8)

    fin = {n: np.asarray(c["values"][-1]) for n, c in curves.items()}
    wall = {n: fc.summary(r)["wall_s"] for n, r in runs.items()}
    best = {n: float(np.max(c["values"])) for n, c in curves.items()}
    # at equal wall time: the long D3QN run's mean P (its last evaluation at or before MAPPO's end)
    # against MAPPO's final mean P; if the long run ended first, its final against MAPPO's at that time
    t_m = curves["mappo"]["wall_s"][-1]
    l_wall, l_mean = np.asarray(curves["d3qn_long"]["wall_s"]), np.asarray(curves["d3qn_long"]["values"]).mean(1)
    m_wall, m_mean = np.asarray(curves["mappo"]["wall_s"]), np.asarray(curves["mappo"]["values"]).mean(1)
    if l_wall[-1] >= t_m:
        d3qn_at = float(l_mean[l_wall <= t_m][-1]) if (l_wall <= t_m).any() else np.nan
        t_eq, mappo_at = t_m, float(m_mean[-1])
    else:
        t_eq, d3qn_at = float(l_wall[-1]), float(l_mean[-1])
        mappo_at = float(m_mean[m_wall <= t_eq][-1]) if (m_wall <= t_eq).any() else np.nan
    equal_known = not (np.isnan(mappo_at) or np.isnan(d3qn_at))
    data = {
        "scale": args.scale, "preset": sc["preset"], "seeds": list(range(seeds)), "updates": updates,
        "runs": {n: str(r) for n, r in runs.items()}, "configs": {n: fc.config(r) for n, r in runs.items()},
        "greedy": p_greedy, "yardsticks": y, "curves": curves, "final": {n: v.tolist() for n, v in fin.items()},
        "best_any_eval": best, "wall_s_runs": wall,
        "claims": [
            fc.claim("OC-MAPPO above D3QN, mean and best (Fig. 10)", "MAPPO's mean and best above D3QN's",
                     f"final P {fc.spread(fin['mappo'])} vs {fc.spread(fin['d3qn'])}; best evaluation "
                     f"{best['mappo']:.3f} vs {best['d3qn']:.3f}; {updates} updates each "
                     f"({wall['mappo']:.0f} s vs {wall['d3qn']:.0f} s wall); greedy {p_greedy:.3f}, "
                     f"beam {y['beam']:.3f}",
                     bool(fin["mappo"].mean() > fin["d3qn"].mean() and best["mappo"] >= best["d3qn"]),
                     f"{fin['mappo'].mean() - fin['d3qn'].mean():+.3f} mean"),
            fc.claim("... at equal wall time", "MAPPO above D3QN at every wall time",
                     f"at {t_eq:.0f} s of training (compile included) MAPPO's mean P {mappo_at:.3f} against "
                     f"D3QN's {d3qn_at:.3f} (D3QN trained on for {sc['long']} updates, "
                     + ("past MAPPO's end; greedy " + f"{p_greedy:.3f})" if l_wall[-1] >= t_m else
                        f"which ended at {l_wall[-1]:.0f} s, before MAPPO's {t_m:.0f} s)"),
                     bool(mappo_at > d3qn_at) if equal_known else None,
                     f"{mappo_at - d3qn_at:+.3f}" if equal_known else "not comparable: no evaluation by then"),
        ],
    }
    fc.write(args.out_dir, FIGURE, fig, data, t0, argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())
