"""`oc-mappo --help` and `--version`: one "(default: ...)" per flag, the version of the package."""

import argparse
import importlib.metadata

import pytest

from oc_mappo_jax.cli.main import SUBCOMMANDS, build_parser, main


def _subparsers(parser: argparse.ArgumentParser, prefix=()):
    """(name path, parser) for the parser and every subcommand below it."""
    yield prefix, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _subparsers(sub, prefix + (name,))


def test_every_flag_states_its_default_at_most_once():
    checked = 0
    for path, parser in _subparsers(build_parser()):
        formatter = parser._get_formatter()
        for action in parser._actions:
            if not action.option_strings or action.help is None:
                continue
            text = formatter._expand_help(action)
            assert text.count("(default") <= 1, f"oc-mappo {' '.join(path)} {action.option_strings[0]}: {text!r}"
            checked += 1
    assert checked > 100  # train alone has ~60 flags: the walk did reach the subcommands


def test_real_defaults_are_shown_and_unset_ones_are_not():
    parser = build_parser()
    sub = dict(_subparsers(parser))
    fmt = sub[("train",)]._get_formatter()
    by_flag = {a.option_strings[0]: a for a in sub[("train",)]._actions if a.option_strings}
    assert fmt._expand_help(by_flag["--seed"]) == "PRNG seed (default: 0)"
    assert fmt._expand_help(by_flag["--preset"]).endswith("(default: quick)")
    assert "default" not in fmt._expand_help(by_flag["--height"])  # None: the preset decides
    assert fmt._expand_help(by_flag["--gamma"]).endswith("(default: 0.99)")


def test_version(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    assert capsys.readouterr().out.strip() == f"oc-mappo {importlib.metadata.version('oc_mappo_jax')}"


def test_every_subcommand_is_registered():
    names = {p[0] for p, _ in _subparsers(build_parser()) if len(p) == 1}
    assert names == set(SUBCOMMANDS)


def test_each_bench_takes_its_functions_settings_with_their_defaults_and_nothing_else():
    import inspect

    from oc_mappo_jax.cli import bench_cmd

    sub = dict(_subparsers(build_parser()))
    for name in bench_cmd.BENCHES:
        actions = {a.option_strings[0]: a for a in sub[("bench", name)]._actions if a.option_strings}
        assert "--out" not in actions, name
        for param in inspect.signature(bench_cmd._function(name)).parameters.values():
            if param.kind is param.KEYWORD_ONLY:  # every setting is a flag with the function's default
                assert actions[bench_cmd._flag(param.name)].default == param.default, (name, param.name)
    # only the benches that train read the training distribution's spread
    assert [n for n in bench_cmd.BENCHES if "--target-spread" in sub[("bench", n)]._option_string_actions] == [
        "train", "hostloop"]
    assert set(sub[("bench", "adapters")]._option_string_actions) == {
        "-h", "--help", "--preset", "--steps", "--num-envs", "--rollout", "--seed", "--json", "--compile-cache",
        "--no-compile-cache"}


def test_bench_adapters_without_its_extra_is_a_one_line_error(monkeypatch, capsys):
    from oc_mappo_jax.cli import bench_cmd

    find_spec = bench_cmd.importlib.util.find_spec
    monkeypatch.setattr(bench_cmd.importlib.util, "find_spec",
                        lambda n, *a: None if n == "jaxmarl" else find_spec(n, *a))
    assert main(["bench", "adapters"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "the jaxmarl extra" in err and ".[jaxmarl]" in err
