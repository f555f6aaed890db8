"""`oc-mappo render` and `oc-mappo plot`: what they read, what they draw, how they refuse."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from PIL import Image

from oc_mappo_jax.training import runs
from oc_mappo_jax.cli.main import main
from oc_mappo_jax.viz.curves import read_curve
from oc_mappo_jax.env import EnvParams, detection_probability
from oc_mappo_jax.env import rollout as _rollout
from oc_mappo_jax.viz.render import breaches, cumulative_detection, load_plan

TINY = EnvParams(height=8, width=8, num_uavs=2, max_steps=6, target_start=(5, 5), uav_starts=((0, 0), (0, 2)),
                 uav_headings=(1, 1))
rollout = jax.jit(_rollout)
PLAN = np.array([[1, 1], [1, 0], [1, 1], [2, 1], [1, 1], [0, 2]], np.int32)


@pytest.fixture
def plan_dir(tmp_path):
    runs.write_plan(tmp_path, TINY, PLAN, 0.5)
    return tmp_path


def test_render_writes_one_frame_per_step(plan_dir, capsys):
    assert main(["render", str(plan_dir), "--dpi", "40"]) == 0
    gif = Image.open(plan_dir / "episode.gif")
    assert gif.n_frames == TINY.max_steps + 1
    frames = []
    for i in range(gif.n_frames):
        gif.seek(i)
        frames.append(np.asarray(gif.convert("RGB"), np.int16))
    assert frames[0].shape == (168, 360, 3)  # 9 x 4.2 inches at 40 dpi
    assert all(np.abs(a - b).sum() > 0 for a, b in zip(frames, frames[1:]))  # every step changes the picture
    p = float(detection_probability(rollout(TINY, jnp.asarray(PLAN))))
    assert f"predicted P = {p:.3f}" in capsys.readouterr().out
    assert main(["render", str(plan_dir)]) == 2  # no overwriting without --force
    assert main(["render", str(plan_dir), "--force", "--fps", "10", "--dpi", "30"]) == 0


def test_render_one_step_as_png(plan_dir):
    out = plan_dir / "t3.png"
    assert main(["render", str(plan_dir / "plan.json"), "--out", str(out), "--frame", "3", "--dpi", "50"]) == 0
    assert Image.open(out).size == (450, 210)
    assert main(["render", str(plan_dir), "--out", str(plan_dir / "x.png"), "--frame", "7"]) == 2
    assert main(["render", str(plan_dir), "--out", str(plan_dir / "x.mp4")]) == 2


def test_render_a_line_of_plans_jsonl(plan_dir, capsys):
    other = {"scenario": TINY.replace(target_start=(2, 6)).to_dict(), "actions": PLAN[::-1].tolist(),
             "detection_prob_predicted": 0.1}
    first = json.loads((plan_dir / "plan.json").read_text())
    (plan_dir / "plans.jsonl").write_text(json.dumps(first) + "\n" + json.dumps(other) + "\n")
    params, actions, _, _ = load_plan(plan_dir, 1)
    assert tuple(params.target_start) == (2, 6)
    np.testing.assert_array_equal(actions, PLAN[::-1])
    assert main(["render", str(plan_dir), "--index", "1", "--out", str(plan_dir / "one.png")]) == 0
    assert main(["render", str(plan_dir), "--index", "2"]) == 2
    assert "holds plans 0..1, got 2" in capsys.readouterr().err


def test_render_refuses_what_is_not_a_plan(tmp_path, capsys):
    assert main(["render", str(tmp_path)]) == 2
    assert "has no plan.json" in capsys.readouterr().err
    (tmp_path / "plan.json").write_text(json.dumps({"scenario": TINY.to_dict(), "actions": [[1, 1, 1]]}))
    with pytest.raises(ValueError, match=r"actions must be \[T\]\[2\]"):
        load_plan(tmp_path)
    (tmp_path / "plan.json").write_text("{}")
    with pytest.raises(ValueError, match="not a plan.json"):
        load_plan(tmp_path)


def test_breaches_and_cumulative_detection():
    pos = np.array([[[0, 0], [0, 2]], [[1, 1], [1, 2]], [[5, 5], [1, 1]]])
    assert breaches(pos, 2) == [[], [(0, 1)], []]
    traj = rollout(TINY, jnp.asarray(PLAN))
    curve = cumulative_detection(traj.up)
    assert curve[0] == 0.0 and np.all(np.diff(curve) >= -1e-12)
    assert curve[-1] == pytest.approx(float(detection_probability(traj)), abs=1e-6)


def _fake_run(path, seeds, start):
    path.mkdir()
    log = runs.MetricsLog(path / "metrics.jsonl")
    for u in range(6):
        rec = {"update": u, "env_steps": (u + 1) * 100, "wall_s": 2.0 + u,
               "detection_prob_predicted": [start + 0.05 * u + 0.01 * s for s in range(seeds)]}
        if u % 2 == 1:
            rec["eval_detection_prob_predicted"] = [start + 0.1 * u + 0.02 * s for s in range(seeds)]
        log.write(rec)
    return path


def test_plot_overlays_runs_with_their_seed_spread(tmp_path, capsys):
    a, b = _fake_run(tmp_path / "a", 3, 0.2), _fake_run(tmp_path / "b", 1, 0.1)
    c = read_curve(a)
    assert c["metric"] == "eval_detection_prob_predicted" and c["values"].shape == (3, 3)
    np.testing.assert_allclose(c["env_steps"], [200, 400, 600])
    assert read_curve(a, "detection_prob_predicted")["values"].shape == (6, 3)
    out = tmp_path / "curves.png"
    assert main(["plot", str(a), str(b), "--out", str(out), "--reference", "0.92", "--reference-label", "greedy",
                 "--label", "three seeds", "--label", "one seed"]) == 0
    img = np.asarray(Image.open(out).convert("RGB"))
    assert img.shape[:2] == (342, 900)
    printed = capsys.readouterr().out
    assert "eval_detection_prob_predicted at 600 env-steps = 0.720 (seeds 0.700..0.740)" in printed
    assert main(["plot", str(a)]) == 0 and (a / "curves.png").is_file()


def test_plot_refuses_bad_input(tmp_path, capsys):
    a = _fake_run(tmp_path / "a", 2, 0.2)
    assert main(["plot", str(a), str(a)]) == 2  # several runs need --out
    assert main(["plot", str(tmp_path / "nope"), "--out", str(tmp_path / "x.png")]) == 2
    assert main(["plot", str(a), "--metric", "entropy", "--out", str(tmp_path / "x.png")]) == 2
    assert "no entropy" in capsys.readouterr().err
    ga = tmp_path / "ga"
    ga.mkdir()
    runs.MetricsLog(ga / "metrics.jsonl").write({"generation": 1, "best_fitness": 3.0, "env_steps": 10})
    assert main(["plot", str(ga), "--out", str(tmp_path / "y.png")]) == 2
