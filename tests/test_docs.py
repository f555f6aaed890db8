"""The docs and the code agree: every Python block of README.md and docs/ runs and prints sensible
figures, docs/api.md names every public name of oc_mappo_jax.env and every oc-mappo subcommand
(and nothing that does not exist), the adapters' names are in docs/adapters.md, and every link
resolves inside the repository."""

import argparse
import re
from pathlib import Path

import pytest

import oc_mappo_jax.env as env_pkg
from oc_mappo_jax.cli.main import build_parser
from oc_mappo_jax.env import PRESETS

ROOT = Path(__file__).resolve().parent.parent
PAGES = [ROOT / "README.md", ROOT / "pretrained" / "README.md"] + sorted((ROOT / "docs").rglob("*.md"))
BLOCK = re.compile(r"^```python\n(.*?)^```", re.S | re.M)


def python_blocks(page: Path) -> list[tuple[int, str]]:
    text = page.read_text()
    return [(text[: m.start()].count("\n") + 1, m.group(1)) for m in BLOCK.finditer(text)]


def clone_dir(tmp_path: Path) -> Path:
    """An empty working directory that reads like a clone's root: what the pages name from the
    repository (pretrained/, experiments/scenarios/) is linked in, read-only by intent."""
    for rel in ("pretrained", "experiments/scenarios"):
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        if not (tmp_path / rel).exists():
            (tmp_path / rel).symlink_to(ROOT / rel)
    return tmp_path


def run_page(page: Path, tmp_path, monkeypatch) -> dict:
    """Exec the page's Python blocks in order in one namespace (as a reader would paste them), in
    an empty working directory; a preset the page registers is removed again."""
    monkeypatch.chdir(clone_dir(tmp_path))
    presets = dict(PRESETS)
    ns = {"__name__": "__doc_example__"}
    try:
        for line, code in python_blocks(page):
            exec(compile("\n" * line + code, str(page), "exec"), ns)
    finally:
        PRESETS.clear()
        PRESETS.update(presets)
    return ns


# figures the examples print after these words are probabilities
PROBABILITY = re.compile(r"(?:P =|predicted|simulated|Monte Carlo|says|gives)\s+(-?\d+\.\d+)")
PAGES_WITH_CODE = [p for p in PAGES if python_blocks(p)]


@pytest.mark.parametrize("page", PAGES_WITH_CODE, ids=[str(p.relative_to(ROOT)) for p in PAGES_WITH_CODE])
def test_python_examples_run_and_print_sensible_figures(page, tmp_path, monkeypatch, capsys):
    run_page(page, tmp_path, monkeypatch)
    out = capsys.readouterr().out
    assert out.strip(), f"{page.name}: the examples print nothing"
    for value in PROBABILITY.findall(out):
        assert 0.0 <= float(value) <= 1.0, f"{page.name} prints a probability of {value}:\n{out}"


def test_the_usage_example_prints_the_detection_probability(tmp_path, monkeypatch, capsys):
    ns = run_page(ROOT / "docs" / "usage.md", tmp_path, monkeypatch)
    out = capsys.readouterr().out
    for value in PROBABILITY.findall(out):
        assert 0.0 <= float(value) <= 1.0, out
    p = float(ns["detection_probability"](ns["traj"]))
    assert 0.0 < p < 1.0
    assert abs(p - float(ns["p_mc"])) < 4 * float(ns["stderr"]) + 1e-3  # exact Bayes: prediction = simulation
    assert f"P = {p:.3f}" in out


def _api_page() -> str:
    return (ROOT / "docs" / "api.md").read_text()


def _env_section(text: str) -> str:
    start = text.index("## `oc_mappo_jax.env`")
    return text[start: text.index("\n## ", start)]


def test_api_page_names_every_public_env_name():
    section = _env_section(_api_page())
    missing = [n for n in env_pkg.__all__ if not re.search(rf"`{re.escape(n)}[`(]", section)]
    assert not missing, f"docs/api.md does not document oc_mappo_jax.env.{missing}"


def test_api_page_documents_nothing_that_is_gone():
    section = _env_section(_api_page())
    listed = re.findall(r"^- `(\w+)", section, re.M)
    assert len(listed) > 25
    gone = [n for n in listed if n not in env_pkg.__all__]
    assert not gone, f"docs/api.md documents {gone}, which oc_mappo_jax.env does not export"


