"""experiments/improve.py's tables and claims on synthetic per-scenario scores (no training, no
scoring): the groups over seeds, the best of methods, the round table and issue 31's thresholds."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "experiments"))

import improve as ir  # noqa: E402  (experiments/improve.py)

SETS = [n for n in ir.SET_NAMES if n != "anywhere"]


def scores(p, breaches=0):
    return {"p": list(p), "breaches": [breaches] * len(p), "shielded": [0] * len(p)}


def synthetic(student=0.97, by_agent=0.978, teacher=(0.95, 0.951, 0.952, 0.953), breaches=0):
    """Two seeds (runs a and b) that pass every threshold unless told otherwise."""
    methods = {"greedy": {"groups": ["greedy"]}, "beam": {"groups": ["beam"]},
               "gen[0]": {"groups": ["generalist"], "run": "gen", "member": 0},
               "gen[0] + rollout to the end": {"groups": ["generalist_rollout"], "run": "gen", "member": 0}}
    fixed = {"greedy": [0.90, 0.90], "beam": [0.91, 0.91], "gen[0]": [0.92, 0.92],
             "gen[0] + rollout to the end": [0.93, 0.93]}
    per_run = {}
    for run, shift in (("a", 0.0), ("b", 0.002)):
        m = {"run": run, "member": 0}
        methods |= {f"{run}[0] round 0": {**m, "groups": ["round 0"]},
                    f"{run}[0]": {**m, "groups": ["student", "round 1"]},
                    f"{run}[0] + rollout to the end": {**m, "groups": ["student_rollout"]},
                    f"{run}[0] + rollout agent by agent": {**m, "groups": ["student_by_agent"]}}
        per_run |= {f"{run}[0] round 0": [0.92, 0.92], f"{run}[0]": [student + shift] * 2,
                    f"{run}[0] + rollout to the end": [0.98 + shift] * 2,
                    f"{run}[0] + rollout agent by agent": [by_agent + shift] * 2}
    def per():  # one set's scores (its own lists)
        return {k: scores(v) for k, v in fixed.items()} | {k: scores(v, breaches) for k, v in per_run.items()}

    rounds = {run: {"round": list(range(len(teacher))), "valid_teacher_p": [[t] for t in teacher],
                    "valid_student_p": [[0.9] for _ in teacher], "kept_student_p": [[0.91] for _ in teacher],
                    "round_wall_s": [10.0 * (i + 1) for i in
                                                                                 range(len(teacher))]}
              for run in ("a", "b")}
    return {"sets": {n: 2 for n in SETS}, "methods": methods, "per_scenario": {n: per() for n in SETS},
            "rounds": rounds, "cost": {"generalist_space": {"student_rollout": 10.0, "student_by_agent": 3.0,
                                                            "scenarios": 16}}}


def verdicts(res):
    return {c["claim"]: c["agree"] for c in ir.derive(res)["claims"]}


def test_groups_are_over_seeds_and_best_of_methods_is_per_scenario():
    res = ir.derive(synthetic())
    s = res["groups"]["paper"]["student"]
    assert s["members"] == 2 and abs(s["mean_p"] - 0.971) < 1e-9 and s["min_p"] == 0.97 and s["max_p"] == 0.972
    assert abs(s["worst_vs_greedy"] - 0.07) < 1e-9
    assert abs(res["best_of_methods"]["paper"]["mean_p"] - 0.982) < 1e-9  # run b's rollout
    rows = res["round_table"]
    assert [r["round"] for r in rows] == [0, 1]
    assert rows[0]["student_p"]["paper"] == 0.92 and abs(rows[1]["student_p"]["paper"] - 0.971) < 1e-9
    assert rows[1]["valid_teacher_p"] == 0.951 and rows[1]["kept_student_p"] == 0.91 and rows[1]["round_wall_s"] == 20.0


def test_a_student_that_meets_every_threshold_passes_every_claim():
    v = verdicts(synthetic())
    assert all(v.values()), [k for k, a in v.items() if not a]
    assert len(v) == len(SETS) - 1 + 11  # the half-gap rule on every set but the paper's, and the rest


def test_each_threshold_fails_on_its_own():
    v = verdicts(synthetic(student=0.93))  # below half the gap (0.90 -> 0.982) and below 0.953
    assert not v["the argmax on the generalist's 256"]
    assert not any(a for k, a in v.items() if k.startswith("the argmax closes half the gap"))
    v = verdicts(synthetic(by_agent=0.97))  # 0.01 under the full rollout, level with its argmax
    assert not v["agent by agent within 0.003 of the full rollout: the generalist's 256"]
    assert v["agent by agent never below its base policy (the final argmax), on any scenario"]
    v = verdicts(synthetic(by_agent=0.96))  # below its own argmax (0.97)
    assert not v["agent by agent never below its base policy (the final argmax), on any scenario"]
    v = verdicts(synthetic(breaches=1))
    assert not v["0 breaches for the final student (argmax and both rollouts), every set and seed"]
    teacher = next(k for k in v if k.startswith("the teacher improves"))
    assert not verdicts(synthetic(teacher=(0.95, 0.96, 0.95, 0.97)))[teacher]  # a fall of 0.01
    assert verdicts(synthetic(teacher=(0.95, 0.9495, 0.951, 0.952)))[teacher]  # a fall within the noise
    assert not verdicts(synthetic(teacher=(0.95, 0.96, 0.97)))[teacher]  # two rounds only
    res = synthetic()
    res["cost"]["generalist_space"]["student_by_agent"] = 5.0  # 50 % of the full rollout's
    assert not any(a for k, a in verdicts(res).items() if "cost" in k)


def test_a_threshold_above_every_method_is_waived_and_the_worst_seed_counts():
    res = synthetic()
    for per in res["per_scenario"].values():
        for k in per:
            per[k]["p"] = [p - 0.03 for p in per[k]["p"]]  # the best of every method now 0.952 < 0.953 and 0.9586
    c = {x["claim"]: x for x in ir.derive(res)["claims"]}
    assert c["the argmax on the generalist's 256"]["agree"] is None
    assert c["the final student's rollout on the generalist's 256"]["agree"] is None
    assert c["the argmax on the paper's scenario"]["agree"] is True  # 0.936 is still below the best (0.952)
    group = {"mean_p": 0.954, "min_p": 0.947, "max_p": 0.96}  # the mean passes, the worst seed is 0.006 short
    assert ir._at_least("x", "", group, 0.953)["agree"] is False
    assert ir._at_least("x", "", {**group, "min_p": 0.949}, 0.953)["agree"] is True


def test_every_set_is_flown_under_the_rule_asked_for():
    """--separation reaches every scenario of every set (the score store keys on them, so the two
    rules never share a score), and the default keeps the sets as committed."""
    default, ahead = ir.scenario_sets(2), ir.scenario_sets(2, "shield-ahead")
    assert set(default) == set(ahead) == set(ir.SET_NAMES) - {"anywhere"}
    for name in default:
        assert {s.separation for s in default[name]} == {"shield"}, name
        assert [s.replace(separation="shield-ahead") for s in default[name]] == ahead[name], name


def test_the_docs_table_has_a_row_per_set_and_a_line_per_claim(tmp_path):
    res = ir.derive(synthetic())
    text = ir.markdown_table(res)
    rows = [line for line in text.splitlines() if line.startswith("| ") and "(2)" in line]
    assert [r.split(" (2)")[0][2:] for r in rows] == [ir.SET_NAMES[n] for n in SETS]
    assert all(r.count("|") == len(ir.COLUMNS) + 3 for r in rows)
    assert "0.9710 (0.9700-0.9720)" in rows[SETS.index("paper")]  # the student's seed mean and spread
    assert sum(line.startswith("- pass: ") for line in text.splitlines()) == len(res["claims"])
    page = tmp_path / "page.md"
    page.write_text(f"before\n{ir.DOC_BLOCK[0]}\nstale\n{ir.DOC_BLOCK[1]}\nafter\n")
    readme = tmp_path / "README.md"
    readme.write_text(f"{ir.README_BLOCK[0]}\n{ir.README_BLOCK[1]}\n")
    ir.render_docs(res, page, readme)
    assert ir.block_of(page.read_text()) == text.strip() and page.read_text().endswith("after\n")
    para = ir.block_of(readme.read_text(), ir.README_BLOCK)
    assert "2 seed(s)" in para and "network alone scores 0.971 (0.970-0.972), against greedy's 0.900" in para
    assert f"Of issue 31's {len(res['claims'])} thresholds, {len(res['claims'])} pass" in para
