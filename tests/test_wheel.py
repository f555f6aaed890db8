"""The released package is complete: `python -m build --wheel` makes a wheel that carries every file
of the package, and installed into a fresh virtual environment (the dependencies reused from this
one, the wheel alone installed) it trains from a directory outside the repository. The release files
agree on the version."""

import os
import re
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import yaml

import oc_mappo_jax
from helpers import RELIABILITY_FLAGS as FLAGS  # the same trainer: a warm compile cache serves both tests

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = "oc_mappo_jax"


def tracked_files() -> list[str]:
    """The repository's files as a fresh clone has them (git's list; without git, the tree minus
    caches and build outputs)."""
    try:
        out = subprocess.run(["git", "-C", str(ROOT), "ls-files", "-z"], capture_output=True, check=True).stdout
        return [f for f in out.decode().split("\0") if f and (ROOT / f).is_file()]
    except (OSError, subprocess.CalledProcessError):
        skip = {"__pycache__", ".git", "build", "dist", ".venv"}
        return [str(p.relative_to(ROOT)) for p in ROOT.rglob("*")
                if p.is_file() and not skip & set(p.relative_to(ROOT).parts) and p.suffix != ".pyc"
                and not any(part.endswith(".egg-info") for part in p.parts)]


def package_files(files: list[str]) -> set[str]:
    return {f for f in files if f.startswith(f"{PACKAGE}/")}


def build_wheel(tmp_path: Path) -> Path:
    """The wheel of a clean copy of the checkout's top-level files and package (a stale build/ in the
    checkout would lend the wheel files that the package data no longer names)."""
    src = tmp_path / "src"
    files = tracked_files()
    for f in files:
        if "/" not in f or f.startswith(f"{PACKAGE}/"):
            (src / f).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / f, src / f)
    dist = tmp_path / "dist"
    r = subprocess.run([sys.executable, "-m", "build", "--wheel", "--outdir", str(dist), str(src)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    (wheel,) = dist.glob("*.whl")
    return wheel


def test_the_wheel_ships_every_package_file_and_trains_from_a_fresh_venv(tmp_path):
    wheel = build_wheel(tmp_path)
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
        (metadata,) = [n for n in names if n.endswith(".dist-info/METADATA")]
        meta = z.read(metadata).decode()
    missing = sorted(package_files(tracked_files()) - names)
    assert not missing, f"the wheel lacks package files: {missing}"
    assert f"{PACKAGE}/py.typed" in names
    assert re.search(rf"^Version: {re.escape(oc_mappo_jax.__version__)}$", meta, re.M), meta[:400]
    assert re.search(r"^License-Expression: MIT$", meta, re.M)
    assert any(n.endswith(".dist-info/licenses/LICENSE") for n in names)

    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", "--without-pip", str(venv)], check=True)
    py = venv / "bin" / "python"
    # the child sees neither this checkout (no PYTHONPATH, a working directory outside it) nor, since
    # the venv's site-packages come first, an editable install of the package in the base environment
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    env["OC_MAPPO_COMPILE_CACHE"] = os.environ.get("OC_MAPPO_TEST_CACHE", str(ROOT / ".xla-cache-tests"))
    work = tmp_path / "work"
    work.mkdir()

    def run(*argv, **kw):
        r = subprocess.run(argv, cwd=work, env=env, capture_output=True, text=True, **kw)
        assert r.returncode == 0, f"{argv[:4]} exited {r.returncode}:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
        return r.stdout

    run(str(py), "-m", "pip", "install", "-q", "--no-deps", "--no-index", "--no-compile", str(wheel))
    where = run(str(py), "-c", f"import {PACKAGE}; print({PACKAGE}.__file__, {PACKAGE}.__version__)").split()
    assert Path(where[0]).is_relative_to(venv), f"the venv imports {where[0]}, not the wheel's copy"
    assert where[1] == oc_mappo_jax.__version__

    out = work / "run"
    run(str(venv / "bin" / "oc-mappo"), "train", "--preset", "quick", *FLAGS, "--out", str(out), timeout=240)
    for name in ("config.json", "metrics.jsonl", "summary.json", "plan.json", "tracks.png"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    assert (out / "checkpoints").is_dir()


def test_the_release_files_agree_on_the_version():
    version = oc_mappo_jax.__version__
    cff = yaml.safe_load((ROOT / "CITATION.cff").read_text())
    assert cff["cff-version"] == "1.2.0" and str(cff["version"]) == version
    assert cff["license"] == "MIT" and "MIT License" in (ROOT / "LICENSE").read_text()
    paper = cff["preferred-citation"]
    assert paper["doi"] == "10.3390/drones8060214" and paper["authors"][0]["family-names"] == "Wei"
    changelog = (ROOT / "CHANGELOG.md").read_text()
    assert "## [Unreleased]" in changelog and re.search(rf"^## \[{re.escape(version)}\] - \d{{4}}-\d\d-\d\d$",
                                                          changelog, re.M)
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert "version" not in project and "version" in project["dynamic"], "pyproject.toml writes its own version"
