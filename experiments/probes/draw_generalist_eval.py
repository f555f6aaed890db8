"""Draw the generalist preset's evaluation set: 256 scenarios from its scenario space, seed 2024,
by the trainer's own sampler (scenarios.draw_scenarios), into oc_mappo_jax/data/generalist_eval.json
(the set `train` and `eval --run` score a generalist run on; tests/test_scenario_space.py checks
the file is what this draws).

    python experiments/probes/draw_generalist_eval.py
"""

import argparse
import json
from pathlib import Path

from oc_mappo_jax.env import get_preset
from oc_mappo_jax.scenarios import draw_scenarios

NUM, SEED = 256, 2024
OUT = Path(__file__).resolve().parents[2] / "oc_mappo_jax" / "data" / "generalist_eval.json"


def main(argv=None) -> int:
    argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter).parse_args(argv)
    preset = get_preset("generalist")
    entries = draw_scenarios(preset.env, preset.space, NUM, SEED)
    OUT.write_text("[\n" + ",\n".join(json.dumps(e) for e in entries) + "\n]\n")
    print(f"{len(entries)} scenarios -> {OUT}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