def _subcommands() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return dict(sub.choices)


def test_api_page_documents_every_subcommand_and_no_other():
    text = _api_page()
    commands = _subcommands()
    missing = [c for c in commands if f"`oc-mappo {c}" not in text]
    assert not missing, f"docs/api.md does not document oc-mappo {missing}"
    for page in PAGES:
        for name in re.findall(r"`oc-mappo ([a-z]+)", page.read_text()):
            assert name in commands, f"{page.relative_to(ROOT)} names `oc-mappo {name}`, which does not exist"


def test_api_page_documents_every_render_and_plot_flag():
    text = _api_page()
    for cmd in ("render", "plot"):
        for action in _subcommands()[cmd]._actions:
            for flag in action.option_strings:
                if flag.startswith("--") and flag != "--help":
                    assert f"`{flag}" in text or f" {flag}" in text, f"docs/api.md: oc-mappo {cmd} {flag}"


def test_adapters_page_names_the_adapters_api():
    from oc_mappo_jax.adapters import jaxmarl, pettingzoo

    text = (ROOT / "docs" / "adapters.md").read_text()
    for mod in (pettingzoo, jaxmarl):
        for name in mod.__all__:
            assert f"`{name}" in text, f"docs/adapters.md does not mention {mod.__name__}.{name}"


def _slug(heading: str) -> str:
    """GitHub's anchor of a heading."""
    h = heading.strip().lower()
    h = re.sub(r"[^\w\- ]", "", h)
    return h.replace(" ", "-")


LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")


@pytest.mark.parametrize("page", PAGES, ids=[str(p.relative_to(ROOT)) for p in PAGES])
def test_links_resolve_inside_the_repository(page):
    for target in LINK.findall(page.read_text()):
        if re.match(r"[a-z]+://", target):
            continue  # an external web page
        path, _, anchor = target.partition("#")
        dest = (page.parent / path).resolve() if path else page
        assert dest.is_relative_to(ROOT), f"{page.name} links outside the repository: {target}"
        assert dest.exists(), f"{page.name}: broken link {target}"
        if anchor and dest.suffix == ".md":
            slugs = {_slug(h) for h in re.findall(r"^#+ (.*)$", dest.read_text(), re.M)}
            assert anchor in slugs, f"{page.name}: no heading #{anchor} in {dest.name}"


def test_readme_points_to_the_docs_and_nothing_outside():
    text = (ROOT / "README.md").read_text()
    assert "(docs/model.md)" in text and "(docs/api.md)" in text and "(experiments/README.md)" in text
    assert len(text.splitlines()) <= 200, "the README is the front door: at most 200 lines"
    assert "shared folder" not in text and "DESIGN.md" not in text and "API.md" not in text
    for img in re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text):
        assert (ROOT / img).is_file() and (ROOT / img).stat().st_size < 1_000_000, img


SHELL_BLOCK = re.compile(r"^```bash\n(.*?)^```", re.S | re.M)
INLINE = re.compile(r"(?<!`)`(oc-mappo [^`]+)`(?!`)")
PLACEHOLDER = re.compile(r"^[A-Z]$")  # K, N, M, W, S in a span: a number


def documented_commands():
    """(page, command) for every `oc-mappo ...` line of a bash block and every inline span."""
    for page in PAGES:
        text = page.read_text()
        for block in SHELL_BLOCK.findall(text):
            for line in block.splitlines():
                cmd = re.split(r"\s#", line)[0].strip()
                if cmd.startswith("oc-mappo "):
                    yield page, cmd, False
        for span in INLINE.findall(SHELL_BLOCK.sub("", text)):
            yield page, " ".join(span.split()), True


