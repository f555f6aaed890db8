"""Bad input, fuzzed (issue 10): configs, command lines, checkpoints and run directories.

Whatever hypothesis draws, the answer is a valid config or a one-line ValueError naming the
problem (a clean exit 2 from the CLI), never another exception, and never a run directory that
looks complete (summary.json) when the run is not.
"""

import errno
import math
import shutil
from unittest import mock

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from oc_mappo_jax.training import loop as experiment, runs
from oc_mappo_jax.agents.config import TrainConfig
from oc_mappo_jax.training.checkpoint import Checkpoints
from oc_mappo_jax.cli.main import main

from helpers import TINY_FLAGS
from helpers import tiny_config

FAST = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
SLOW = settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])

junk = st.one_of(
    st.none(), st.booleans(), st.integers(-10**6, 10**6), st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8), st.lists(st.integers(-3, 40), max_size=4), st.dictionaries(st.text(max_size=4),
                                                                                      st.integers(), max_size=2))


def one_line_error(e: BaseException) -> str:
    text = str(e)
    assert text and "\n" not in text, repr(text)
    return text


@FAST
@given(data=st.data())
def test_train_config_from_any_dict_is_a_config_or_a_one_line_error(data):
    d = tiny_config().to_dict()
    fields = sorted(d) + sorted(d["env"])
    for name in data.draw(st.lists(st.sampled_from(fields), min_size=1, max_size=3, unique=True)):
        if name not in d and not isinstance(d["env"], dict):
            continue  # "env" itself was drawn first and is junk now
        (d if name in d else d["env"])[name] = data.draw(junk)
    if data.draw(st.booleans()):
        d[data.draw(st.text(min_size=1, max_size=6))] = data.draw(junk)
    try:
        config = TrainConfig.from_dict(d)
    except ValueError as e:
        assert one_line_error(e).startswith(("TrainConfig", "EnvParams")), str(e)
        return
    assert TrainConfig.from_dict(config.to_dict()) == config  # what it accepted round-trips
    for f in ("gamma", "gae_lambda", "clip_eps", "actor_lr", "critic_lr", "vf_coef", "ent_coef"):
        assert isinstance(getattr(config, f), (int, float)) and math.isfinite(getattr(config, f)), f


FLAG_VALUES = st.one_of(st.sampled_from(["0", "-1", "1", "2", "7", "1e9", "nan", "inf", "-inf", "x", "", "1,2",
                                         "0,0;0,2", "true", "maybe", "all", "3.5", "65536"]), st.text(max_size=5))
TRAIN_FLAGS = ["--num-envs", "--rollout-steps", "--num-updates", "--num-minibatches", "--gamma", "--gae-lambda",
               "--clip-eps", "--actor-lr", "--ent-coef", "--max-grad-norm", "--target-kl", "--hidden",
               "--conv-features", "--conv-patches", "--ego-radius", "--critic-input", "--ratio", "--algo",
               "--anneal-lr", "--log-every", "--eval-envs", "--num-seeds", "--height", "--width", "--p-detect",
               "--sensor-radius", "--max-steps", "--target-start", "--target-spread", "--uav-starts",
               "--uav-headings", "--boundary", "--devices", "--num-processes", "--process-id", "--seed"]


class Accepted(Exception):
    pass


@FAST
@given(flags=st.lists(st.tuples(st.sampled_from(TRAIN_FLAGS), FLAG_VALUES), min_size=1, max_size=4))
def test_train_command_line_is_accepted_or_a_clean_exit_2(tmp_path_factory, capsys, flags):
    out = tmp_path_factory.mktemp("cli") / "run"
    argv = ["train", *TINY_FLAGS, *[x for f, v in flags for x in (f, v)], "--out", str(out)]

    def accepted(config, *a, **k):  # a config that validated: training itself is tested elsewhere
        assert isinstance(config, TrainConfig)
        raise Accepted

    with mock.patch.object(experiment, "train_run", accepted):
        try:
            rc = main(argv)
        except SystemExit as e:  # argparse: usage and one error line
            rc = e.code
        except Accepted:
            return
    err = capsys.readouterr().err
    assert rc == 2 and "Traceback" not in err, err
    assert err.strip().splitlines()[-1].startswith("oc-mappo train: error: "), err
    assert not out.exists()  # nothing created for a command that was refused


