"""What the repo records must run from a clone on another machine: no committed result, doc or
pretrained file holds a path of the machine that made it.

- A work or home directory (/work/..., /home/..., /root/..., /Users/...) nowhere.
- A temp directory (/tmp/...) in no record (JSON, JSONL, CSV, TXT: results, configs, Orbax's
  commit_success.txt): there it is where a run came from. In prose and scripts it may stand where an
  example writes (`--out /tmp/x`, and the same directory read back by a later example of that file),
  never as a source nothing in the file makes (`--run /tmp/paper_run19`).
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SCOPE = ("experiments", "docs", "pretrained", "README.md")
RECORDS = (".json", ".jsonl", ".csv", ".txt")
# a path's start: not inside a word, a URL or a relative path
_START = r"(?<![\w.~/:-])"
HOME = re.compile(_START + r"/(?:work|home|root|Users)/[^\s\"'`),;]*")
TEMP = re.compile(_START + r"/tmp/[^\s\"'`),;]*")
# `--out /tmp/x`, `--out-dir=/tmp/x`, `--results /tmp/x`, `--work /tmp/x`, `--json /tmp/x.json`: written to
WRITTEN = re.compile(r"--[\w-]*(?:out|dir|results|work|json|img)[= ]+(" + _START + r"/tmp/[^\s\"'`),;]*)")


def scoped_files() -> list[Path]:
    """The files of SCOPE a commit would hold: tracked, or new and not ignored."""
    try:
        out = subprocess.run(["git", "ls-files", "-co", "--exclude-standard", "--", *SCOPE], cwd=ROOT,
                             capture_output=True, text=True, check=True).stdout.split("\n")
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout: which files are committed is not known")
    return [ROOT / p for p in out if p and (ROOT / p).is_file()]


def text_of(path: Path) -> str | None:
    data = path.read_bytes()
    if b"\0" in data:
        return None
    try:
        return data.decode()
    except UnicodeDecodeError:
        return None


def machine_paths(name: str, text: str) -> list[str]:
    """The machine paths `text` (the file `name`) holds, as 'line N: path (why)'."""
    where = lambda m: text.count("\n", 0, m.start()) + 1  # noqa: E731
    found = [f"line {where(m)}: {m.group(0)} (a work or home directory)" for m in HOME.finditer(text)]
    if name.endswith(RECORDS):
        return found + [f"line {where(m)}: {m.group(0)} (a temp directory recorded)" for m in TEMP.finditer(text)]
    made = {_top(m.group(1)) for m in WRITTEN.finditer(text)}
    return found + [f"line {where(m)}: {m.group(0)} (a temp directory read that no example here writes)"
                    for m in TEMP.finditer(text) if _top(m.group(0)) not in made]


def _top(path: str) -> str:
    """/tmp/NAME of /tmp/NAME/..., the directory an example makes."""
    return "/".join(path.split("/")[:3])


def test_the_rule_tells_a_source_from_an_example_output():
    assert machine_paths("a.json", '{"run": "/work/main/experiments/runs/x"}')
    assert machine_paths("a.json", '{"command": "python s.py --work /tmp/ablation"}')  # a record: even written to
    assert machine_paths("a.md", "the run is `oc-mappo train --out /home/me/run`")
    assert machine_paths("a.md", "`python experiments/planning.py --run /tmp/paper_run19`")
    assert not machine_paths("a.md", "`oc-mappo train --out /tmp/r` then `oc-mappo eval --run /tmp/r/x --out /tmp/e`")
    assert not machine_paths("a.py", "--out-dir=/tmp/x, see https://example.org/home/page and docs/tmp/y")
    assert not machine_paths("a.json", '{"run": "experiments/runs/experiments/fig06/paper_oc", "p": "1/2"}')


def test_no_committed_file_holds_a_path_of_the_machine_that_made_it():
    bad = {}
    for path in scoped_files():
        text = text_of(path)
        if text is not None:
            found = machine_paths(path.name, text)
            if found:
                bad[path.relative_to(ROOT).as_posix()] = found
    assert not bad, "machine paths (record paths relative to the repo; experiments/fig_common.py's writer does):\n" \
        + "\n".join(f"{p}: {x}" for p, xs in bad.items() for x in xs)
