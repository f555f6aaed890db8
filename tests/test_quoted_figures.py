"""Every figure the pages quote from committed JSON equals its source (docs/tools/quoted_figures.py:
the registry of quoted figures, the superseded ones that must not come back, and the generated
cost table), and a figure changed in one place only fails."""

import dataclasses
import importlib.util
import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def quoted_figures(root: Path = ROOT):
    spec = importlib.util.spec_from_file_location("quoted_figures", ROOT / "docs" / "tools" / "quoted_figures.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # its dataclass looks itself up there
    spec.loader.exec_module(mod)
    mod.ROOT = root
    return mod


def test_every_quoted_figure_agrees_with_its_source():
    mod = quoted_figures()
    assert len(mod.FIGURES) >= 10
    bad = mod.stale_blocks() + mod.mismatches()
    assert not bad, "\n".join(bad) + "\n(rewrite the page, or regenerate: python docs/tools/quoted_figures.py)"


def _copy_of_the_pages(tmp_path: Path, mod) -> Path:
    files = {p for f in mod.FIGURES for p in [f.source] + [page for page, _ in f.quotes]}
    files |= {"experiments/results/planning.json", "experiments/results/readme_results.json", *mod.SCANNED}
    for rel in files:
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(ROOT / rel, tmp_path / rel)
    shutil.copytree(ROOT / "docs", tmp_path / "docs", dirs_exist_ok=True)
    return tmp_path


def test_a_figure_changed_in_one_place_only_fails(tmp_path):
    mod = quoted_figures()
    fig = next(f for f in mod.FIGURES if len({p for p, _ in f.quotes}) >= 3)
    root = _copy_of_the_pages(tmp_path, mod)
    mod.ROOT = root
    assert mod.mismatches() == []
    value = fig.value()
    # on one page: the page fails, the others do not
    page = fig.quotes[0][0]
    text = (root / page).read_text()
    changed = value[:-1] + ("1" if value[-1] != "1" else "2")
    assert value in text
    (root / page).write_text(text.replace(value, changed, 1))
    bad = mod.mismatches()
    assert bad and all(b.startswith(page + ":") for b in bad), bad
    (root / page).write_text(text)
    # in the source (the JSON says another value): every page that quotes it fails
    mod.FIGURES = (dataclasses.replace(fig, value=lambda: changed),)
    assert {b.split(":")[0] for b in mod.mismatches()} == {p for p, _ in fig.quotes}


def test_a_superseded_figure_that_comes_back_fails(tmp_path):
    mod = quoted_figures()
    root = _copy_of_the_pages(tmp_path, mod)
    mod.ROOT = root
    page = root / "docs" / "learning.md"
    page.write_text(page.read_text() + "\nThe paper preset gives 0.935, 0.933, 0.922.\n")
    assert any("docs/learning.md" in b and "is back" in b for b in mod.mismatches())


def test_the_cost_table_is_regenerated_from_its_json(tmp_path):
    mod = quoted_figures()
    table = mod.cost_table()
    assert "/tmp/" not in table and "/work/" not in table
    rows = mod.cost_rows()
    assert len(rows) >= 12 and all(r[2] >= 0 and r[3] >= 0 for r in rows)
    root = _copy_of_the_pages(tmp_path, mod)
    for rel in {r[4] for r in rows}:
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(ROOT / rel, root / rel)
    mod.ROOT = root
    assert mod.stale_blocks() == []
    readme = root / "README.md"
    readme.write_text(readme.read_text().replace("| **all of it** |", "| **all of it, typed** |"))
    assert mod.stale_blocks()
