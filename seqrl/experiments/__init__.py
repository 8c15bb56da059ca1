"""Studies: sweep specs expanded into runs, run locally or on Ray, and reported across seeds.

    result = seqrl.experiments.run_sweep("studies/hidden_size", workers=2)
    report = seqrl.experiments.make_report(result.sweep_dir)    # == seqrl report SWEEP_DIR
"""

from seqrl.experiments.report import make_report
from seqrl.experiments.runner import SweepHooks, run_sweep
from seqrl.experiments.spec import expand, load_spec

__all__ = ["run_sweep", "SweepHooks", "make_report", "load_spec", "expand"]
