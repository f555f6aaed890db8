"""Expert iteration (`oc-mappo improve`) on the tiny run: the student learns its teacher's labels,
a resumed run ends bit for bit where an uninterrupted one does, the output is a run that
load_policy and `eval --run` read, and bad input is one line."""

import dataclasses
import json
import shutil
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from oc_mappo_jax import load_policy
from oc_mappo_jax.agents.distill import (TEACHERS, ImproveConfig, agreement, imitation_loss, soft_imitation_loss,
                                         soft_targets)
from oc_mappo_jax.cli.main import main
from oc_mappo_jax.env import get_preset, reset
from oc_mappo_jax.evaluate import evaluate_policy
from oc_mappo_jax.training import runs
from oc_mappo_jax.planners.lookahead import BY_AGENT
from oc_mappo_jax.scenarios import default_scenarios
from oc_mappo_jax.training.improve import (improve_run, make_validation, undo, validation_draws,
                                           validation_scenarios)
from oc_mappo_jax.training.loop import load_run

from helpers import built_once, error_line, records

# one program shape for every run of this file (the compiled round is kept between them); a DAgger
# mix, and the critic regressed too, so every part of a round runs; hard labels (the default's soft
# targets are held to their definition below, and min_gain needs hard ones)
SETTINGS = ["--episodes", "8", "--epochs", "4", "--minibatches", "2", "--lr", "0.003", "--seed", "1", "--beta", "0.5",
            "--critic-coef", "0.5", "--max-grad-norm", "0.5", "--tau", "0", "--anchor", "0"]
IC = ImproveConfig(rounds=3, episodes=8, epochs=4, minibatches=2, lr=0.003, seed=1, beta=0.5, critic_coef=0.5,
                   max_grad_norm=0.5, tau=0.0, anchor=0.0)


@pytest.fixture(scope="module")
def trained(two_seed_run):
    """conftest.py's tiny two-seed run, shared with test_eval_scenarios and test_experiment (read only)."""
    return two_seed_run


@pytest.fixture(scope="module")
def improved(trained, tmp_path_factory):
    """Three rounds on the tiny run, made once for every xdist worker (read only)."""
    def build(d):
        assert main(["improve", "--run", str(trained), "--out", str(d / "imp"), "--rounds", "3", *SETTINGS,
                     "--no-progress"]) == 0

    return built_once(tmp_path_factory, "improved", build) / "imp"


def test_distill_loss_is_the_per_uav_cross_entropy():
    logits = np.log(np.array([[[0.5, 0.25, 0.25], [0.1, 0.8, 0.1]]], np.float32))  # [1, U=2, 3]
    labels = np.array([[0, 1]])
    loss, aux = imitation_loss(lambda p, s: jnp.asarray(logits)[s], None, np.array([0]), labels)
    assert float(loss) == pytest.approx(-(np.log(0.5) + np.log(0.8)) / 2, rel=1e-5)
    assert float(aux["agreement"]) == 1.0 and int(aux["masked_labels"]) == 0
    masked = logits.copy()
    masked[0, 1, 2] = -1e9  # UAV 1's action 2 unavailable: a label of it is left out, not infinite
    loss, aux = imitation_loss(lambda p, s: jnp.asarray(masked)[s], None, np.array([0]), np.array([[0, 2]]))
    assert float(loss) == pytest.approx(-np.log(0.5), rel=1e-5) and int(aux["masked_labels"]) == 1
    a = agreement(np.array([[0, 1], [2, 1], [0, 0]]), np.array([[0, 1], [0, 1], [0, 1]]))
    assert float(a["agreement"]) == pytest.approx(1 / 3)
    np.testing.assert_allclose(np.asarray(a["agreement_per_uav"]), [2 / 3, 2 / 3])
    assert TEACHERS == ("end", BY_AGENT)  # the flag's names are the lookahead's


