"""`oc-mappo bench report`: the README's and docs' bench tables are the committed `bench all` JSON
rendered, never typed; the renderer says met / missed from the numbers; bad input is one line."""

import copy
import inspect
import json
from pathlib import Path

import pytest

from oc_mappo_jax.bench import report

ROOT = Path(__file__).resolve().parents[1]
COMMITTED = ROOT / "docs" / "bench" / "bench_all_cpu2.json"


@pytest.fixture(scope="module")
def res():
    return json.loads(COMMITTED.read_text())


@pytest.mark.parametrize("doc,names", [("docs/costs.md", ["summary"]), ("docs/performance.md", ["summary", "layers"])])
def test_the_docs_tables_are_the_committed_json_rendered(res, doc, names):
    for name in names:
        assert report.block_of(ROOT / doc, name) == report.RENDER[name](res), (
            f"{doc}'s {name} table is not docs/bench/bench_all_cpu2.json rendered: run "
            "`oc-mappo bench report docs/bench/bench_all_cpu2.json --into docs/costs.md docs/performance.md`")


def test_every_goal_key_of_the_json_has_a_row(res):
    keys = " ".join(r[0] for r in report.rows(res))
    for k in ("train.flops_share_of_matmul", "train.env_steps_per_s", "hostloop.time_to_target_ratio",
              "mc.fig7_budget_s", "env.steps_per_s_768", "env.bound_fraction", "ga.table3_s"):
        section, field = k.split(".")
        assert field in res[section] and f"`{k}`" in keys


def test_met_and_missed_follow_the_numbers(res):
    goal = {r[0]: r[4] for r in report.rows(res)}
    assert "missed" in goal["`env.steps_per_s_768`"] and "met" in goal["`mc.fig7_budget_s`"]
    fast = copy.deepcopy(res)
    fast["env"]["steps_per_s_768"] = 2.5e6
    fast["mc"]["fig7_budget_s"] = 3.0
    goal = {r[0]: r[4] for r in report.rows(fast)}
    assert goal["`env.steps_per_s_768`"].endswith(": met") and "missed" in goal["`mc.fig7_budget_s`"]


def test_a_train_bench_without_its_collect_split_is_a_row_still(res):
    """bench train records collect_s None where learn alone timed longer than the whole update."""
    unsplit = copy.deepcopy(res)
    unsplit["train"]["collect_s"] = None
    row = next(r for r in report.rows(unsplit) if r[0] == "`train.env_steps_per_s`")
    assert "not measured" in row[2] and row[3] == ""


def test_write_into_replaces_the_block_only_and_is_idempotent(res, tmp_path):
    doc = tmp_path / "doc.md"
    doc.write_text("before\n" + report.BEGIN.format(name="summary", src="x") + "\nstale 0.01\n"
                   + report.END.format(name="summary") + "\nafter\n")
    assert report.write_into(doc, res, "x.json") == ["summary"]
    text = doc.read_text()
    assert text.startswith("before\n") and text.endswith("\nafter\n") and "stale" not in text
    assert report.block_of(doc, "summary") == report.table(res)
    assert report.write_into(doc, res, "x.json") == []
    bare = tmp_path / "bare.md"
    bare.write_text("no markers\n")
    with pytest.raises(ValueError, match="no bench block"):
        report.write_into(bare, res, "x.json")


def test_the_command_refuses_what_is_not_a_bench_all_json_in_one_line(tmp_path, capsys):
    from oc_mappo_jax.cli.main import main

    bad = tmp_path / "train.json"
    bad.write_text(json.dumps({"machine": {}, "env": {}}))
    torn = tmp_path / "torn.json"
    torn.write_text('{"machine": {')
    for argv, says in (([str(bad)], "not a `bench all` JSON (no train, ga, mc, hostloop section"),
                       ([str(torn)], "cannot be read as JSON"),
                       ([str(tmp_path / "absent.json")], "cannot be read as JSON"),
                       ([str(COMMITTED), "--into", str(tmp_path / "absent.md")], "no such file")):
        assert main(["bench", "report", *argv]) == 2
        err = capsys.readouterr().err
        assert says in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err


def test_bench_all_calls_each_bench_at_its_defaults_and_writes_what_report_reads(res, tmp_path, monkeypatch, capsys):
    """`bench all` wired to stand-ins that hand back the committed sections: it calls each bench
    function on the paper preset with only the seed (and bench ga's three seeds), and its JSON
    renders to the committed tables."""
    from oc_mappo_jax.agents.config import default_config
    from oc_mappo_jax.bench import env, ga, hostloop, mc, train
    from oc_mappo_jax.cli.main import main
    from oc_mappo_jax.env import get_preset

    calls = {}

    def stand_in(real, name, section):
        def fn(subject, **kw):
            calls[name] = (subject, kw)
            return section
        fn.__signature__ = inspect.signature(real)  # the parser reads the flags' defaults from it
        return fn

    for mod, name in ((env, "env"), (mc, "mc"), (train, "train"), (hostloop, "hostloop")):
        monkeypatch.setattr(mod, "measure", stand_in(mod.measure, name, res[name]))
    monkeypatch.setattr(ga, "run", stand_in(ga.run, "ga", {"rows": res["ga"]["rows"], "pygad_version": "3.9.2"}))
    out = tmp_path / "all.json"
    assert main(["bench", "all", "--seed", "4", "--json", str(out)]) == 0
    paper, config = get_preset("paper").env, default_config("paper")
    assert calls["env"] == calls["mc"] == (paper, {"seed": 4})
    assert calls["train"] == calls["hostloop"] == (config, {"seed": 4})
    assert calls["ga"][0] == paper and calls["ga"][1]["seeds"] == 3
    written = json.loads(out.read_text())
    assert {k: written[k] for k in res if k != "machine"} == {k: res[k] for k in res if k != "machine"}
    assert report.table(written) in capsys.readouterr().out
