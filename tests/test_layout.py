"""The package's layers (docs/layout.md): every import points down them, and no module
imports a private module of another package.  Read from the source with ``ast``, so a
lazy import inside a function counts as much as one at the top."""

from __future__ import annotations

import ast
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
SRC = ROOT / "src"

LAYERS = {"maths": 1, "agents": 2, "domains": 3, "runs": 4, "experiments": 5, "frontends": 6}
"""ktdfb's subpackages, bottom up; the root's private modules (``ktdfb._checks``,
``ktdfb._version``) are layer 0, and the root ``ktdfb/__init__.py`` re-exports from above"""


def _modules() -> dict:
    """{module name: path} of every module of the package."""
    out = {}
    for p in sorted((SRC / "ktdfb").rglob("*.py")):
        parts = p.relative_to(SRC).with_suffix("").parts
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = p
    return out


MODULES = _modules()


def _layer(module: str) -> int:
    parts = module.split(".")
    if module == "ktdfb":
        return max(LAYERS.values()) + 1
    if len(parts) == 2 and parts[1] not in LAYERS:
        return 0
    return LAYERS[parts[1]]


def _imports(module: str, path: pathlib.Path):
    """(line, imported module) of every import of the package in ``module``: ``from X
    import a`` imports X.a where that is a module, else X."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] == "ktdfb":
                    yield node.lineno, a.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(base + ([node.module] if node.module else []))
            else:
                base = node.module or ""
            if base.split(".")[0] != "ktdfb":
                continue
            for a in node.names:
                yield node.lineno, f"{base}.{a.name}" if f"{base}.{a.name}" in MODULES else base


def _private_owner(target: str) -> str | None:
    """The package a private module belongs to: ``ktdfb.maths`` for ``ktdfb.maths._special``
    (and for anything under a private name); None where no part of ``target`` is private."""
    parts = target.split(".")
    for i, part in enumerate(parts[1:], start=1):
        if part.startswith("_"):
            return ".".join(parts[:i])
    return None


def test_every_module_belongs_to_a_layer():
    for module in MODULES:
        parts = module.split(".")
        assert module == "ktdfb" or len(parts) == 2 and parts[1].startswith("_") or parts[1] in LAYERS, module


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_point_down_the_layers(module):
    path = MODULES[module]
    for line, target in _imports(module, path):
        if module != "ktdfb":
            assert target != "ktdfb", f"{path.relative_to(ROOT)}:{line} imports the root package"
        assert _layer(target) <= _layer(module), (
            f"{path.relative_to(ROOT)}:{line} imports {target}, a layer above {module}")


@pytest.mark.parametrize("module", sorted(MODULES))
def test_no_private_module_of_another_package_is_imported(module):
    path = MODULES[module]
    for line, target in _imports(module, path):
        owner = _private_owner(target)
        assert owner is None or module == owner or module.startswith(owner + "."), (
            f"{path.relative_to(ROOT)}:{line} imports {target}, private to {owner}")


def test_the_checks_see_what_they_check():
    """The rules catch what they are for (the checker against hand-made cases)."""
    assert _layer("ktdfb.maths.ktd") < _layer("ktdfb.agents.kalman") < _layer("ktdfb.domains.presets")
    assert _layer("ktdfb.runs.session") < _layer("ktdfb.experiments.store") < _layer("ktdfb.frontends.cli")
    assert _layer("ktdfb._checks") == 0
    assert _private_owner("ktdfb.maths._special") == "ktdfb.maths"
    assert _private_owner("ktdfb.domains.envs._octopus_model") == "ktdfb.domains.envs"
    assert _private_owner("ktdfb.maths.tmvn.items") is None
    lazy = ROOT / "src" / "ktdfb" / "frontends" / "cli.py"
    targets = {t for _, t in _imports("ktdfb.frontends.cli", lazy)}
    assert "ktdfb.runs.session" in targets            # imported inside a function
    assert "ktdfb.domains.presets" in targets


def test_benchmarks_and_docs_import_no_test_module():
    """Benchmarks and the docs' scripts use the package (and the tests' independent
    oracles, ``tests/oracles.py``), never a test module."""
    for p in sorted((ROOT / "benchmarks").glob("*.py")) + sorted((ROOT / "docs").glob("*.py")):
        for node in ast.walk(ast.parse(p.read_text(encoding="utf-8"))):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            for n in names:
                assert not n.split(".")[0].startswith(("test_", "conftest")), f"{p.relative_to(ROOT)} imports {n}"


def test_the_store_knows_nothing_of_domains_or_agents():
    """The store keeps and types rows; what a record may hold is the record module's
    (``experiments.records``), which alone looks at agents, domains and variants."""
    targets = {t for _, t in _imports("ktdfb.experiments.store", MODULES["ktdfb.experiments.store"])}
    assert targets <= {"ktdfb.experiments.records", "ktdfb.experiments.analysis"}, targets


def test_the_tables_agent_order_is_the_registrys_agents():
    from ktdfb.agents import AGENTS
    from ktdfb.experiments.cells import AGENTS as ORDER

    assert sorted(ORDER) == sorted(AGENTS) and len(set(ORDER)) == len(ORDER)