def test_shell_examples_are_valid_commands():
    """Every `oc-mappo ...` command of the README and docs, in a bash block or an inline span,
    parses against the real parser, and its scenario and training settings validate (nothing is
    run): a renamed flag, a missing --out or an invalid combination fails here. In an inline span a
    one-letter capital stands for a number and --preset P for a preset."""
    import shlex

    from oc_mappo_jax.cli import train_cmd
    from oc_mappo_jax.cli.common import env_from_args

    parser = build_parser()
    checked, bad = 0, []
    for page, cmd, inline in documented_commands():
        if "..." in cmd or "[" in cmd or "|" in cmd:
            continue  # a pattern (alternatives, optional parts), not a command
        argv = shlex.split(cmd)[1:]
        if "COMMAND" in argv:
            continue
        if inline and (not any(a.startswith("-") for a in argv) or argv[-1] in ("--help", "--version")):
            try:  # names a command (or asks for its help): it must exist
                parser.parse_args([a for a in argv if a not in ("--help", "--version")] + ["--help"])
            except SystemExit as e:
                if e.code != 0:
                    bad.append(f"{page.relative_to(ROOT)}: `{cmd}` is no command")
            continue
        if inline:  # a mention in prose: its flags and values must parse; --out may be left out
            argv = ["quick" if PLACEHOLDER.match(a) and i and argv[i - 1] == "--preset" else
                    "2" if PLACEHOLDER.match(a) else a for i, a in enumerate(argv)]
            if argv[0] in ("train", "eval", "ga", "sweep") and "--out" not in argv and "--resume" not in argv:
                argv += ["--out", "runs/x"]
        where = f"{page.relative_to(ROOT)}: `{cmd}`"
        try:
            args = parser.parse_args(argv)
        except SystemExit:
            bad.append(f"{where} does not parse")
            continue
        try:
            if args.command == "train" and not args.resume and not getattr(args, "config", None):
                assert args.out, "train needs --out"
                train_cmd.config_from_args(args)  # raises ValueError naming a bad setting
            elif hasattr(args, "preset") and args.command in ("eval", "ga", "sweep"):
                env_from_args(args)
        except (AssertionError, ValueError) as e:
            bad.append(f"{where}: {e}")
        checked += 1
    assert not bad, "\n".join(bad)
    assert checked > 40


def test_ci_runs_exactly_the_readme_test_command():
    """The README's second command is what CI runs (.ci/run's last line), word for word."""
    first_block = re.search(r"```bash\n(.*?)```", (ROOT / "README.md").read_text(), re.S).group(1)
    readme = first_block.splitlines()[1].split("#")[0].split()
    ci = (ROOT / ".ci" / "run").read_text().strip().splitlines()[-1].split()
    assert ci == readme, (readme, ci)


