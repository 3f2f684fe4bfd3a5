"""The paper's Sections 4-5 side by side with ours: Tables II-VI, Figs. 3-8 and 12, a verdict per claim.

Every simulated row is :func:`flexlink.sim.run` with the parameters printed next to it (``flexlink simulate
--preset P NAME=VALUE ...`` gives the same numbers), in three rows per quantity: the paper's printed value,
ours with the paper's parameters (the ``paper`` preset: the corrected law, eq. 24 as in
:mod:`flexlink.control.laws`) and ours with the default set. Runs go to a process pool (``jobs``); the
graph runs (the Table V check through the lockstep graph, Fig. 12 on the virtual rig) go one at a time
after it, through ``flexlink launch`` in a child process, so this module imports no ROS.

The paper's two simulated cases, as it describes them (Section 4):

- f = f_hat, b = b_hat (Tables II-V, Figs. 3-6, 8): the Table I arm, no disturbance, no noise.
- f != f_hat, b != b_hat (Table VI, Fig. 7): a random hub torque disturbance (the paper's ``randn``; its
  size is not printed: :data:`UNCERTAIN` takes 0.05 N m, seed 1) and a true b away from b_hat: the hub
  inertia I_M 15 % above Table I gives b = 41.2, 0.88 b_hat of the default set, inside its [b_min, b_max]
  (with the paper's set b_hat = 0.22 is 190 times too small anyway: A2 fails, DESIGN §3).

The paper's tables are transcribed in :data:`PAPER` with their scale factors (Table II x10^3 rad, Table IV
urad); its modal coordinates are in rad where ours are metres of tip deflection (docs/paper.md), so modal
rows compare only in trend. Verdicts are computed from the rows (:func:`verdicts`); the paper's own numbers
are checked against each other too (:func:`paper_contradictions`).

The package, by idea: :mod:`.paper` (the printed values), :mod:`.runs` (the run plan, its execution and the
graph runs), :mod:`.claims` (a verdict per claim, the paper's contradictions), :mod:`.tables` (the tables
and their text), :mod:`.command` (one reproduction: :func:`reproduce`) and :mod:`.report` (report.md and the
figures). The names below load on first use (PEP 562), so the `flexlink` command's parser costs no numpy.
"""

from __future__ import annotations

from flexlink._lazy import exports

_FROM = {
    "flexlink.reproduce.paper": ("LAW_TITLE", "PAPER", "TABLE_OF", "TABLE_SCALE", "TABLE_UNIT", "UNCERTAIN",
                                 "WHAT"),
    "flexlink.reproduce.runs": ("GraphRun", "Run", "execute", "fig12", "lockstep_check", "plan", "run_all"),
    "flexlink.reproduce.claims": ("Verdict", "paper_contradictions", "verdicts"),
    "flexlink.reproduce.tables": ("TEXT_WIDTH", "graph_table", "metric_table", "sweep_table", "text_table"),
    "flexlink.reproduce.command": ("Reproduction", "reproduce"),
    "flexlink.reproduce.report": ("write_report",),
}
__all__, __getattr__ = exports("flexlink.reproduce", _FROM)
