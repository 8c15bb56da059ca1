"""ODT's objectives, importable from here as before; they live in ``seqrl.training.odt_objective``
because offline training of a stochastic-head model (``seqrl train`` with ``tanh_gaussian``)
uses them too."""

from seqrl.training.odt_objective import STATS_SAMPLES, CategoricalODTObjective, ODTObjective, make_odt_objective

__all__ = ["STATS_SAMPLES", "CategoricalODTObjective", "ODTObjective", "make_odt_objective"]