def test_the_readme_results_table_is_its_json_rendered():
    """The README's results are generated from experiments/results/readme_results.json, never typed."""
    import importlib.util
    import json

    spec = importlib.util.spec_from_file_location("readme_results", ROOT / "experiments" / "readme_results.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    res = json.loads(mod.OUT.read_text())
    assert mod.block_of((ROOT / "README.md").read_text()) == mod.table(res).strip(), \
        "README results block is stale: python experiments/readme_results.py --render"


def test_one_version_everywhere(capsys):
    """oc_mappo_jax.__version__ is the version of `oc-mappo --version`, CITATION.cff, the CHANGELOG's
    latest release and the docs site's footer (docs/hooks/site.py reads it)."""
    import importlib.util

    import yaml

    import oc_mappo_jax

    version = oc_mappo_jax.__version__
    with pytest.raises(SystemExit):
        build_parser().parse_args(["--version"])
    assert capsys.readouterr().out.split() == ["oc-mappo", version]
    assert str(yaml.safe_load((ROOT / "CITATION.cff").read_text())["version"]) == version
    latest = re.search(r"^## \[(\d[^\]]*)\] - \d{4}-\d\d-\d\d$", (ROOT / "CHANGELOG.md").read_text(), re.M)
    assert latest.group(1) == version, "the CHANGELOG's latest release is not the package's version"
    spec = importlib.util.spec_from_file_location("site_hooks", ROOT / "docs" / "hooks" / "site.py")
    hooks = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(hooks)
    assert hooks.version() == version


# The how-tos' command sequences, run as a reader would, in one clone-like directory, in order, at a
# tiny budget: `train` gets helpers.TINY_FLAGS and 2 updates (8 for a resumed run's --num-updates),
# `eval` 20 Monte Carlo walks, everything else runs as written. The first bash block of each page is
# its sequence; the pages' other lines (other figures, several hosts) are parsed, not run, by
# test_shell_examples_are_valid_commands.
HOWTO_SEQUENCES = ("docs/howto/run-the-paper.md", "docs/howto/read-a-run.md", "docs/howto/long-runs.md",
                   "docs/howto/fly-your-own-case.md")
HEREDOC = re.compile(r"^cat > (\S+) <<'EOF'\n(.*?)^EOF$", re.S | re.M)


def sequence_steps(page: Path) -> list[tuple[str, object]]:
    """(kind, what) of the page's first bash block: ("write", (file, text)), ("oc-mappo", argv) or
    ("python", code)."""
    import shlex

    block = SHELL_BLOCK.findall(page.read_text())[0]
    steps = [("write", m.groups()) for m in HEREDOC.finditer(block)]
    for line in HEREDOC.sub("", block).splitlines():
        cmd = re.split(r"\s#", line)[0].strip()
        if cmd.startswith("oc-mappo "):
            steps.append(("oc-mappo", shlex.split(cmd)[1:]))
        elif cmd.startswith("python -c "):
            steps.append(("python", shlex.split(cmd)[2]))
        elif cmd:
            raise AssertionError(f"{page.name}: the docs test cannot run {cmd!r}")
    return steps


def tiny(argv: list[str]) -> list[str]:
    from helpers import TINY_FLAGS

    if argv[0] == "eval":
        return argv + ["--num-walks", "20"]
    if argv[0] != "train":
        return argv
    if "--resume" in argv:
        return [("8" if i and argv[i - 1] == "--num-updates" else a) for i, a in enumerate(argv)] + ["--no-progress"]
    return argv + TINY_FLAGS + ["--num-updates", "2"]


def test_the_howtos_command_sequences_run_from_a_clone(tmp_path, monkeypatch, capsys):
    """Cost: one tiny training (the paper's flags on an 8x8 grid) and its resume, 3 evaluations (one
    of the shipped generalist and greedy, on 2 scenarios), 2 plots and 2 renders, in-process: 18 s of
    CPU (78 s of wall at load 8)."""
    from oc_mappo_jax.cli.main import main

    monkeypatch.chdir(clone_dir(tmp_path))
    ran = []
    for rel in HOWTO_SEQUENCES:
        for kind, what in sequence_steps(ROOT / rel):
            where = f"{rel}: {kind} {what if kind != 'write' else what[0]}"
            if kind == "write":
                Path(what[0]).write_text(what[1])
            elif kind == "python":
                exec(compile(what, rel, "exec"), {"__name__": "__doc_example__"})
            elif what[:2] == ["train", "--resume"] and "--num-updates" not in what and \
                    Path(what[2], "summary.json").is_file():
                assert main(tiny(what)) == 2, where  # "continue a stopped run": a finished one is refused
            else:
                assert main(tiny(what)) == 0, where
            ran.append(where)
    assert len(ran) >= 10, ran
    assert Path("runs/paper-eval/episode.gif").is_file() and Path("my_case_1.png").is_file()
    assert not any(p.name.startswith("episode") for p in (ROOT / "pretrained").rglob("*.gif"))


def test_every_glossary_term_is_linked_at_its_first_use():
    """On every page, the first use of each term of docs/glossary.md links to it
    (docs/tools/glossary_links.py; run it without --check to add the links)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("glossary_links", ROOT / "docs" / "tools" / "glossary_links.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    glossary = (ROOT / "docs" / "glossary.md").read_text()
    assert {_slug(h) for h in re.findall(r"^## (.*)$", glossary, re.M)} >= set(mod.TERMS), "a term has no entry"
    bad = mod.unlinked()
    assert not bad, "\n".join(bad) + "\n(python docs/tools/glossary_links.py links them)"


def test_render_never_writes_into_a_shipped_policy(capsys):
    """pretrained/README's `render` names its --out: without one, render refuses an exported policy's
    folder in one line and writes nothing there."""
    from oc_mappo_jax.cli.main import main

    before = sorted(p.name for p in (ROOT / "pretrained" / "paper").iterdir())
    assert main(["render", str(ROOT / "pretrained" / "paper")]) == 2
    assert "exported policy" in capsys.readouterr().err
    assert sorted(p.name for p in (ROOT / "pretrained" / "paper").iterdir()) == before
