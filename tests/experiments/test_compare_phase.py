"""METHOD as written, side by side (issue 11 item 8): the ``[compare]`` phase of `piezostage reproduce`
(the AISMC as written as an ablation column, the study designed from the nominal model), its suite
keys, and the X-Y coupling proxy of the single-axis experiments (METHOD §6.5 item 8)."""

import copy
import math

import numpy as np
import pytest

from piezostage.controllers.design import VARIANTS
from piezostage.errors import ConfigError
from piezostage.experiments.config import AISMC_VARIANTS, load_config, parse_config
from piezostage.experiments.runner import VARIANT_COLUMNS, coupling_proxy


def _finite(r, keys=("e_rms_permille", "e_max_permille", "e_rms_nm", "e_max_nm")):
    return r["status"] == "ok" and all(isinstance(r[k], float) and math.isfinite(r[k]) and r[k] > 0 for k in keys)


# ------------------------------------------------------------------------------------------------
# suite keys
# ------------------------------------------------------------------------------------------------
def test_the_suite_names_the_variants_of_the_design_function():
    assert AISMC_VARIANTS == VARIANTS
    cfg = load_config()
    assert cfg.compare.aismc_variant == "as-written" and cfg.compare.design_model == "nominal"
    assert cfg.design.aismc.variant == "robust" and cfg.plant.coupling_proxy is True
    assert cfg.to_dict()["compare"]["aismc_variant"] == "as-written"


@pytest.mark.parametrize("mutate, message", [
    (lambda d: d["design"]["aismc"].__setitem__("variant", "paper"),
     "design.aismc.variant must be one of 'robust', 'as-written'; got 'paper'"),
    (lambda d: d["compare"].__setitem__("aismc_variant", "as written"),
     "compare.aismc_variant must be one of 'robust', 'as-written'; got 'as written'"),
    (lambda d: d["compare"].__setitem__("aismc_variant", "robust"),
     "compare.aismc_variant is 'robust', the variant of the study's own AISMC ([design.aismc] variant = 'robust'); "
     "name the other one ('as-written') or leave it out"),
    (lambda d: d["compare"].__setitem__("design_model", "identified"),
     "compare.design_model is 'identified', the study's own design model (study.design_model); name the other one "
     "or leave it out"),
    (lambda d: d["compare"].__setitem__("design_model", "true"),
     "compare.design_model must be one of 'identified', 'nominal'; got 'true'"),
    (lambda d: d["compare"].__setitem__("experiments", ["multi", "sine-3hz"]),
     "compare.experiments names 'sine-3hz', which is not an experiment of this config; experiments: sine-1hz, "
     "sine-5hz, sine-10hz, sine-20hz, sine-50hz, multi, transient-lqr, transient-fixed-time, coupling-xyz, "
     "payload-x1, payload-x1.25, payload-x1.5, payload-x1.75, payload-x2, grip-release"),
    (lambda d: d["plant"].__setitem__("coupling_proxy", "yes"), "plant.coupling_proxy must be true or false, got 'yes' (str)"),
])
def test_bad_compare_keys_name_key_rule_and_value(raw, mutate, message, parse_changed):
    with pytest.raises(ConfigError) as info:
        parse_changed(raw, mutate)
    assert str(info.value) == message


def test_the_main_variant_can_be_as_written(raw, parse_changed):
    """[design.aismc] variant = "as-written" makes the study's AISMC the paper's; the column is then the robust one"""
    cfg = parse_changed(raw, lambda d: (d["design"]["aismc"].__setitem__("variant", "as-written"),
                                 d["compare"].__setitem__("aismc_variant", "robust")))
    assert cfg.experiment("multi").aismc.variant == "as-written" and cfg.compare.aismc_variant == "robust"


# ------------------------------------------------------------------------------------------------
# the coupling proxy (METHOD §6.5 item 8)
# ------------------------------------------------------------------------------------------------
def test_coupling_proxy_is_kappa_k_times_the_y_reference(raw, parse_changed):
    cfg = parse_config(copy.deepcopy(raw))
    exp = cfg.experiment("sine-10hz")
    stage = cfg.stage()
    force, proxied = coupling_proxy(cfg, exp, stage)
    assert proxied == {"x": ["y"]}
    n = int(round(exp.duration * cfg.fs))
    t = np.arange(n) / cfg.fs
    r_y = exp.reference.signal(np.pi / 2)(t)  # Y 90 degrees later (METHOD §6.1)
    kap = stage.coupling_matrix()[0, 1]
    assert kap == pytest.approx(0.01)
    np.testing.assert_allclose(force[:, 0], kap * stage.true_params("x").k * r_y, rtol=1e-12)
    assert not np.allclose(r_y, exp.reference.signal()(t))
    # X and Y co-simulated: no proxy; switched off, or no coupling in the plant: none
    assert coupling_proxy(cfg, cfg.experiment("coupling-xyz"), stage) == (None, {})
    off = parse_changed(raw, lambda d: d["plant"].__setitem__("coupling_proxy", False))
    assert coupling_proxy(off, off.experiment("sine-10hz"), off.stage()) == (None, {})
    ideal = parse_changed(raw, lambda d: d["plant"].__setitem__("preset", "ideal"))
    assert coupling_proxy(ideal, ideal.experiment("sine-10hz"), ideal.stage()) == (None, {})


