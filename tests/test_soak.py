"""A bounded soak (issue 10, item 7): train, resume-load and evaluate again and again in one
process, and count what is left behind after each round: threads (Orbax's async savers),
open files (checkpoint managers, metrics logs), live device arrays. Resident memory is not
asserted (allocator and pytest noise); what is asserted is that a config's compiled programs are
freed once it is no longer kept (docs/howto/long-runs.md has the measured MB per run)."""

import gc
import threading
import weakref

import jax
import psutil
import pytest

from oc_mappo_jax.training import loop as experiment, programs

from helpers import tiny_config

ROUNDS = 3


def _let_finishing_threads_end(before: set, wait_s: float = 10.0) -> None:
    """Give threads started since `before` (an async save finishing, the test runner's own timer
    threads) up to wait_s to end: a thread still alive after that is one left behind."""
    for t in set(threading.enumerate()) - before:
        t.join(timeout=wait_s)


@pytest.fixture(scope="module")
def rounds(tmp_path_factory):
    proc = psutil.Process()
    config = tiny_config(num_updates=2, log_every=1, eval_envs=2, eval_walks=10)
    seen = []
    before = set(threading.enumerate())
    for i in range(ROUNDS):
        out = tmp_path_factory.mktemp("soak") / "run"
        experiment.train_run(config, out, seed=i, progress=False)
        loaded = experiment.load_run(out)  # what `eval --run` and `--resume` read
        del loaded
        gc.collect()
        _let_finishing_threads_end(before)
        seen.append({"threads": threading.active_count(), "fds": proc.num_fds(),
                     "arrays": len(jax.live_arrays()), "rss_mb": proc.memory_info().rss / 2**20})
    return seen


@pytest.mark.slow
def test_repeated_runs_leave_no_threads_open_files_or_device_arrays_behind(rounds):
    first = rounds[1]  # after one round of warm-up (imports, first compiles)
    for r in rounds[2:]:
        assert r["threads"] <= first["threads"], rounds
        assert r["fds"] <= first["fds"], rounds
        assert r["arrays"] <= first["arrays"], rounds


@pytest.mark.slow
def test_a_config_no_longer_kept_frees_its_compiled_evaluators(tmp_path):
    """train_run keeps the programs of its latest configs only: once a config drops out, its
    policy maker, and with it the evaluators compiled for it, must be garbage, not held by a
    module-level cache (each trained network's evaluator kept ~30-50 MB before)."""
    from oc_mappo_jax import evaluate

    shared_before = evaluate._evaluate._cache_size()
    config = tiny_config(num_updates=1, log_every=1, eval_envs=2, eval_walks=10)
    experiment.train_run(config, tmp_path / "run", seed=0, progress=False)
    gone = weakref.ref(programs.PROGRAMS.latest().algo.make_policy)
    own = gone().evaluate._cache_size()  # (no assert holds the maker: pytest keeps its operands)
    assert own >= 1  # the report compiled its evaluator on the maker
    assert evaluate._evaluate._cache_size() == shared_before  # ... and not in the shared jit
    for i in range(programs.PROGRAMS.keep):  # other configs push it out (building, not training)
        other = tiny_config(num_updates=1, ent_coef=0.001 * (i + 1))
        programs.PROGRAMS.get(other, programs.build_algorithm(other), 1)
    gc.collect()
    assert gone() is None, [type(r) for r in gc.get_referrers(gone())]
