"""The report's sections, registered in one place.

A section is a :class:`ReportSection`: an id, a title, an order and up to three functions of the
:class:`ReportContext` (the results folder's ``metrics.json``, ``run.json`` and figure files):

* ``body(ctx)`` -> blocks of :mod:`~piezostage.reports.document` (empty: the section is left out);
* ``findings(ctx)`` -> sentences for the summary at the top (each computed from the metrics);
* ``appendix(ctx)`` -> long tables, folded into the appendix.

:func:`register_section` adds one (the built-in ones are in :mod:`~piezostage.reports.study_sections`);
the report lays them out in ``order``, builds the table of contents from their titles and collects
their findings, in the same order, into the summary. See docs/ARCHITECTURE.md, "Report sections".
"""

from __future__ import annotations

import math
from importlib import import_module
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from .experiment_figures import LABELS

__all__ = ["ReportContext", "ReportSection", "register_section", "unregister_section", "report_sections",
           "PROPOSED", "fmt", "ratio_phrase"]

#: the controller the study is about (the paper's AISMC); every other controller is a baseline
PROPOSED = "aismc"


@dataclass(frozen=True)
class ReportContext:
    """What a section may read: the documents of a results folder and its figure files."""

    folder: Path
    metrics: dict
    """metrics.json (the results)"""
    run: dict
    """run.json (the run's provenance and its config)"""
    figures: tuple = ()
    """figure file names present in ``folder``"""
    designs: dict = field(default_factory=dict)
    """designs.json (designed gains), when present"""

    @property
    def records(self) -> list:
        return list(self.metrics.get("experiments") or [])

    def ok(self, experiment: str | None = None, axis: str | None = None, controller: str | None = None,
           metric: str = "e_rms_permille") -> list:
        """records with status ok and a value of ``metric``, filtered"""
        return [r for r in self.records if r.get("status") == "ok" and r.get(metric) is not None
                and (experiment is None or r["experiment"] == experiment) and (axis is None or r["axis"] == axis)
                and (controller is None or r["controller"] == controller)]

    @property
    def controllers(self) -> list:
        """controllers present, in canonical order"""
        present = {r["controller"] for r in self.records}
        return [c for c in LABELS if c in present] + sorted(present - set(LABELS))

    @staticmethod
    def label(controller: str) -> str:
        """the legend name, e.g. 'SMC + inv. PI (B3)'"""
        return LABELS.get(controller, controller)

    @staticmethod
    def short(controller: str) -> str:
        """the name in a sentence: the legend name without '(proposed)'"""
        return LABELS.get(controller, controller).replace(" (proposed)", "")

    @property
    def experiments(self) -> list:
        """experiment names in record order"""
        return list(dict.fromkeys(r["experiment"] for r in self.records))

    def experiment_config(self, name: str) -> dict:
        """the experiment's resolved config (run.json) or {}"""
        for e in (self.run.get("config") or {}).get("experiments") or []:
            if e.get("name") == name:
                return e
        return {}

    def axes(self, experiment: str) -> list:
        return list(dict.fromkeys(r["axis"] for r in self.records if r["experiment"] == experiment))

    def figure(self, stem: str) -> str | None:
        """the file name of figure ``stem`` (any suffix) when it exists"""
        for f in self.figures:
            if Path(f).stem == stem and (self.folder / f).is_file():
                return f
        return None


def _nothing(ctx) -> list:
    return []


@dataclass(frozen=True)
class ReportSection:
    """One part of the report (see the module docstring)."""

    id: str
    """HTML anchor and registry key (lower case, '-' separated)"""
    title: str
    order: float
    """position: the built-in sections use 20 (experiments), 30 (transient), 40 (identification), 45 (loop margins);
    issue 10's robustness fits at 50, learning at 60"""
    body: Callable = _nothing
    findings: Callable = _nothing
    appendix: Callable = _nothing


_SECTIONS: dict = {}


def register_section(section: ReportSection, *, replace: bool = False) -> ReportSection:
    """add ``section`` to every report written from now on; returns it"""
    if not isinstance(section, ReportSection):
        raise TypeError(f"section must be a ReportSection, got {type(section).__name__}")
    if section.id in _SECTIONS and not replace:
        raise ValueError(f"a report section {section.id!r} is already registered (pass replace=True to swap it)")
    _SECTIONS[section.id] = section
    return section


def unregister_section(section_id: str) -> None:
    _SECTIONS.pop(section_id, None)


def report_sections() -> list:
    """the registered sections in report order"""
    import_module(f"{__package__}.study_sections")  # registers the built-in sections
    import_module(f"{__package__}.loop_sections")
    import_module(f"{__package__}.learning_sections")
    import_module(f"{__package__}.robustness_sections")
    import_module(f"{__package__}.compare_sections")

    return sorted(_SECTIONS.values(), key=lambda s: (s.order, s.id))


# ------------------------------------------------------------------------------------------------
# number phrases shared by the sections
# ------------------------------------------------------------------------------------------------
def fmt(v, digits: int = 3) -> str:
    """a number for a table or a sentence: 3 significant digits, no exponent between 1e-3 and 1e5"""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return str(v)
    a = abs(v)
    if a != 0 and (a < 1e-3 or a >= 1e5):
        return f"{v:.{digits - 1}e}"
    if a >= 10 ** digits:
        return f"{v:.0f}"
    s = f"{v:.{digits}g}"
    return s


def ratio_phrase(ours: float, theirs: float) -> str:
    """'3.2× below' / '1.4× above' / 'equal to' for ``ours`` against ``theirs``"""
    if ours <= 0 or theirs <= 0:
        return "not comparable with"
    r = theirs / ours
    if abs(r - 1) < 0.005:
        return "equal to"
    return f"{fmt(r)}× below" if r > 1 else f"{fmt(1 / r)}× above"
