"""The layer order of the package (docs/ARCHITECTURE.md) is enforced: import-linter's contracts in
pyproject.toml hold, and no sub-package imports one above it (a cycle between sub-packages would
break a layers contract, so none exists outside the contract's listed exceptions)."""

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_import_linter_contracts_hold(monkeypatch, capsys):
    cli = pytest.importorskip("importlinter.cli")
    monkeypatch.chdir(ROOT)
    code = cli.lint_imports(config_filename=str(ROOT / "pyproject.toml"), no_cache=True, no_logo=True)
    out = capsys.readouterr().out
    assert code == 0, out
    assert "Contracts: 1 kept, 0 broken" in out or "1 kept" in out


def test_the_contract_catches_an_upward_import():
    """a contract that cannot fail is no contract: one extra upward import (models -> experiments) is found"""
    import grimp

    graph = grimp.build_graph("piezostage", cache_dir=None)
    layers = ("piezostage.experiments", "piezostage.models")
    assert not graph.find_illegal_dependencies_for_layers(layers=layers)
    graph.add_import(importer="piezostage.models.params", imported="piezostage.experiments.runner")
    assert graph.find_illegal_dependencies_for_layers(layers=layers)