# ------------------------------------------------------------------------------------------------
# the quick study's [compare] outputs (the shared `reproduce --quick` run of tests/conftest.py)
# ------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def quick(quick_study):
    return quick_study


def test_as_written_column_is_computed_through_the_same_experiments(quick):
    m = quick["metrics"]
    av = m["compare"]["aismc_variant"]
    column, label = VARIANT_COLUMNS["as-written"]
    assert (av["variant"], av["column"], av["label"]) == ("as-written", column, label)
    main = {(r["experiment"], r["axis"]): r for r in m["experiments"] if r["controller"] == "aismc"}
    recs = {(r["experiment"], r["axis"]): r for r in av["records"]}
    assert set(recs) == set(main)  # every experiment the AISMC runs, every axis
    for key, r in recs.items():
        assert r["controller"] == column and r["family"] == "aismc" and _finite(r), r
        assert r["seed"] == main[key]["seed"]  # same noise draw
    # computed, not copied: the as-written design differs, and so do its errors
    assert all(recs[k]["e_rms_permille"] != main[k]["e_rms_permille"] for k in recs)
    assert recs[("transient-lqr", "x")]["settling_ms"] > main[("transient-lqr", "x")]["settling_ms"]
    for d in av["designs"].values():
        g = d["gains"]
        assert d["error"] is None and g["variant"] == "as-written"
        assert g["lag_compensation"] == 0.0 and g["layer_lag"] == 0.0 and g["k_adapt"] == 0.0


def test_nominal_design_variant_holds_every_controller(quick):
    m = quick["metrics"]
    dm = m["compare"]["design_model"]
    assert dm["design_model"] == "nominal" and dm["of"] == "identified"
    assert dm["experiments"] == ["sine-10hz", "multi", "transient-lqr"]  # those of the quick suite
    assert all(err is None for err in dm["designs"].values())
    got = {(r["experiment"], r["controller"]) for r in dm["records"]}
    controllers = {r["controller"] for r in m["experiments"]}
    assert got == {(e, c) for e in dm["experiments"] for c in controllers}
    assert all(_finite(r) for r in dm["records"])
    main = {(r["experiment"], r["controller"]): r["e_rms_permille"] for r in m["experiments"] if r["axis"] == "x"}
    assert any(r["e_rms_permille"] != main[(r["experiment"], r["controller"])] for r in dm["records"])


def test_report_shows_the_column_and_the_variant(quick):
    md = (quick["out"] / "report.md").read_text(encoding="utf-8")
    html = (quick["out"] / "report.html").read_text(encoding="utf-8")
    label = VARIANT_COLUMNS["as-written"][1]
    head = next(line for line in md.splitlines() if line.startswith("| experiment | axis | AISMC (proposed) | PID"))
    assert head.rstrip(" |").endswith(f"{label.split(' (')[0]} (ablation)")  # short; the caption has the full name
    assert f"the ablation column is {label}" in md
    for text in (md, html):
        assert "METHOD as written, side by side" in text and "designed from nominal RMS / max" in text
    assert f"**{label}**" in md  # the finding in the summary
    section = md[md.index("## METHOD as written, side by side"):]
    assert f"*{label} (rule bandwidth" in section and "*Designed from the nominal model" in section  # the readings
    # the terminal table (reproduce prints it): the column, a value in every row
    from piezostage.reports.report import comparison_table

    m = quick["metrics"]
    header, rows = comparison_table(m["experiments"], short=True, ablation=m["compare"]["aismc_variant"]["records"])
    assert header[-1] == "aismc-as-written" and len(header) == 2 + 4 + 1
    assert all(row[-1] not in ("", "failed") for row in rows)


def test_single_axis_runs_carry_the_coupling_proxy(quick):
    for r in quick["metrics"]["experiments"]:
        if r["experiment"] == "coupling-xyz":
            assert "coupling_proxy" not in r
        elif r["axis"] == "x":
            assert r["coupling_proxy"] == ["y"], r["experiment"]
