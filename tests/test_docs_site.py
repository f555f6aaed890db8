"""The docs site builds: `mkdocs build --strict` passes (a broken link or anchor, a page left out of
the nav, a docstring mkdocstrings cannot render fail it), its API reference renders every public
name of oc_mappo_jax.env and oc_mappo_jax.planners, the nav lists every page once and docs/README.md
links each, and the site's home is the README's first screen (docs/hooks/site.py)."""

import importlib
import importlib.util
import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import yaml

import oc_mappo_jax.env as env_pkg
import oc_mappo_jax.planners as planners_pkg

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
# the site's pages: docs/*.md, docs/README.md as contents.md, and the READMEs docs/hooks/site.py adds
OUTSIDE = {"index.md": "README.md", "contents.md": "docs/README.md",
           "experiments.md": "experiments/README.md", "pretrained.md": "pretrained/README.md"}
PAGES = sorted([str(p.relative_to(DOCS)) for p in DOCS.rglob("*.md") if p != DOCS / "README.md"] + list(OUTSIDE))
PUBLIC = {pkg.__name__: pkg for pkg in (env_pkg, planners_pkg)}
DIRECTIVE = re.compile(r"^::: ([\w.]+)$", re.M)


class _Loader(yaml.SafeLoader):
    """mkdocs.yml as data: its Python tags (the slug function) are read as plain values."""


_Loader.add_multi_constructor("tag:yaml.org,2002:python/", lambda loader, suffix, node: None)


def mkdocs_config() -> dict:
    return yaml.load((ROOT / "mkdocs.yml").read_text(), Loader=_Loader)


def nav_pages(nav) -> list[str]:
    if isinstance(nav, str):
        return [nav]
    if isinstance(nav, dict):
        return [p for v in nav.values() for p in nav_pages(v)]
    return [p for item in nav for p in nav_pages(item)]


def reference_names() -> dict[str, list[str]]:
    """Per public package, the names that docs/reference.md renders (a directive may name an
    object by its defining module when the package's name is shadowed, e.g. env.observe)."""
    found = {name: [] for name in PUBLIC}
    for target in DIRECTIVE.findall((DOCS / "reference.md").read_text()):
        if target in PUBLIC:
            continue  # the package's own docstring
        module, _, attr = target.rpartition(".")
        obj = getattr(importlib.import_module(module), attr)
        owners = [p for p, pkg in PUBLIC.items() if attr in pkg.__all__ and getattr(pkg, attr) is obj]
        assert owners, f"docs/reference.md renders {target}, which is no public name of {sorted(PUBLIC)}"
        found[owners[0]].append(attr)
    return found


def test_the_nav_lists_every_page_once_and_docs_readme_links_each():
    nav = nav_pages(mkdocs_config()["nav"])
    assert len(nav) == len(set(nav)), f"the nav lists a page twice: {sorted(p for p in nav if nav.count(p) > 1)}"
    assert sorted(nav) == PAGES
    text = (DOCS / "README.md").read_text()
    listed = re.findall(r"\]\(([^)#\s]+\.md)\)", text)  # a page's own link (a glossary term's has an anchor)
    assert len(listed) == len(set(listed)), "docs/README.md lists a page twice"
    site = {"../README.md": "index.md", "../experiments/README.md": "experiments.md",
            "../pretrained/README.md": "pretrained.md"}
    assert sorted({site.get(p, p) for p in listed} | {"index.md", "contents.md"}) == PAGES, \
        "docs/README.md does not link every page of the site"
    spec = importlib.util.spec_from_file_location("site_hooks", DOCS / "hooks" / "site.py")
    hooks = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(hooks)
    assert hooks.OUTSIDE == OUTSIDE


def test_the_reference_renders_every_public_name_once():
    for package, names in reference_names().items():
        assert sorted(names) == sorted(set(names)), f"docs/reference.md renders a name of {package} twice"
        assert set(names) == set(PUBLIC[package].__all__), f"docs/reference.md and {package}.__all__ differ"


def test_the_docs_extra_is_in_the_test_extra():
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    assert extras["docs"] and set(extras["docs"]) <= set(extras["test"])


def test_mkdocs_build_strict(tmp_path):
    site = tmp_path / "site"
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    r = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-d", str(site)], cwd=ROOT, env=env,
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-4000:]
    for page in PAGES:
        html = "index.html" if page == "index.md" else page.removesuffix(".md") + "/index.html"
        assert (site / html).is_file(), f"the site lacks {page}"
    home = (site / "index.html").read_text()
    readme = (ROOT / "README.md").read_text()
    first_commands = re.search(r"```bash\n(.*?)```", readme, re.S).group(1).splitlines()[:2]
    for command in first_commands:  # the pitch's two commands, the GIF and the results table
        assert command.split("#")[0].strip().split()[-1] in home
    assert 'src="img/quick_episode.gif"' in home and "<table>" in home and "best-known plan" in home
    assert "oc_mappo_jax " + __import__("oc_mappo_jax").__version__ in home  # the footer's version
    assert "../repo/experiments/results/" in (site / "experiments" / "index.html").read_text()
    reference = (site / "reference" / "index.html").read_text()
    for package, pkg in PUBLIC.items():
        for name in pkg.__all__:
            obj = getattr(pkg, name)
            ids = {f"{package}.{name}", f"{getattr(obj, '__module__', package)}.{name}"}
            assert any(f'id="{i}"' in reference for i in ids), f"the API reference does not render {package}.{name}"
