"""Each glossary term is linked to docs/glossary.md where a page first uses it.

    python docs/tools/glossary_links.py            # link the first use wherever it is not linked yet
    python docs/tools/glossary_links.py --check    # list the pages whose first use is not linked

A use is a word of prose: code (fenced or inline), headings, link texts and generated blocks
(<!-- name ... --> ... <!-- /name -->) do not count. tests/test_docs.py runs the check.
"""

from __future__ import annotations

import argparse
import posixpath
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
GLOSSARY = "docs/glossary.md"

# anchor in glossary.md -> the words that use the term (case-insensitive, whole words)
TERMS = {
    "best-known-plan": r"best-known plans?",
    "rollout-algorithm": r"rollout algorithm",
    "the-plan-scorer": r"plan scorer",
    "lookahead": r"(?<!3-step )(?<!k-step )(?<!K-step )lookaheads?",
    "candidates": r"candidates",
    "member": r"members?",
    "seed": r"seeds?",
    "joint-action": r"joint actions?",
    "shield": r"shield(?:ed|s)?",
    "breach": r"breach(?:es)?",
    "exact-belief-and-eq-2": r"exact belief|Eq\. 2",
    "oc-reward": r"OC reward",
    "scenario-space": r"scenario spaces?",
    "greedy": r"greedy",
    "beam": r"beam(?: search)?",
}

FENCE = re.compile(r"^```.*?^```[^\n]*$", re.S | re.M)
GENERATED = re.compile(r"<!-- ([\w:-]+)[^\n]*?-->.*?<!-- /\1 -->", re.S)
COMMENT = re.compile(r"<!--.*?-->", re.S)
HEADING = re.compile(r"^(?:#.*|::: .*(?:\n[ \t]+.*)*)$", re.M)  # headings, mkdocstrings directives
CODE = re.compile(r"`[^`\n]+`")
LINK = re.compile(r"!?\[([^\]]*)\]\(([^)\s]+)\)")


def pages() -> list[Path]:
    found = [ROOT / "README.md", ROOT / "pretrained" / "README.md"] + sorted((ROOT / "docs").rglob("*.md"))
    return [p for p in found if p != ROOT / GLOSSARY]


def _masked(text: str) -> tuple[str, list[tuple[int, int, str]]]:
    """The text with everything that is no prose blanked (same length), and the links' spans with
    their targets."""
    chars = list(text)

    def blank(a, b):
        chars[a:b] = " " * (b - a)

    for rx in (FENCE, GENERATED, COMMENT, HEADING):
        for m in rx.finditer(text):
            blank(m.start(), m.end())
    links = []
    for m in LINK.finditer("".join(chars)):
        links.append((m.start(), m.end(), m.group(2)))
        blank(m.start(), m.end())
    for m in CODE.finditer("".join(chars)):
        blank(m.start(), m.end())
    return "".join(chars), links


def first_uses(text: str) -> dict[str, tuple[int, int] | None]:
    """Per term, the span of its first use that is not linked to the glossary, or None where the
    page has no use or links the term at (or before) its first use."""
    prose, links = _masked(text)
    out = {}
    for anchor, words in TERMS.items():
        rx = re.compile(rf"(?<![\w./-])(?:{words})(?![\w(/-])", re.I)  # a word, not part of a name or path
        m = rx.search(prose)
        linked = [a for a, _, target in links if target.endswith("glossary.md#" + anchor)]
        out[anchor] = None if m is None or (linked and linked[0] < m.start()) else m.span()
    return out


def link_target(page: Path, anchor: str) -> str:
    rel = posixpath.relpath(GLOSSARY, posixpath.dirname(page.relative_to(ROOT).as_posix()) or ".")
    return f"{rel}#{anchor}"


def unlinked() -> list[str]:
    bad = []
    for page in pages():
        text = page.read_text()
        for anchor, span in first_uses(text).items():
            if span is not None:
                line = text[: span[0]].count("\n") + 1
                bad.append(f"{page.relative_to(ROOT)}:{line}: first use of {text[span[0]:span[1]]!r} is not "
                           f"linked to {GLOSSARY}#{anchor}")
    return bad


def link_all() -> None:
    for page in pages():
        text = page.read_text()
        for _ in range(len(TERMS)):  # overlapping first uses: one more pass links the next
            spans = sorted(((s, a) for a, s in first_uses(text).items() if s is not None), reverse=True)
            if not spans:
                break
            left = len(text)
            for (start, end), anchor in spans:
                if end <= left:
                    text = text[:start] + f"[{text[start:end]}]({link_target(page, anchor)})" + text[end:]
                    left = start
        page.write_text(text)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--check", action="store_true", help="list what is not linked; write nothing")
    if not ap.parse_args(argv).check:
        link_all()
    bad = unlinked()
    print("\n".join(bad) or "every glossary term is linked at its first use")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
