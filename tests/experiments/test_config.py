"""The experiment suite as data: the shipped suite.toml, validation messages, the reachable band."""

import copy
import math

import pytest

from piezostage.errors import ConfigError
from piezostage.experiments.config import (CONTROLLERS, check_reachable, derived_seed,
                                           load_config, parse_config)


def test_shipped_suite_is_the_papers_study():
    c = load_config()
    names = [e.name for e in c.experiments]
    assert names == ["sine-1hz", "sine-5hz", "sine-10hz", "sine-20hz", "sine-50hz", "multi", "transient-lqr",
                     "transient-fixed-time", "coupling-xyz", "payload-x1", "payload-x1.25", "payload-x1.5",
                     "payload-x1.75", "payload-x2", "grip-release"]
    freqs = [e.reference.frequency for e in c.experiments if e.reference.kind == "sine" and e.axes == ("x",)
             and not e.realism]
    assert freqs == [1.0, 5.0, 10.0, 20.0, 50.0]
    # METHOD §6.1 durations and windows
    assert [(e.duration, e.window) for e in c.experiments[:6]] == [(1.5, 1.0), (0.5, 0.2), (0.3, 0.1), (0.2, 0.1),
                                                                    (0.2, 0.1), (0.75, 0.5)]
    assert [n for n in names if n.startswith("multi")] == ["multi"]
    assert c.controllers == CONTROLLERS
    assert c.design_model == "identified" and c.plant.model == "twin" and c.plant.preset == "full"
    assert c.identification.excitations == ("paper-sine", "paper-multi")
    modes = {e.name: e.aismc.mode for e in c.experiments}
    assert modes["transient-lqr"] == "lqr" and modes["transient-fixed-time"] == "fixed-time"
    cp = c.experiment("coupling-xyz")
    assert cp.axes == ("x", "y", "z") and cp.phase == {"y": pytest.approx(math.pi / 2)}
    assert c.stage().realism.mismatch is not None and c.stage().realism.noise_rms == 2e-9
    check_reachable(c)
    # the robustness experiments (issue 10): a payload of x1 to x2 the true moving mass, an object of 0.3 k
    true_m = c.stage().true_params("x").m
    factors = [(true_m + c.stage(e.realism).realism.payload_mass) / true_m for e in c.experiments
               if e.name.startswith("payload-")]
    assert factors == pytest.approx([1.0, 1.25, 1.5, 1.75, 2.0])
    grip = c.stage(c.experiment("grip-release").realism).realism
    assert grip.contact_stiffness == 0.3 and 10e-6 < grip.contact_position < 30e-6


def test_quick_keeps_multi_and_shortens_the_rest():
    c = load_config()
    q = c.for_quick()
    assert q.quick and not c.quick
    assert q.experiment("multi") == c.experiment("multi")
    m = q.experiment("multi")
    assert (m.axes, m.duration, m.window) == (("x",), 0.75, 0.5)
    sines = [e for e in q.experiments if e.reference.kind == "sine" and e.axes == ("x",)]
    assert 1 <= len(sines) < 5
    for e in q.experiments:
        if e.name != "multi":
            full = c.experiment(e.name)
            assert e.duration <= full.duration and e.window <= full.window
            assert (e.duration, e.window) != (full.duration, full.window)
    assert {"transient-lqr", "transient-fixed-time", "coupling-xyz"} <= {e.name for e in q.experiments}
    # the identification (hence the design model) is the full study's, so multi gives the same numbers
    assert q.identification == c.identification
    assert q.for_quick() is q


def test_quick_identification_override(raw):
    raw = copy.deepcopy(raw)
    raw["quick"]["identification_duration_s"] = 0.5
    q = parse_config(raw).for_quick()
    assert q.identification.duration == 0.5


def test_seeds_are_derived_stably():
    c = load_config()
    seeds = [e.seed for e in c.experiments]
    assert len(set(seeds)) == len(seeds)
    assert c.experiment("multi").seed == derived_seed(0, "multi") == load_config().experiment("multi").seed
    assert derived_seed(1, "multi") != derived_seed(0, "multi")


