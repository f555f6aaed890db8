"""Fig. 9: 10 against 768 environments when the target start varies (the `various` distribution:
each environment draws its own target start at every reset, paper 5.3).

The same learners as Fig. 8 (`fig08_envs_fixed.py`: 768 envs x 1 round, 10 envs x 40 rounds,
about the same env-steps, S seeds vmapped each, and at paper-cpu the 768 x 1 with equalised
gradient steps), trained on the varying-start distribution and evaluated, like greedy and the
beam, on every target start of its square. The best of them (final P, mean over seeds) is the
"trained on various" agent that Figs. 11-12 (and Fig. 7) evaluate, reused when its command is the
same.

    python experiments/fig09_envs_various.py                    # quick preset, starts within +-3, 3 seeds
    python experiments/fig09_envs_various.py --scale paper-cpu  # the `various` preset (+-6), 3 seeds
    python experiments/fig09_envs_various.py --scale paper      # the same, 10 seeds
"""

from __future__ import annotations

import sys

import numpy as np

import fig_common as fc
from fig08_envs_fixed import SCALES as FIG8_SCALES
from fig08_envs_fixed import figure, train_pair

FIGURE = "fig09_envs_various"
SPREAD = {"default": 3, "paper-cpu": 6, "paper": 6, "smoke": 0}  # target start within +-SPREAD (smoke: Fig. 8's run)
SCALES = {k: dict(v, preset="various" if k.startswith("paper") else v["preset"]) for k, v in FIG8_SCALES.items()}


def scenario(scale: str) -> list[str]:
    if scale.startswith("paper") or SPREAD[scale] == 0:  # the various preset's own spread / the fixed scenario
        return []
    return ["--target-spread", str(SPREAD[scale])]


def various_agent(work, scale: str):
    """-> (run directory, target spread): the best of this figure's learners on equal env-steps (final argmax P,
    mean over seeds) at its scale's default seeds and updates, trained here if not there yet."""
    sc = SCALES[scale]
    runs = train_pair(work, "fig09", sc, sc["seeds"], scenario(scale))
    runs.pop("large_upd", None)  # twice the others' env-steps: the agent is the best on equal budgets
    final = {k: np.mean(fc.curve(r)["values"][-1]) for k, r in runs.items()}
    return runs[max(final, key=final.get)], SPREAD[scale]


def main(argv=None) -> int:
    ap = fc.parser(__doc__, "about 10 min on 2 shared CPU cores (2 runs of 3 seeds, ~92 k env-steps each, quick)",
                   SCALES)
    args, sc, t0 = fc.parse(ap, argv, SCALES)
    return figure(args, argv, FIGURE, sc, scenario(args.scale),
                  f"Fig. 9 ({sc['preset']}, target start within +-{SPREAD[args.scale]})", t0,
                  paper="with varying starts, 768 environments learn better than 10")


if __name__ == "__main__":
    sys.exit(main())
