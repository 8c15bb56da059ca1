"""Online Decision Transformer: the stochastic-policy objective, the trajectory replay buffer with
hindsight return relabeling, and the offline-to-online finetuning loop (``seqrl finetune``)."""

from seqrl.config import FinetuneConfig, OnlineConfig, load_finetune_config
from seqrl.online.finetune import FinetuneResult, finetune
from seqrl.training.odt_objective import CategoricalODTObjective, ODTObjective, make_odt_objective
from seqrl.online.replay import TrajectoryReplay, relabel

__all__ = [
    "CategoricalODTObjective",
    "FinetuneConfig",
    "FinetuneResult",
    "OnlineConfig",
    "ODTObjective",
    "TrajectoryReplay",
    "finetune",
    "load_finetune_config",
    "make_odt_objective",
    "relabel",
]