@pytest.mark.parametrize("mutate, match", [
    (lambda d: d.__setitem__("colour", 1), r"unknown key 'colour' in the config file \(top level\); allowed keys: study, "),
    (lambda d: d["study"].__setitem__("fs", 1e4), r"unknown key 'fs' in \[study\]; allowed keys: name, fs_hz"),
    (lambda d: d["experiment"][0].__setitem__("durations_s", 1.0),
     r"unknown key 'durations_s' in experiment 'sine-1hz'; allowed keys: name, reference, duration_s"),
    (lambda d: d["experiment"][0]["reference"].__setitem__("freq", 1.0),
     r"unknown key 'freq' in experiment 'sine-1hz'.reference; allowed keys: kind, frequency_hz, span_um, bias_um"),
    (lambda d: d["plant"]["realism"].__setitem__("noise", 1e-9), r"unknown key 'noise' in \[plant.realism\]; allowed keys: noise_rms"),
    (lambda d: d["study"].__setitem__("controllers", ["aismc", "lqg"]),
     r"unknown controller 'lqg' in study.controllers; known controllers: aismc, pid, smc, smc-pi"),
    (lambda d: d["experiment"][5].__setitem__("controllers", ["pid", "h-infinity"]),
     r"unknown controller 'h-infinity' in experiment 'multi'.controllers"),
    (lambda d: d["experiment"][1].__setitem__("duration_s", -1.0), r"experiment 'sine-5hz'.duration_s must be > 0, got -1"),
    (lambda d: d["experiment"][1].__setitem__("window_s", 0.8), r"window_s \(0.8 s\) must not exceed duration_s \(0.5 s\)"),
    (lambda d: d["experiment"][1].__setitem__("duration_s", "long"), r"duration_s must be a number, got 'long' \(str\)"),
    (lambda d: d["experiment"][2]["reference"].__setitem__("kind", "square"), r"reference.kind must be one of 'sine', 'multi', 'transient'"),
    (lambda d: d["experiment"][8].__setitem__("phase_deg", {"q": 90}), r"unknown key 'q' in experiment 'coupling-xyz'.phase_deg"),
    (lambda d: d["experiment"][0].__setitem__("phase_deg", {"y": 90}), r"axis 'y', which the experiment does not drive"),
    (lambda d: d["experiment"][0].__setitem__("axes", ["x", "w"]), r"unknown axis 'w'"),
    (lambda d: d["experiment"][1].__setitem__("name", "sine-1hz"), r"experiment name 'sine-1hz' is used twice"),
    (lambda d: d["quick"].__setitem__("experiments", ["multi", "sine-2hz"]), r"quick.experiments names 'sine-2hz'"),
    (lambda d: d["experiment"][6]["aismc"].__setitem__("mode", "h2"), r"aismc.mode must be one of 'lqr', 'fixed-time'"),
    (lambda d: d["study"].__setitem__("fs_hz", 500.0), r"study.fs_hz must be >= 1000, got 500"),
    (lambda d: d["plant"].__setitem__("preset", "realistic"), r"plant.preset must be one of 'full', 'ideal'"),
    (lambda d: d["plant"].__setitem__("model", "no/such/MODEL.json"), r"model file 'no/such/MODEL.json' does not exist"),
    (lambda d: d.__delitem__("experiment"), r"missing the required key 'experiment'"),
])
def test_bad_configs_name_the_key(raw, mutate, match, parse_changed):
    with pytest.raises(ConfigError, match=match):
        parse_changed(raw, mutate)