def test_soft_targets_weigh_the_teachers_scores_and_the_anchor_the_student():
    values = np.array([[[1.0, 0.0, 0.0], [0.0, 0.0, 2.0]]])  # [1, U=2, 3]: the teacher's per-UAV scores
    probs = np.array([[[0.2, 0.3, 0.5], [0.6, 0.4, 1.0]]])
    logits = np.log(probs)
    logits[0, 1, 2] = -1e9  # UAV 1's action 2 unavailable: no target mass on it, whatever its score
    t = np.asarray(soft_targets(values, logits, 0.5, 0.0))
    np.testing.assert_allclose(t[0, 0], np.exp([2, 0, 0]) / np.exp([2, 0, 0]).sum(), rtol=1e-6)
    np.testing.assert_allclose(t[0, 1], [0.5, 0.5, 0.0], atol=1e-7)
    np.testing.assert_allclose(np.asarray(soft_targets(values, logits, 1e-3, 0.0))[0, 0], [1, 0, 0], atol=1e-6)
    # anchored, equal scores: the student's own distribution; a gain pulls it the gain's way
    flat = np.asarray(soft_targets(np.zeros_like(values), logits, 0.3, 1.0))
    np.testing.assert_allclose(flat[0], [[0.2, 0.3, 0.5], [0.6, 0.4, 0.0]], rtol=1e-5, atol=1e-7)
    pulled = np.asarray(soft_targets(values, logits, 1.0, 1.0))
    np.testing.assert_allclose(pulled[0, 0], probs[0, 0] * np.exp([1, 0, 0]) / (probs[0, 0] * np.exp([1, 0, 0])).sum(),
                               rtol=1e-5)
    # one-hot targets: the hard labels' cross-entropy
    fn = lambda p, s: jnp.asarray(logits)[s]  # noqa: E731
    hard, _ = imitation_loss(fn, None, np.array([0]), np.array([[2, 0]]))
    soft, _ = soft_imitation_loss(fn, None, np.array([0]), jax.nn.one_hot(np.array([[2, 0]]), 3))
    assert float(soft) == pytest.approx(float(hard), rel=1e-6)


def test_a_worse_round_is_undone(trained, improved):
    """`undo` sets the members it names back to their state before the round, and a run's records
    hold to it: a round is undone exactly where its student scores below the kept one, the kept
    P never falls, and the run ends on the kept student."""
    _, _, (rs, _), _ = load_run(trained)
    after = rs.replace(params=jax.tree.map(lambda x: x + 1, rs.params), opt=jax.tree.map(lambda x: x + 1, rs.opt),
                       key=jax.vmap(lambda k: jax.random.split(k)[0])(rs.key))
    back = undo(rs, after, np.array([True, False]))
    for x, b, a in zip(*(jax.tree.leaves((s.params, s.opt)) for s in (rs, back, after))):
        np.testing.assert_array_equal(np.asarray(b)[0], np.asarray(x)[0])
        np.testing.assert_array_equal(np.asarray(b)[1], np.asarray(a)[1])
    np.testing.assert_array_equal(np.asarray(back.key), np.asarray(after.key))
    recs = runs.MetricsLog(improved / "metrics.jsonl").read()
    kept = np.asarray(recs[0]["valid_student_p"])
    for r in recs[1:]:
        p = np.asarray(r["valid_student_p"])
        np.testing.assert_array_equal(r["undone"], p < kept)
        kept = np.where(p < kept, kept, p)
        np.testing.assert_allclose(r["kept_student_p"], kept, rtol=1e-6)
    summary = runs.read_json(improved / "summary.json")
    np.testing.assert_allclose(summary["improve"]["valid_student_p"], kept, rtol=1e-6)
    for member in summary["per_seed"]:  # the last student is the best: the same policy, the same P
        assert member["detection_prob_predicted"] == pytest.approx(member["best"]["detection_prob_predicted"], abs=1e-6)


