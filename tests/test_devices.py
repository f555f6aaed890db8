"""Data-parallel training (`train --devices N`, agents/sharding.py): the environment batch split over
a device mesh is the same computation as on one device, to float rounding: the metrics agree as far as
a change of summation order allows (helpers.assert_same_training); over many updates the difference
grows as any change of summation order does (docs/howto/long-runs.md).

Several CPU devices exist only if XLA_FLAGS says so before JAX starts, so the 2-device run is a
child process with --xla_force_host_platform_device_count=2.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from oc_mappo_jax.training import runs
from oc_mappo_jax.cli.main import main

from helpers import RELIABILITY_UPDATES, TINY_FLAGS, assert_same_training, series

HERE = Path(__file__).parent

CHILD = r"""
import json, sys
sys.path.insert(0, sys.argv[1])
import conftest, jax, numpy as np
from oc_mappo_jax.cli.main import build_parser, main
from oc_mappo_jax.cli.train_cmd import config_from_args
from oc_mappo_jax.training import sharding
from oc_mappo_jax.training.loop import train_run
from oc_mappo_jax.training.programs import build_algorithm, initial_state, members
from helpers import RELIABILITY_FLAGS, tiny_config

out = sys.argv[2]
config = config_from_args(build_parser().parse_args(["train", *RELIABILITY_FLAGS, "--out", out]))
report = {"devices": jax.device_count()}
algo = build_algorithm(config)
keys, hp, _ = members(config, 0, None)
(rs, best), _ = initial_state(algo, np.asarray(keys), hp, sharding.make_mesh(2))
tpm = rs.env_state.tpm  # [members, envs, H, W]: the envs split in two, the parameters whole on both
report["tpm_shards"] = sorted(s.data.shape[1] for s in tpm.addressable_shards)
report["param_shards"] = sorted({s.data.shape == x.shape for x in jax.tree.leaves(best["params"])
                                 for s in x.addressable_shards})
report["rc"] = main(["train", *RELIABILITY_FLAGS, "--devices", "2", "--out", f"{out}/d2"])
for name, cfg, n in (("too_many", config, 3), ("odd_envs", tiny_config(num_envs=5), 2)):
    try:
        train_run(cfg, f"{out}/{name}", progress=False, devices=n)
    except ValueError as e:
        report[name] = str(e)
print(json.dumps(report))
"""


def test_devices_beyond_the_machine_are_a_one_line_error(tmp_path, capsys):
    assert main(["train", *TINY_FLAGS, "--devices", "2", "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "--devices 2: this machine has 1 JAX device" in err, err
    assert not (tmp_path / "r").exists()
    with pytest.raises(SystemExit):
        main(["train", *TINY_FLAGS, "--devices", "0", "--out", str(tmp_path / "r")])
    assert "device count >= 1" in capsys.readouterr().err


@pytest.mark.slow
def test_two_devices_train_what_one_device_trains(tmp_path, reliability_run):
    """RELIABILITY_FLAGS over 2 devices against conftest.py's run of them on one."""
    env = {**os.environ, "XLA_FLAGS": os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2"}
    proc = subprocess.run([sys.executable, "-c", CHILD, str(HERE), str(tmp_path)], env=env, capture_output=True,
                          text=True, timeout=280)
    assert proc.returncode == 0, proc.stderr[-3000:]
    rep = json.loads(proc.stdout.strip().splitlines()[-1])
    assert rep["devices"] == 2 and rep["rc"] == 0
    assert rep["tpm_shards"] == [2, 2] and rep["param_shards"] == [True]
    assert "num_envs 5 must be a multiple" in rep["odd_envs"] and "has 2 JAX device" in rep["too_many"]
    s1, s2 = (runs.read_json(d / "summary.json") for d in (reliability_run, tmp_path / "d2"))
    assert (s1["devices"], s2["devices"]) == (1, 2)
    one, two = (runs.MetricsLog(d / "metrics.jsonl").read() for d in (reliability_run, tmp_path / "d2"))
    assert [r["update"] for r in one] == [r["update"] for r in two] == list(range(RELIABILITY_UPDATES))
    assert_same_training(series(two), series(one), "2 devices against 1")
    for k in ("detection_prob_predicted", "detection_prob_monte_carlo"):
        assert s2[k] == pytest.approx(s1[k], abs=1e-5), k