@pytest.mark.parametrize("mutate, message", [
    (lambda d: d["study"].__setitem__("substeps", 10.0), "study.substeps must be an integer, got 10.0 (float)"),
    (lambda d: d["study"].__setitem__("fs_hz", True), "study.fs_hz must be a number, got True (bool)"),
    (lambda d: d["study"].__setitem__("fs_hz", "20000"), "study.fs_hz must be a number, got '20000' (str)"),
    (lambda d: d["study"].__setitem__("fs_hz", math.nan), "study.fs_hz must be finite, got nan (float)"),
    (lambda d: d["study"].__setitem__("controllers", []), "study.controllers must be a non-empty list, got [] (list)"),
    (lambda d: d["study"].__setitem__("controllers", "pid"), "study.controllers must be a list, got 'pid' (str)"),
    (lambda d: d["study"].__setitem__("controllers", ["pid", "pid"]), "study.controllers lists controller 'pid' twice"),
    (lambda d: d["plant"]["realism"].__setitem__("delay_samples", 9), "plant.realism.delay_samples must be <= 7, got 9"),
    (lambda d: d["plant"]["realism"].__setitem__("creep_tau", [1.0]),
     "plant.realism.creep_tau must be a list of 2 values, got (1.0,) (tuple)"),
    (lambda d: d["plant"]["realism"].__setitem__("mismatch", {"k": -1.0}),
     "plant.realism.mismatch.k must be >= -0.9, got -1"),
    (lambda d: d["plant"]["realism"].__setitem__("mismatch", "yes"),
     "plant.realism.mismatch must be a table (key = value pairs), got 'yes' (str)"),
    (lambda d: d["experiment"][0]["reference"].__delitem__("frequency_hz"),
     "experiment 'sine-1hz'.reference is missing the required key 'frequency_hz'"),
    (lambda d: d["experiment"][0]["reference"].__delitem__("kind"),
     "experiment 'sine-1hz'.reference is missing the required key 'kind'"),
    (lambda d: d["experiment"][0].__setitem__("reference", "sine"),
     "experiment 'sine-1hz'.reference must be a table (key = value pairs), got 'sine' (str)"),
    (lambda d: d["experiment"][0].__delitem__("window_s"), "experiment 'sine-1hz' is missing the required key 'window_s'"),
    (lambda d: d["experiment"][0].__setitem__("name", "a b"),
     "experiment 'a b'.name must be a plain file-name-safe word like 'sine-10hz', got 'a b'"),
    (lambda d: d["experiment"][0].__setitem__("name", 3), "[[experiment]] #1.name must be a string, got 3 (int)"),
    (lambda d: d.__setitem__("experiment", []), "the config needs at least 1 [[experiment]] table"),
    (lambda d: d.__setitem__("experiment", {"name": "x"}), "experiment must be a list of [[experiment]] tables, got {'name': 'x'} (dict)"),
    # [design.aismc] and the experiment's own aismc table are checked together
    (lambda d: d["experiment"][7]["aismc"].__setitem__("tau_min_s", 0.003),
     "experiment 'transient-fixed-time'.aismc: tau_min_s (0.003) must be smaller than T_f_s (0.002)"),
    (lambda d: d["identification"].__setitem__("design_record", "chirp"),
     "identification.design_record must be one of the recorded excitations ('paper-sine', 'paper-multi'); got 'chirp'"),
    (lambda d: d["identification"].__setitem__("excitations", ["chirp"]),
     "unknown excitation 'chirp' in identification.excitations; known excitations: paper-sine, paper-multi"),
    (lambda d: d["experiment"][2]["quick"].__setitem__("window_s", 0.5),
     "experiment 'sine-10hz'.quick: window_s (0.5 s) must not exceed duration_s (0.2 s)"),
    (lambda d: d["experiment"][5].__setitem__("phase_deg", {"x": 10}),
     "experiment 'multi'.phase_deg only applies to 'sine' references, not 'multi'"),
    (lambda d: d["experiment"][5].__setitem__("realism", {"noise_rms": -1.0}),
     "experiment 'multi'.realism.noise_rms must be >= 0, got -1"),
    (lambda d: d["experiment"][0].__setitem__("seed", -3), "experiment 'sine-1hz'.seed must be >= 0, got -3"),
])
def test_messages_name_key_rule_and_value(raw, mutate, message, parse_changed):
    with pytest.raises(ConfigError) as info:
        parse_changed(raw, mutate)
    assert str(info.value) == message


def test_each_default_is_declared_once_per_reference_kind():
    def suite(ref):
        return parse_config({"experiment": [{"name": "e", "reference": ref, "duration_s": 0.1, "window_s": 0.05}]})

    multi = suite({"kind": "multi"}).experiments[0].reference
    transient = suite({"kind": "transient"}).experiments[0].reference
    sine = suite({"kind": "sine", "frequency_hz": 5.0}).experiments[0].reference
    assert (multi.amplitude, multi.bias) == (5e-6, 10e-6)
    assert (transient.amplitude, transient.mean, transient.frequency) == (10e-6, 20e-6, 10.0)
    assert (sine.span, sine.bias) == (20e-6, 10e-6)
    assert suite({"kind": "transient"}).experiments[0].to_dict()["reference"] == {
        "kind": "transient", "mean_um": 20.0, "amplitude_um": 10.0, "frequency_hz": 10.0}
    # keys of another kind are unknown here, not silently ignored
    with pytest.raises(ConfigError, match=r"unknown key 'span_um' in experiment 'e'.reference; allowed keys: kind, "
                                          r"amplitude_um, bias_um"):
        suite({"kind": "multi", "span_um": 20.0})


