"""A rerun of the same study is the same study, file for file: figures, designs, metrics and the
report outside its provenance part (serial or parallel)."""

import shutil

from piezostage.experiments import runner
from piezostage.experiments.config import parse_config
from piezostage.reports.provenance import study_fingerprint


def _config():
    return parse_config({
        "study": {"name": "tiny", "controllers": ["aismc", "pid"], "design_model": "nominal"},
        "robustness": {"enabled": True, "draws": 3},
        "experiment": [{"name": "multi", "reference": {"kind": "multi"}, "duration_s": 0.06, "window_s": 0.03},
                       {"name": "step", "reference": {"kind": "transient"}, "duration_s": 0.03, "window_s": 0.01}]})


def test_reruns_have_the_same_fingerprint(tmp_path):
    runner.run_study(_config(), tmp_path / "a", jobs=1)
    runner.run_study(_config(), tmp_path / "b", jobs=2)
    a, b = study_fingerprint(tmp_path / "a"), study_fingerprint(tmp_path / "b")
    assert {"metrics.json", "designs.json", "report.html", "report.md", "comparison.svg", "tracking-multi.svg",
            "transient.svg", "robustness-cdf.svg"} <= set(a)
    assert a == b
    # the provenance differs (wall times, job count), and lives in run.json and the report's last part only
    assert (tmp_path / "a" / "run.json").read_bytes() != (tmp_path / "b" / "run.json").read_bytes()
    # a changed result file changes the fingerprint; a changed run.json does not
    c = tmp_path / "c"
    shutil.copytree(tmp_path / "a", c)
    (c / "run.json").write_text("{}")
    assert study_fingerprint(c) == a
    svg = (c / "tracking-multi.svg").read_bytes()
    (c / "tracking-multi.svg").write_bytes(svg.replace(b"#d62728", b"#d62729", 1))
    assert study_fingerprint(c)["tracking-multi.svg"] != a["tracking-multi.svg"]