def test_the_student_learns_the_teacher(improved):
    recs = runs.MetricsLog(improved / "metrics.jsonl").read()
    assert [r["round"] for r in recs] == [0, 1, 2, 3]
    for r in recs:  # every round, every member: the validation figures
        assert len(r["valid_student_p"]) == len(r["valid_teacher_p"]) == 2
        assert all(0 <= a <= 1 for a in r["valid_agreement"]) and np.shape(r["valid_agreement_per_uav"]) == (2, 2)
        # the teacher is the rollout over that student: never below it
        assert all(t >= s - 1e-5 for s, t in zip(r["valid_student_p"], r["valid_teacher_p"]))
        assert r["round_wall_s"] > 0
    for r in recs[1:]:
        loss = np.asarray(r["train_loss"])  # [members, epochs]
        assert loss.shape == (2, 4) and np.all(loss[:, -1] < loss[:, 0])  # the loss falls within the round
        assert np.all(np.asarray(r["train_loss_after"]) < loss[:, 0])
        assert np.all(np.asarray(r["train_agreement_after"]) > np.asarray(r["train_agreement_before"]))
        assert np.all(np.asarray(r["relabelled"]) == 0)  # min_gain 0: every target is the teacher's
        # so the targets move the student to the teacher wherever they disagree
        np.testing.assert_allclose(r["targets_take_teacher"], 1 - np.asarray(r["train_agreement_before"]), atol=1e-6)
    # over rounds, the student agrees more with its teacher on the states it flies
    first, last = (np.mean(recs[k]["train_agreement_before"]) for k in (1, -1))
    assert last > first
    critic = np.asarray([r["critic_loss"] for r in recs[1:]])  # [rounds, members, epochs]
    assert np.all(critic > 0) and np.all(critic[:, :, -1] < critic[:, :, 0])  # the critic learns the returns
    saved = runs.read_json(improved / "config.json")
    assert saved["improve"]["rounds"] == 3 and saved["improve"]["beta"] == 0.5
    # train + improve: the source run's own training time, then this run's, round by round
    trained_s = runs.MetricsLog(Path(saved["improved_from"]["run"]) / "metrics.jsonl").read()[-1]["wall_s"]
    assert saved["improved_from"]["training_wall_s"] == pytest.approx(trained_s)
    for r in recs:
        assert r["with_training_wall_s"] == pytest.approx(trained_s + r["wall_s"])
    assert "no validation set" in saved["validation"]["source"]


def test_min_gain_keeps_the_students_own_action_where_the_teacher_gains_less(trained, tmp_path):
    """With a gain no rollout reaches, every state's target is the student's own argmax: the states
    relabelled are exactly those where the teacher chose otherwise."""
    ic = dataclasses.replace(IC, rounds=1, min_gain=1e9)
    improve_run(trained, tmp_path / "g", ic, progress=False)
    r = runs.MetricsLog(tmp_path / "g" / "metrics.jsonl").read()[-1]
    relabelled, before = np.asarray(r["relabelled"]), np.asarray(r["train_agreement_before"])
    assert np.all(relabelled > 0)
    np.testing.assert_allclose(relabelled, 1 - before, atol=1e-6)
    assert np.all(np.asarray(r["targets_take_teacher"]) == 0)  # nowhere the teacher's, where the student differs


def test_the_student_can_start_from_the_runs_best(trained, tmp_path):
    """--checkpoint best: the student is the source run's best actor (the critic its last one's)."""
    assert improve_run(trained, tmp_path / "b", dataclasses.replace(IC, checkpoint="best"), progress=False,
                       stop_after=0) == {}
    _, _, (rs, _), _ = load_run(tmp_path / "b")
    _, _, (last, best), _ = load_run(trained)
    same = lambda a, b: all(np.array_equal(x, y) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)))  # noqa: E731
    assert not same(best["params"], last.params.actor)  # the fixture's best is an earlier update
    assert same(rs.params.actor, best["params"]) and same(rs.params.critic, last.params.critic)
    assert runs.read_json(tmp_path / "b" / "config.json")["improve"]["checkpoint"] == "best"


def test_resume_is_bit_for_bit(trained, improved, tmp_path):
    out = tmp_path / "cut"
    assert improve_run(trained, out, IC, progress=False, stop_after=1) == {}
    assert not runs.is_complete(out)
    assert main(["improve", "--resume", str(out), "--no-progress"]) == 0
    _, _, (a, best_a), meta_a = load_run(improved)
    _, _, (b, best_b), meta_b = load_run(out)
    assert meta_a["update"] == meta_b["update"] == 3
    for x, y in zip(jax.tree.leaves((a, best_a)), jax.tree.leaves((b, best_b))):
        x, y = (jax.random.key_data(v) if jax.dtypes.issubdtype(v.dtype, jax.dtypes.prng_key) else v for v in (x, y))
        assert np.array_equal(np.asarray(x), np.asarray(y))
    strip = lambda rs: [{k: v for k, v in r.items() if k != "round_wall_s"} for r in rs]  # noqa: E731
    assert strip(records(out)) == strip(records(improved))


