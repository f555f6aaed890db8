"""MkDocs hooks (mkdocs.yml: hooks): the site is the repository's Markdown as GitHub shows it.

- The README is the site's home, and experiments/README.md and pretrained/README.md are pages of
  it, read from where they live (no copies to go stale); docs/README.md, the index of docs/,
  becomes the page "contents".
- Links are written for GitHub, relative to each file's place in the repository. On the site they
  are rewritten to the page they name; a file that is no page (a script, a JSON, a run directory)
  is linked on the repository's web page (repo_url), and a picture outside docs/ is copied in.
- The footer names the version, read from oc_mappo_jax.__version__ (the one version source).
"""

from __future__ import annotations

import posixpath
import re
from pathlib import Path

from mkdocs.structure.files import File, Files

ROOT = Path(__file__).resolve().parents[2]
# site page -> the repository file it is made from (every other page: docs/<page>)
OUTSIDE = {"index.md": "README.md", "contents.md": "docs/README.md",
           "experiments.md": "experiments/README.md", "pretrained.md": "pretrained/README.md"}
PICTURE = (".png", ".gif", ".svg", ".jpg", ".jpeg")
LINK = re.compile(r"(!?\[[^\]]*\]\()([^)\s]+)(\))")
FENCE = re.compile(r"^```.*?^```", re.S | re.M)


def version() -> str:
    text = (ROOT / "oc_mappo_jax" / "__init__.py").read_text()
    return re.search(r'^__version__ = "([^"]+)"', text, re.M).group(1)


def on_config(config):
    config.copyright = f"oc_mappo_jax {version()} · MIT licence"
    config.extra["version"] = version()
    return config


def repo_path(site_page: str) -> str:
    return OUTSIDE.get(site_page, "docs/" + site_page)


def site_page(path: str) -> str | None:
    """The site page made from a repository file, or None."""
    for page, source in OUTSIDE.items():
        if source == path:
            return page
    if path.startswith("docs/") and path.endswith(".md") and not path.startswith("docs/hooks/"):
        return path.removeprefix("docs/")
    return None


def pictures_outside_docs() -> list[str]:
    found = []
    for source in OUTSIDE.values():
        if source.startswith("docs/"):
            continue
        for _, target, _ in LINK.findall(FENCE.sub("", (ROOT / source).read_text())):
            path = posixpath.normpath(posixpath.join(posixpath.dirname(source), target.partition("#")[0]))
            if path.lower().endswith(PICTURE) and not path.startswith("docs/") and (ROOT / path).is_file():
                found.append(path)
    return sorted(set(found))


def on_files(files: Files, config) -> Files:
    readme = files.get_file_from_path("README.md")
    if readme is not None:
        files.remove(readme)
    for page, source in OUTSIDE.items():
        files.append(File.generated(config, page, content=(ROOT / source).read_text()))
    for path in pictures_outside_docs():
        files.append(File.generated(config, "repo/" + path, abs_src_path=str(ROOT / path)))
    return files


def rewrite(target: str, page: str, repo_url: str) -> str:
    if re.match(r"[a-z]+:", target) or target.startswith("#"):
        return target
    path, hash_, anchor = target.partition("#")
    here = posixpath.dirname(repo_path(page))
    dest = posixpath.normpath(posixpath.join(here, path))
    if dest.startswith("docs/hooks/") or dest == "docs/hooks":
        dest_page = None
    else:
        dest_page = site_page(dest)
    page_dir = posixpath.dirname(page) or "."
    if dest_page is not None:
        return posixpath.relpath(dest_page, page_dir) + hash_ + anchor
    if dest.startswith("docs/"):
        return posixpath.relpath(dest.removeprefix("docs/"), page_dir) + hash_ + anchor
    if dest.lower().endswith(PICTURE):
        return posixpath.relpath("repo/" + dest, page_dir)
    kind = "tree" if (ROOT / dest).is_dir() else "blob"
    return f"{repo_url.rstrip('/')}/{kind}/main/{dest}" + hash_ + anchor


def on_page_markdown(markdown: str, page, config, files) -> str:
    src = page.file.src_uri
    repo_url = config.repo_url

    def links(text: str) -> str:
        return LINK.sub(lambda m: m.group(1) + rewrite(m.group(2), src, repo_url) + m.group(3), text)

    out, last = [], 0
    for m in FENCE.finditer(markdown):
        out += [links(markdown[last:m.start()]), m.group(0)]
        last = m.end()
    return "".join(out + [links(markdown[last:])])
