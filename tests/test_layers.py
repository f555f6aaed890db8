"""The layout: every import inside the package runs down the layers of docs/architecture.md (the
table there is read here, so the page and the rule cannot drift apart), and no private name is
imported across packages."""

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PKG = ROOT / "oc_mappo_jax"
HELPERS = {"config_io", "files"}


def allowed_imports() -> dict[str, set[str]]:
    text = (ROOT / "docs" / "architecture.md").read_text()
    block = re.search(r"<!-- layers: .*? -->\n(.*?)<!-- /layers -->", text, re.S).group(1)
    table: dict[str, set[str]] = {}
    for row in block.splitlines()[2:]:
        packages, may = [c.strip() for c in row.strip().strip("|").split("|")]
        names = set(re.findall(r"`(\w+)`", may))
        if may == "every package":
            names = {"*"}
        for p in re.findall(r"`(\w+)`", packages):
            table[p] = names | ({"helpers"} if p not in HELPERS and p != "reference" else set())
    return table


def layer_of(path: Path) -> str:
    rel = path.relative_to(PKG)
    return rel.parts[0] if len(rel.parts) > 1 else rel.stem


def imports_of(path: Path):
    """(module imported, names imported, line) for every import of the package in `path`."""
    here = path.relative_to(ROOT).with_suffix("").parts
    package = here if path.name == "__init__.py" else here[:-1]
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                module = ".".join(base + ((node.module,) if node.module else ()))
            else:
                module = node.module or ""
            if module == "oc_mappo_jax" or module.startswith("oc_mappo_jax."):
                yield module, [a.name for a in node.names], node.lineno
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("oc_mappo_jax."):
                    yield a.name, [], node.lineno


def target_layer(module: str, names: list[str]) -> list[str]:
    parts = module.split(".")[1:]
    if parts:
        return [parts[0]]
    return names  # `from oc_mappo_jax import x`: x is the layer


MODULES = sorted(p for p in PKG.rglob("*.py"))


def test_the_table_names_every_package():
    table = allowed_imports()
    assert {layer_of(p) for p in MODULES} - {"__init__"} <= set(table), "a package missing from architecture.md"


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PKG)))
def test_imports_run_down_the_layers(path):
    table = allowed_imports()
    me = layer_of(path)
    if me == "__init__":
        return
    ok = table[me]
    for module, names, line in imports_of(path):
        for target in target_layer(module, names):
            if target in (me, "__version__") or "*" in ok:
                continue
            allowed = target in ok or (target in HELPERS and "helpers" in ok)
            assert allowed, f"{path.relative_to(ROOT)}:{line}: {me} imports {target} ({module})"


@pytest.mark.parametrize("path", MODULES + sorted((ROOT / "tests").glob("*.py")), ids=lambda p: p.name)
def test_no_private_name_crosses_a_package(path):
    me = layer_of(path) if PKG in path.parents else "tests"
    for module, names, line in imports_of(path):
        target = module.split(".")[1] if "." in module else None
        for n in names:
            if n.startswith("_") and not n.startswith("__") and target != me:
                pytest.fail(f"{path.relative_to(ROOT)}:{line}: imports the private {module}.{n}")