def test_the_output_is_a_run(improved, tmp_path):
    summary = runs.read_json(improved / "summary.json")
    policy = load_policy(improved, member=1)
    params = runs.read_json(improved / "config.json")["train"]["env"]
    from oc_mappo_jax.env import EnvParams

    env = EnvParams.from_dict(params)
    _, state = reset(jax.random.PRNGKey(0), env)
    assert np.asarray(policy(jax.random.PRNGKey(0), state, env)).shape == (2,)
    assert main(["eval", "--run", str(improved), "--out", str(tmp_path / "ev")]) == 0
    ev = runs.read_json(tmp_path / "ev" / "summary.json")
    assert ev["detection_prob_predicted"] == pytest.approx(summary["detection_prob_predicted"], abs=1e-6)
    # the kept "best" is the student of the best validation P (here the evaluation scenarios)
    recs = runs.MetricsLog(improved / "metrics.jsonl").read()
    best = summary["per_seed"][1]["best"]
    k = int(np.argmax([r["valid_student_p"][1] for r in recs]))
    assert best["update"] == k and best["detection_prob_predicted"] == pytest.approx(recs[k]["valid_student_p"][1],
                                                                                       abs=1e-5)
    # every round's checkpoint is kept, and load_run reads any of them (experiments/improve.py scores each round)
    from oc_mappo_jax.training.checkpoint import committed_steps

    assert committed_steps(improved / "checkpoints") == [0, 1, 2, 3]
    assert load_run(improved, step=1)[3]["update"] == 1


