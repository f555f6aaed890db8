"""Two processes on this machine, one CPU device each, joined by jax.distributed
(`train --coordinator --num-processes --process-id`): one run over a 2-device mesh that spans the
processes, written by process 0 alone, equal to the 1-process run to float rounding."""

import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from oc_mappo_jax.training import runs
from oc_mappo_jax.cli.main import main

from helpers import TINY_FLAGS

FLAGS = [*TINY_FLAGS, "--num-updates", "2", "--log-every", "1", "--seed", "4"]
# the children compile into the tests' cache (conftest.py), so a second run finds their programs
ENV = {**os.environ, "OC_MAPPO_COMPILE_CACHE": os.environ.get(
    "OC_MAPPO_TEST_CACHE", str(Path(__file__).parent.parent / ".xla-cache-tests"))}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_two_processes_train_one_run_that_process_0_writes(tmp_path):
    out, port = tmp_path / "run", _free_port()
    procs = [subprocess.Popen([sys.executable, "-m", "oc_mappo_jax.cli.main", "train", *FLAGS, "--out", str(out),
                               "--coordinator", f"127.0.0.1:{port}", "--num-processes", "2", "--process-id", str(i)],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV) for i in range(2)]
    try:
        results = [p.communicate(timeout=250) for p in procs]
    finally:
        for p in procs:
            p.kill()
    for p, (_out, err) in zip(procs, results):
        assert p.returncode == 0, err[-3000:]
    assert "detection probability" in results[0][0] and "detection probability" not in results[1][0]  # 0 reports
    assert runs.is_complete(out) and runs.read_json(out / "summary.json")["devices"] == 2
    assert main(["train", *FLAGS, "--out", str(tmp_path / "single")]) == 0
    one = runs.MetricsLog(tmp_path / "single" / "metrics.jsonl").read()
    two = runs.MetricsLog(out / "metrics.jsonl").read()
    assert [r["update"] for r in two] == [0, 1]  # written once, by one process
    for a, b in zip(one, two):
        for k in a:
            if k not in ("wall_s", "env_steps_per_s"):
                np.testing.assert_allclose(b[k], a[k], rtol=1e-4, atol=1e-5, err_msg=k)
    s1, s2 = (runs.read_json(d / "summary.json") for d in (tmp_path / "single", out))
    assert s2["detection_prob_predicted"] == pytest.approx(s1["detection_prob_predicted"], abs=1e-5)
