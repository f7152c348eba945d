"""The curated public API: every exported name exists; deploy/ and scale/ load on first use."""

import subprocess
import sys

import piezostage as ps


def test_every_exported_name_exists():
    missing = [name for name in ps.__all__ if not hasattr(ps, name)]
    assert missing == []


def test_deploy_and_scale_load_on_first_use():
    code = ("import sys, piezostage as ps; "
            "assert 'piezostage.deploy' not in sys.modules and 'piezostage.scale' not in sys.modules; "
            "assert callable(ps.deploy.export_c) and callable(ps.scale.monte_carlo); "
            "assert 'piezostage.deploy' in sys.modules and 'piezostage.scale' in sys.modules; "
            "assert 'piezostage.analysis' not in sys.modules and callable(ps.analysis.loop_analysis)")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_unknown_attribute_is_an_attribute_error():
    try:
        ps.no_such_thing  # noqa: B018
    except AttributeError as exc:
        assert "no_such_thing" in str(exc)
    else:
        raise AssertionError("no AttributeError")
