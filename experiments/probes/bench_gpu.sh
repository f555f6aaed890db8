#!/usr/bin/env bash
# The bench suite at accelerator sizes, for one NVIDIA GPU with jax[cuda] installed:
#   bash experiments/probes/bench_gpu.sh [OUT_DIR]      (default docs/bench_gpu)
# Writes the card's name (device.txt) and one JSON per measurement; docs/performance.md says how
# to read them. Targets on one H100: env alone >= 100 M env-steps/s, training >= 1 M env-steps/s.
# Not run yet: no GPU has been at hand (docs/performance.md says so).
set -euo pipefail
out=${1:-docs/bench_gpu}
mkdir -p "$out"
python - "$out/device.txt" <<'PY'
import sys, jax
d = jax.devices()[0]
if d.platform != "gpu":
    sys.exit(f"bench_gpu.sh: JAX sees {d} ({d.platform}), not a GPU")
open(sys.argv[1], "w").write(f"{d.device_kind}\n")
print(d.device_kind)
PY
for n in 4096 16384 65536; do
  oc-mappo bench env --num-envs "$n" --steps 600 --numpy-budget-s 1 --json "$out/env_$n.json"
done
for n in 1024 4096; do
  oc-mappo bench train --num-envs "$n" --rollout-steps 60 --num-minibatches 8 --no-layers --json "$out/train_$n.json"
done
oc-mappo bench mc --json "$out/mc.json"
