"""Offline analysis of recorded runs (ROS-free): bag -> aligned arrays -> Table V, re-estimation, report.

:func:`load_run` reads a rosbag2 bag into a :class:`RunData`; :func:`analyze` computes the paper's Table V
(the metric functions of `flexlink simulate`) and, on request, the offline ESO re-estimation;
:func:`write_report` writes figures and a Markdown report. `flexlink analyze` is :mod:`.command`.
The names load on first use (PEP 562), so the command's parser costs no matplotlib.
"""

from __future__ import annotations

from flexlink._lazy import exports

_FROM = {
    "flexlink.analysis.errors": ("AnalysisError",),
    "flexlink.analysis.evaluate": ("Result", "analyze"),
    "flexlink.analysis.load": ("ParameterChange", "RunData", "Series", "load_run"),
    "flexlink.analysis.report": ("write_report",),
}
__all__, __getattr__ = exports("flexlink.analysis", _FROM)
