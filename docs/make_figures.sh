#!/usr/bin/env bash
# Makes the pictures under docs/img from a quick-preset run (a few minutes on 2 CPU cores):
#   bash docs/make_figures.sh [WORK_DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
work=${1:-$(mktemp -d)}
oc-mappo train --preset quick --num-seeds 5 --no-progress --out "$work/quick"
oc-mappo eval --policy greedy --preset quick --num-episodes 1 --out "$work/greedy"
oc-mappo eval --policy beam --beam-width 64 --preset quick --out "$work/beam"
p_of() { python -c "import json, sys; print(round(json.load(open(sys.argv[1]))['detection_prob_predicted'], 3))" "$1"; }
greedy=$(p_of "$work/greedy/summary.json")
beam=$(p_of "$work/beam/summary.json")
oc-mappo render "$work/quick" --out docs/img/quick_episode.gif --dpi 64 --force \
  --title "OC-MAPPO on the quick preset (argmax policy of seed 0)"
oc-mappo render "$work/quick" --out docs/img/quick_episode_last.png --force \
  --title "OC-MAPPO on the quick preset (argmax policy of seed 0)"
oc-mappo plot "$work/quick" --label "OC-MAPPO, quick preset" --reference "$greedy" \
  --reference-label "greedy 3-step lookahead" --reference "$beam" --reference-label "beam search, width 64" --out docs/img/quick_curves.png --force
python - <<'PY'
from PIL import Image

from oc_mappo_jax.adapters.pettingzoo import parallel_env

env = parallel_env("paper", render_mode="rgb_array")
obs, infos = env.reset(seed=0)
for _ in range(30):
    obs, rewards, terminations, truncations, infos = env.step(
        {a: env.action_space(a).sample(infos[a]["action_mask"]) for a in env.agents})
Image.fromarray(env.render()).save("docs/img/pettingzoo_frame.png")
print("wrote docs/img/pettingzoo_frame.png")
PY
echo "figures from $work"
