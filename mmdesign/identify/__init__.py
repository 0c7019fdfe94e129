"""Identification of an offset-free decoupled multimodel (the paper's Algorithm 1, step 1).

In the order a run goes through them:

* :mod:`~mmdesign.identify.settings` reads the ``identification:`` section;
* :mod:`~mmdesign.identify.record` makes the record (an excitation of the ``plant:`` section) or
  reads and writes it as CSV;
* :mod:`~mmdesign.identify.fit` fits the partial models by output error, with the multimodel
  step and the activations of :mod:`mmdesign.model`;
* :mod:`~mmdesign.identify.report` prints the figures, refuses a poor model and plots the fit;
* :mod:`~mmdesign.identify.command` is ``mmdesign identify``: the new spec's text.

The names of the first four are re-exported here. The command is not: it reads specs, and the
spec's reader imports the settings (so this package), so importing the command here would close
the cycle spec -> identify -> command -> spec. Import it as ``mmdesign.identify.command``.
"""
from ..errors import ModelRefused
from .fit import FittedModel, Identified, coverage_problems, figures, fit, nrmse
from .record import RECORD_COLUMNS, Record, excite, read_record, record_columns, write_record
from .report import check_identified, eigenvalue_text, plot_fit, report
from .settings import ExciteSpec, IdentificationSpec, read_identification

__all__ = ["ModelRefused", "FittedModel", "Identified", "coverage_problems", "figures", "fit", "nrmse",
           "RECORD_COLUMNS", "Record", "excite", "read_record", "record_columns", "write_record", "check_identified",
           "eigenvalue_text", "plot_fit", "report", "ExciteSpec", "IdentificationSpec", "read_identification"]