def test_out_that_is_a_file_or_unwritable_and_a_full_disk_are_one_line_errors(tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("x")
    for out in (afile, afile / "run"):
        assert main(["train", *TINY_FLAGS, "--out", str(out)]) == 2
        err = capsys.readouterr().err.strip()
        assert "\n" not in err and str(out) in err and ("not a directory" in err or "is a file" in err), err
    # a folder it may not write (simulated: the tests may run as root, whom permissions do not stop)
    denied = OSError(errno.EACCES, "Permission denied")
    with mock.patch("pathlib.Path.mkdir", side_effect=denied):
        assert main(["train", *TINY_FLAGS, "--out", str(tmp_path / "ro" / "run")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "cannot write there (Permission denied)" in err, err
    # a disk that fills up during the run: the run stops with one line, unfinished, and resumes
    out = tmp_path / "full"
    real = runs.MetricsLog.write
    calls = []

    def write(self, record):
        calls.append(record["update"])
        if len(calls) == 2:
            raise OSError(errno.ENOSPC, "No space left on device", str(self.path))
        real(self, record)

    with mock.patch.object(runs.MetricsLog, "write", write):
        assert main(["train", *TINY_FLAGS, "--num-updates", "2", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.endswith(f"disk full while writing metrics.jsonl in {out}: free space, then "
                                            f"`oc-mappo train --resume {out}` continues from update 1 (inside a "
                                            "sweep: rerun the sweep with --resume)"), err
    assert not runs.is_complete(out)
    assert main(["train", "--resume", str(out), "--no-progress"]) == 0
    assert [r["update"] for r in runs.MetricsLog(out / "metrics.jsonl").read()] == [0, 1]


@pytest.fixture(scope="module")
def stopped_run(tmp_path_factory):
    """A run stopped after its first checkpoint, and the tree its checkpoint restores into."""
    out = tmp_path_factory.mktemp("ckpt") / "run"
    experiment.train_run(tiny_config(num_updates=2, log_every=1), out, progress=False, stop_after=1)
    _, _, state, _ = experiment.load_run(out)
    return out, state


def _files(run):
    return sorted(p for p in (run / "checkpoints").rglob("*") if p.is_file())


@SLOW
@given(data=st.data())
def test_a_damaged_checkpoint_is_restored_whole_or_refused_in_one_line(tmp_path_factory, stopped_run, data):
    pristine, state = stopped_run
    run = tmp_path_factory.mktemp("damaged") / "run"
    shutil.copytree(pristine, run)
    files = _files(run)
    victim = data.draw(st.sampled_from(files), label="file")
    size = victim.stat().st_size
    how = data.draw(st.sampled_from(["truncate", "garbage", "delete", "empty"]), label="damage")
    if how == "truncate":
        with open(victim, "r+b") as f:
            f.truncate(data.draw(st.integers(0, max(size - 1, 0))))
    elif how == "garbage":
        at = data.draw(st.integers(0, max(size - 1, 0)))
        with open(victim, "r+b") as f:
            f.seek(at)
            f.write(data.draw(st.binary(min_size=1, max_size=64)))
    elif how == "delete":
        victim.unlink()
    else:
        victim.write_bytes(b"")
    ckpt = Checkpoints(run / "checkpoints")
    try:
        got, _meta = ckpt.restore(state)
    except ValueError as e:
        assert one_line_error(e).startswith(f"checkpoint {run / 'checkpoints'}")
        return
    finally:
        ckpt.close()
    # read back without complaint: then it is the saved state, every leaf of it
    same = [np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True)
            for a, b in zip(_leaves(got), _leaves(state))]
    assert all(same), f"{how} {victim.relative_to(run)} restored a different state without an error"


def test_the_digest_sees_any_single_bit_of_any_leaf():
    import jax
    import jax.numpy as jnp

    from oc_mappo_jax.training.checkpoint import digest

    tree = {"w": jnp.linspace(-1.0, 1.0, 40, dtype=jnp.float32).reshape(5, 8), "n": jnp.arange(7, dtype=jnp.int32),
            "mask": jnp.array([True, False, True]), "key": jax.random.key(3), "small": jnp.ones(4, jnp.int8)}
    base = np.asarray(digest(tree))
    assert base.shape == (len(jax.tree.leaves(tree)),) and base.dtype == np.uint32
    # the host's figures are the devices' (a run saved by several processes is read back by one)
    wide = {**tree, "d": jnp.arange(5, dtype=jnp.float32) * 1e30, "h": jnp.arange(3, dtype=jnp.int16) - 2,
            "host": np.arange(4, dtype=np.int64) - 9}
    np.testing.assert_array_equal(digest(wide), digest(wide, on_devices=True))
    rng = np.random.default_rng(0)
    for name in ("w", "n", "small"):
        x = np.asarray(tree[name]).copy()
        flat = x.view(np.uint8).reshape(-1)
        for _ in range(20):
            i, bit = rng.integers(flat.size), rng.integers(8)
            flipped = flat.copy()
            flipped[i] ^= np.uint8(1 << bit)
            changed = {**tree, name: jnp.asarray(flipped.view(x.dtype).reshape(x.shape))}
            assert not np.array_equal(np.asarray(digest(changed)), base), (name, i, bit)
    assert not np.array_equal(np.asarray(digest({**tree, "mask": jnp.array([True, True, True])})), base)
    assert not np.array_equal(np.asarray(digest({**tree, "key": jax.random.key(4)})), base)


def test_a_checkpoint_whose_content_is_not_what_was_saved_is_refused(tmp_path, stopped_run):
    """What a data byte changed inside TensorStore's compressed chunks can do (read back without an
    error, as different values): the content's digest no longer matches the saved one."""
    import json

    pristine, state = stopped_run
    run = tmp_path / "run"
    shutil.copytree(pristine, run)
    meta = next((run / "checkpoints").glob("*/meta/metadata"))
    d = json.loads(meta.read_text())
    d["digest"][0] = (d["digest"][0] + 1) % 2**32
    meta.write_text(json.dumps(d))
    ckpt = Checkpoints(run / "checkpoints")
    try:
        with pytest.raises(ValueError) as e:
            ckpt.restore(state)
    finally:
        ckpt.close()
    assert one_line_error(e.value).startswith(f"checkpoint {run / 'checkpoints'}") and "content differs" in str(e.value)
    ckpt = Checkpoints(pristine / "checkpoints")
    try:
        got, _ = ckpt.restore(state)  # the untouched copy restores
    finally:
        ckpt.close()
    assert all(np.array_equal(np.asarray(a), np.asarray(b)) for a, b in zip(_leaves(got), _leaves(state)))


def _leaves(tree):
    import jax

    return jax.tree.leaves(tree)


def test_resume_from_a_foreign_checkpoint_directory_is_a_one_line_error(tmp_path, stopped_run, capsys):
    pristine, _ = stopped_run
    run = tmp_path / "run"
    shutil.copytree(pristine, run)
    step = next((run / "checkpoints").iterdir())
    shutil.rmtree(step)
    step.mkdir()
    (step / "model.pt").write_bytes(b"\x80\x04not an orbax checkpoint")  # someone else's files under a step
    assert main(["train", "--resume", str(run), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "checkpoint" in err, err
    assert not runs.is_complete(run)


def test_truncated_data_files_are_one_line_naming_tensorstores_error_and_nothing_at_exit(tmp_path, stopped_run):
    """`eval --run` on a step whose data files were cut short: the whole of stderr is one line, with
    TensorStore's own reason (not Orbax's repr of the array spec), and no pages of "Exception
    ignored in <coroutine>" when the process exits."""
    import subprocess
    import sys

    pristine, _ = stopped_run
    run = tmp_path / "run"
    shutil.copytree(pristine, run)
    for f in (run / "checkpoints").glob("*/state/ocdbt.process_0/d/*"):
        f.write_bytes(f.read_bytes()[:20])
    r = subprocess.run([sys.executable, "-m", "oc_mappo_jax.cli.main", "eval", "--run", str(run),
                        "--out", str(tmp_path / "ev")], capture_output=True, text=True, timeout=240)
    assert r.returncode == 2, r.stderr[-2000:]
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr[-3000:]
    assert "cannot be read back" in lines[0] and "Error reading" in lines[0]
    assert "TensorStore details" not in lines[0]
    assert not (tmp_path / "ev").exists()