def test_controller_kinds_come_from_one_list(raw, parse_changed):
    """a controller family added to the registry is accepted (and run by default) with no change here"""
    import dataclasses

    from piezostage.controllers import registry
    from piezostage.controllers.pid import PID, PIDGains

    class ExtraGains(PIDGains):
        pass

    class Extra(PID):
        pass

    with pytest.raises(ConfigError, match="unknown controller 'extra'"):
        parse_changed(raw, lambda d: d["study"].__setitem__("controllers", ["aismc", "extra"]))
    with registry.registered(dataclasses.replace(registry.family("pid"), name="extra", gains=ExtraGains,
                                                 controller=Extra)):
        c = parse_changed(raw, lambda d: d["study"].__setitem__("controllers", ["aismc", "extra"]))
        assert c.experiment("multi").controllers == ("aismc", "extra")
        assert parse_config({"experiment": raw["experiment"][:1]}).controllers == CONTROLLERS + ("extra",)


def test_realism_switches(raw, parse_changed):
    def ideal_plus_noise(d):
        d["plant"]["preset"] = "ideal"
        d["plant"]["realism"] = {"noise_rms": 1e-9, "mismatch": True}

    c = parse_changed(raw, ideal_plus_noise)
    r = c.stage().realism
    assert r.noise_rms == 1e-9 and r.mismatch is not None and r.amp_bandwidth == 0.0
    c = parse_changed(raw, lambda d: d["plant"]["realism"].update({"mismatch": False, "delay_samples": 2}))
    assert c.stage().realism.mismatch is None and c.stage().realism.delay_samples == 2
    c = parse_changed(raw, lambda d: d["plant"]["realism"].update({"mismatch": {"k": -0.1}}))
    assert c.stage().true_params("x").k == pytest.approx(5.5e6 * 0.9)
    with pytest.raises(ConfigError, match=r"unknown key 'kk' in \[plant.realism.mismatch\]; allowed keys: m, k, b"):
        parse_changed(raw, lambda d: d["plant"]["realism"].update({"mismatch": {"kk": -0.1}}))
    c = parse_changed(raw, lambda d: d["experiment"][0].update({"realism": {"noise_rms": 0.0}}))
    assert c.stage(c.experiments[0].realism).realism.noise_rms == 0.0


def test_references_outside_the_band_are_refused(raw, parse_changed):
    low = parse_changed(raw, lambda d: d["experiment"][2]["reference"].update({"bias_um": 2.0}))
    with pytest.raises(ConfigError, match=r"experiment 'sine-10hz': the reference on axis x spans 2.00 to 22.00 um, "
                                          r"outside the stage's reachable band 7.27 to 8\d.\d\d um"):
        check_reachable(low)
    high = parse_changed(raw, lambda d: d["experiment"][5]["reference"].update({"amplitude_um": 13.0}))
    with pytest.raises(ConfigError, match=r"experiment 'multi'.*P4"):
        check_reachable(high)


def test_file_errors(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[study\nname = 1\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(bad)
    with pytest.raises(ConfigError, match="is a folder"):
        load_config(tmp_path)


def test_round_trip_to_dict(raw):
    c = load_config()
    d = c.to_dict()
    assert d["experiments"][5]["reference"] == {"kind": "multi", "amplitude_um": 5.0, "bias_um": 10.0}
    assert d["experiments"][7]["aismc"] == {"mode": "fixed-time", "T_f_s": 0.002, "tau_min_s": 0.0005,
                                            "fixed_time_bandwidth_hz": 150.0, "variant": "robust"}


def test_aismc_mode_reads_the_old_spelling():
    from piezostage.experiments.config import AISMCOptions

    assert AISMCOptions.model_validate({"mode": "fixed_time"}).mode == "fixed-time"
    assert AISMCOptions.model_validate({"mode": "fixed-time"}).mode == "fixed-time"
