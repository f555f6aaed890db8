"""Data-parallel training (`train --devices N`, agents/sharding.py): the environment batch split over
a device mesh is the same computation as on one device, to float rounding: the first update's
metrics agree to 1e-5 relative (2.8e-6 measured on this tiny config), the next few to 1e-4; over
many updates the difference grows as any change of summation order does (docs/howto/long-runs.md).

Several CPU devices exist only if XLA_FLAGS says so before JAX starts, so the 2-device run is a
child process with --xla_force_host_platform_device_count=2.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from oc_mappo_jax.training import runs
from oc_mappo_jax.cli.main import main

from helpers import TINY_FLAGS

HERE = Path(__file__).parent

CHILD = r"""
import json, sys
sys.path.insert(0, sys.argv[1])
import conftest, jax, numpy as np
from oc_mappo_jax.training import sharding
from oc_mappo_jax.training.loop import train_run
from oc_mappo_jax.training.programs import build_algorithm, initial_state, members
from helpers import tiny_config

out = sys.argv[2]
config = tiny_config(num_updates=4, log_every=2, num_envs=6)
report = {"devices": jax.device_count()}
algo = build_algorithm(config)
keys, hp, _ = members(config, 0, None)
(rs, best), _ = initial_state(algo, np.asarray(keys), hp, sharding.make_mesh(2))
tpm = rs.env_state.tpm  # [members, envs, H, W]: the envs split in two, the parameters whole on both
report["tpm_shards"] = sorted(s.data.shape[1] for s in tpm.addressable_shards)
report["param_shards"] = sorted({s.data.shape == x.shape for x in jax.tree.leaves(best["params"])
                                 for s in x.addressable_shards})
for n in (1, 2):
    report[n] = train_run(config, f"{out}/d{n}", seed=1, progress=False, devices=n)["devices"]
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
def test_two_devices_train_what_one_device_trains(tmp_path):
    env = {**os.environ, "XLA_FLAGS": os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2"}
    proc = subprocess.run([sys.executable, "-c", CHILD, str(HERE), str(tmp_path)], env=env, capture_output=True,
                          text=True, timeout=280)
    assert proc.returncode == 0, proc.stderr[-3000:]
    rep = json.loads(proc.stdout.strip().splitlines()[-1])
    assert rep["devices"] == 2 and rep["1"] == 1 and rep["2"] == 2
    assert rep["tpm_shards"] == [3, 3] and rep["param_shards"] == [True]
    assert "num_envs 5 must be a multiple" in rep["odd_envs"] and "has 2 JAX device" in rep["too_many"]
    one, two = (runs.MetricsLog(tmp_path / f"d{n}" / "metrics.jsonl").read() for n in (1, 2))
    assert [r["update"] for r in one] == [r["update"] for r in two] == [0, 1, 2, 3]
    for a, b in zip(one, two):
        tol = {"rtol": 1e-5, "atol": 1e-8} if a["update"] == 0 else {"rtol": 1e-4, "atol": 1e-5}  # one update: tight
        for k in a:
            if k not in ("wall_s", "env_steps_per_s"):
                np.testing.assert_allclose(b[k], a[k], **tol, err_msg=f"update {a['update']} {k}")
    s1, s2 = (runs.read_json(tmp_path / f"d{n}" / "summary.json") for n in (1, 2))
    for k in ("detection_prob_predicted", "detection_prob_monte_carlo"):
        assert s2[k] == pytest.approx(s1[k], abs=1e-5), k
