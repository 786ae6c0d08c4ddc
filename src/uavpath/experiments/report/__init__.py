"""The report of a benchmark results folder: ``report.md`` and a self-contained ``report.html``.

``uavpath report RESULTS_DIR`` runs :func:`write`. It reads what ``uavpath benchmark`` wrote
(``benchmark.json`` and one ``trials/<algo>-<scenario>-s<seed>/`` folder per trial, holding
``result.json`` or ``error.json`` and the training log ``run/episodes.csv.gz``, or ``run/episodes.csv``
for a trial stopped before its end) and writes, with the same content in both files:

* what was run (algorithms, seeds, budget, machine, versions), which trials finished or failed,
  and the commands that reproduce the folder and the report;
* Tables 2 and 3 of the paper: our mean over seeds with a 95% stratified-bootstrap interval
  (:mod:`uavpath.experiments.stats`) beside the paper's number (:mod:`uavpath.experiments.paper`);
* aggregates over the evaluation scenarios (mean and IQM of SR, probability of improvement of
  I-TD3, a performance profile), the training curves of Figs. 9 and 10, the time to a good
  policy, the critics' Q-value bias and a typical successful trajectory (Fig. 11);
* one verdict per claim of the paper: "holds", "does not hold", "not resolved at N seeds" or
  "not tested", from bootstrap intervals and p-values of differences, corrected over all of the
  report's comparisons by Holm-Bonferroni (:func:`uavpath.experiments.stats.holm`).

Figures are PNGs under ``<out>/figures/``; the markdown links them, the HTML embeds them as
``data:`` URIs. Every part copes with one seed, missing algorithms or scenarios, failed or
unfinished trials, empty learning curves and null measures: it says what it could not show.

The modules, one concept each: :mod:`~uavpath.experiments.report.results` (the folder, read),
:mod:`~uavpath.experiments.report.claims` (the claim tests and their verdicts),
:mod:`~uavpath.experiments.report.figures` (the PNGs), :mod:`~uavpath.experiments.report.document`
(Markdown and HTML rendering), :mod:`~uavpath.experiments.report.sections` (what the report
says, in order, and :func:`write`) and :mod:`~uavpath.experiments.report.text` (names and
intervals as words).
"""

from uavpath.experiments.report.claims import Check, Tested, verdicts
from uavpath.experiments.report.document import Doc
from uavpath.experiments.report.results import ReportError, Results, Trial, load
from uavpath.experiments.report.sections import build, write
from uavpath.experiments.report.text import ci_text

__all__ = ["Check", "Doc", "ReportError", "Results", "Tested", "Trial", "build", "ci_text", "load",
           "verdicts", "write"]