def test_a_run_over_sizes_is_refused_in_one_line(trained, tmp_path, monkeypatch, capsys):
    """improve's rounds draw at one size: a run over sizes (train_cells) is refused, not improved
    at its padded size alone."""
    from oc_mappo_jax.agents.config import TrainConfig
    from oc_mappo_jax.env import envelope, get_preset
    from oc_mappo_jax.training import improve as improve_mod

    cells = ((8, 2), (10, 3))
    over_sizes = TrainConfig(env=envelope(cells, get_preset("fleet").env), scenario_space="fleet", train_cells=cells,
                             network="fleet")
    real = improve_mod.load_run
    monkeypatch.setattr(improve_mod, "load_run", lambda d, step=None: (over_sizes, *real(d, step)[1:]))
    assert main(["improve", "--run", str(trained), "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    line = error_line(capsys.readouterr().err)
    assert "a run over sizes" in line and "improve takes runs of one size" in line, line
    assert not (tmp_path / "o").exists()


def test_bad_input_is_one_line(trained, improved, tmp_path, capsys):
    d3qn = tmp_path / "d3qn"
    d3qn.mkdir()
    saved = runs.read_json(trained / "config.json")
    saved["train"]["algo"] = "d3qn"
    (d3qn / "config.json").write_text(json.dumps(saved))
    (d3qn / "summary.json").write_text("{}")
    unfinished = tmp_path / "unfinished"
    shutil.copytree(trained, unfinished)
    (unfinished / "summary.json").unlink()
    cases = [
        (["--run", str(trained), "--out", str(tmp_path / "a"), "--rounds", "0"], "--rounds: must be an int >= 1"),
        (["--run", str(trained), "--out", str(tmp_path / "b"), "--beta", "1.5"], "--beta: a probability"),
        (["--run", str(trained), "--out", str(tmp_path / "b"), "--min-gain", "-1"], "--min-gain: must be >= 0"),
        (["--run", str(trained), "--out", str(tmp_path / "b"), "--min-gain", "0.5"], "give --tau 0 with it"),
        (["--run", str(trained), "--out", str(tmp_path / "b"), "--teacher", "end"], "give --tau 0"),
        (["--run", str(d3qn), "--out", str(tmp_path / "c")], "a d3qn run; improve needs a MAPPO run"),
        (["--run", str(unfinished), "--out", str(tmp_path / "d")], "not a finished training run"),
        (["--run", str(tmp_path), "--out", str(tmp_path / "e")], "no config.json"),
        (["--run", str(trained)], "--out: required"),
        (["--run", str(trained), "--out", str(improved)], "not empty"),
        (["--resume", str(improved), "--beta", "0.5"], "only --rounds can change"),
        (["--resume", str(improved)], "the run is complete"),
        (["--resume", str(trained)], "not an improve run"),
    ]
    for argv, want in cases:
        assert main(["improve", *argv, "--no-progress"]) == 2, argv
        line = error_line(capsys.readouterr().err)
        assert line.startswith("oc-mappo improve: error: ") and want in line, (argv, line)
    assert not (tmp_path / "a").exists() and not (tmp_path / "c").exists()


def test_a_fresh_student_clones_a_fixed_teacher_and_resumes_bit_for_bit(trained, tmp_path):
    """--checkpoint fresh --teacher-over source: the student starts from a new initialisation (not
    the run's actor), the teacher rolls out the source's policy in every round (its validation P
    the same each round), the student moves toward it, and a resume ends where a whole run does."""
    ic = dataclasses.replace(IC, rounds=2, checkpoint="fresh", teacher_over="source")
    improve_run(trained, tmp_path / "whole", ic, progress=False)
    assert improve_run(trained, tmp_path / "cut", ic, progress=False, stop_after=1) == {}
    assert main(["improve", "--resume", str(tmp_path / "cut"), "--no-progress"]) == 0
    _, _, (source, _), _ = load_run(trained)
    _, _, (start, _), _ = load_run(tmp_path / "whole", step=0)
    leaves = lambda t: [np.asarray(x) for x in jax.tree.leaves(t)]  # noqa: E731
    assert not any(np.array_equal(a, b) for a, b in zip(leaves(start.params.actor), leaves(source.params.actor)))
    recs = records(tmp_path / "whole")
    assert [r["valid_teacher_p"] for r in recs] == [recs[0]["valid_teacher_p"]] * 3
    assert np.all(np.asarray(recs[-1]["train_agreement_after"]) > np.asarray(recs[1]["train_agreement_before"]))
    _, _, (a, _), _ = load_run(tmp_path / "whole")
    _, _, (b, _), _ = load_run(tmp_path / "cut")
    assert all(np.array_equal(x, y) for x, y in zip(leaves(a.params), leaves(b.params)))
    assert runs.read_json(tmp_path / "whole" / "config.json")["improve"]["teacher_over"] == "source"


def test_validation_draws_widen_the_students_p_alone(trained):
    """--valid-draws: scenarios drawn from the space, none of its evaluation set's, the same on
    every call; the student's P is over the set and the draws (each draw's P that of its argmax
    flown there), the teacher's stays on the set. A space with nothing outside its evaluation set
    to draw (the tiny run's +-1 square) says so in one line."""
    config = load_run(trained)[0]
    anywhere = dataclasses.replace(config, env=get_preset("anywhere").env, scenario_space="anywhere", target_spread=0)
    draws = validation_draws(anywhere, 24)
    evaluation = [s.to_dict() for s in default_scenarios(anywhere.env, 0, "anywhere")]
    assert 20 <= len(draws) <= 24 and not any(d.to_dict() in evaluation for d in draws)
    assert [d.to_dict() for d in validation_draws(anywhere, 24)] == [d.to_dict() for d in draws]
    with pytest.raises(ValueError, match="--valid-draws"):
        validation_draws(config, 4)
    # on the tiny run: its validation scenarios, and three more target starts as the draws
    scenarios, _ = validation_scenarios(config)
    extra = [scenarios[0].replace(target_start=t) for t in ((1, 6), (6, 1), (3, 3))]
    _, _, (rs, _), _ = load_run(trained)
    one = jax.tree.map(lambda x: x[0], rs)
    key = jax.random.PRNGKey(3)
    plain = jax.jit(make_validation(config, IC, scenarios))(one.params, one.hparams.gamma, key)
    wide = jax.jit(make_validation(config, IC, scenarios, extra))(one.params, one.hparams.gamma, key)
    assert float(wide["valid_student_p_set"]) == float(plain["valid_student_p"])
    assert float(wide["valid_teacher_p"]) == float(plain["valid_teacher_p"])
    policy = load_policy(trained)
    ev = evaluate_policy(extra, lambda args, argmax: policy, None, num_episodes=1, num_walks=1,
                         key=jax.random.PRNGKey(0), with_mc=False)
    n = len(scenarios)
    want = (n * float(plain["valid_student_p"]) + float(np.sum(ev.predicted))) / (n + len(extra))
    assert float(wide["valid_student_p"]) == pytest.approx(want, abs=2e-6)
