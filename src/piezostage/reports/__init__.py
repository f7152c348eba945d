"""Figures and reports (matplotlib is imported lazily, only when a figure is drawn).

The study report is assembled from registered sections (:mod:`~piezostage.reports.sections`);
:func:`~piezostage.reports.report.write_report` writes it, :func:`~piezostage.reports.provenance.study_fingerprint`
says whether two results folders hold the same study.
"""
