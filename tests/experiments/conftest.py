"""fixtures of the study-configuration tests: the default suite.toml as a raw dict, and a parser of a changed copy"""

from __future__ import annotations

import copy
import tomllib

import pytest

from piezostage.experiments.config import default_config_path, parse_config


@pytest.fixture(scope="module")
def raw():
    """the default suite.toml, parsed by tomllib only (a dict to change)"""
    return tomllib.loads(default_config_path().read_text(encoding="utf-8"))


@pytest.fixture
def parse_changed():
    """parse_config of a deep copy of ``raw`` after ``mutate(copy)``"""
    def _parse(raw, mutate):
        d = copy.deepcopy(raw)
        mutate(d)
        return parse_config(d)
    return _parse
