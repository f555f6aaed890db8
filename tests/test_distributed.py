"""Two processes on this machine, one CPU device each, joined by jax.distributed
(`train --coordinator --num-processes --process-id`): one run over a 2-device mesh that spans the
processes, written by process 0 alone, equal to the 1-process run of the same flags (conftest.py's
reliability_run) to float rounding."""

import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from oc_mappo_jax.training import runs

from helpers import RELIABILITY_FLAGS as FLAGS, RELIABILITY_UPDATES, assert_same_training, series

# the children compile into the tests' cache (conftest.py), so a second run finds their programs
ENV = {**os.environ, "OC_MAPPO_COMPILE_CACHE": os.environ.get(
    "OC_MAPPO_TEST_CACHE", str(Path(__file__).parent.parent / ".xla-cache-tests"))}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_two_processes_train_one_run_that_process_0_writes(tmp_path, reliability_run):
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
    one = runs.MetricsLog(reliability_run / "metrics.jsonl").read()
    two = runs.MetricsLog(out / "metrics.jsonl").read()
    assert [r["update"] for r in two] == list(range(RELIABILITY_UPDATES))  # written once, by one process
    assert_same_training(series(two), series(one), "2 processes against 1")
    s1, s2 = (runs.read_json(d / "summary.json") for d in (reliability_run, out))
    assert s2["detection_prob_predicted"] == pytest.approx(s1["detection_prob_predicted"], abs=1e-5)
