"""The designs by simulation are provided from above the simulator: a family's registry record holds its rule
design (controllers/), ``tuning.family`` the record with tuning's design in place, and the two agree where
they should (the rule design is the design by simulation without its search)."""

import pytest

import piezostage as ps
from piezostage.controllers import registry
from piezostage.controllers.design import design_aismc_rules
from piezostage.tuning import designs

FS = 20e3


def test_the_record_holds_the_rule_design_and_tuning_the_search(twin):
    rule = registry.family("aismc")
    tuned = ps.tuning.family("aismc")
    assert rule.design_function() is design_aismc_rules and tuned.design_function() is ps.design_aismc
    assert not rule.accepts("auto") and tuned.accepts("auto") and tuned.accepts("uncertainty")
    # the rule design is the design by simulation without the search, option for option
    assert rule.design_gains(twin, fs=FS, bandwidth=300.0) == ps.design_aismc(twin, fs=FS, bandwidth=300.0, auto=False)
    assert rule.design_gains(twin, fs=FS, variant="as-written") == ps.design_aismc(twin, fs=FS, variant="as-written")
    # everything else about the family is the record's
    assert (tuned.gains, tuned.controller, tuned.kernel, tuned.label) == (rule.gains, rule.controller, rule.kernel,
                                                                          rule.label)


def test_b3_records_above_the_simulator(twin):
    rule, tuned = registry.family("smc-pi"), ps.tuning.family("smc-pi")
    assert rule.plant_inputs is None and tuned.plant_inputs is not None
    with pytest.raises(ps.ParameterError, match="record must be the open-loop record"):
        rule.design_gains(twin, fs=FS)
    inputs = tuned.plant_inputs(twin, fs=FS, span=(10e-6, 40e-6), seed=0)
    assert rule.design_gains(twin, fs=FS, **inputs).to_dict() == tuned.design_gains(twin, fs=FS).to_dict()


def test_a_family_tuning_provides_nothing_for_is_the_record():
    for name in ("pid", "smc"):
        assert ps.tuning.family(name) is registry.family(name)
    assert [f.name for f in ps.tuning.families()] == list(registry.names())
    with pytest.raises(ps.ParameterError, match="unknown controller"):
        ps.tuning.family("lqg")


def test_provide_attaches_a_design_and_checks_what_it_is_given(monkeypatch):
    monkeypatch.setattr(designs, "_PROVIDED", dict(designs._PROVIDED))

    def tuned_pid(model, *, fs, searched=True):
        """a stand-in design by simulation (``model``, ``fs``, ``searched``)"""
        return ps.design_pid(model, fs=fs)

    ps.tuning.provide("pid", design=tuned_pid)
    assert ps.tuning.family("pid").design_function() is tuned_pid and ps.tuning.family("pid").accepts("searched")
    assert registry.family("pid").design_function() is ps.design_pid      # the record itself is untouched
    with pytest.raises(ps.ParameterError, match="takes functions for design, plant_inputs"):
        ps.tuning.provide("pid", summary=lambda g, m=None: [])
    with pytest.raises(ps.ParameterError, match="takes functions"):
        ps.tuning.provide("pid", design="piezostage.controllers.baselines:design_pid")
    with pytest.raises(ps.ParameterError, match="unknown controller 'lqg'"):
        ps.tuning.provide("lqg", design=tuned_pid)
