"""The public verbs in one module, each one CLI subcommand, for code that imports ``seqrl.api``::

    result = api.train(seqrl.load_config("dt/hopper-medium"))          # seqrl train
    report = api.evaluate_checkpoint(result.run_dir, episodes=100)     # seqrl eval
    result = api.finetune(seqrl.load_finetune_config("odt/hopper-medium"))   # seqrl finetune
    setup = api.build(config)                                          # what seqrl train would train

Nothing is defined here: the functions live where the layers put them (``seqrl.setup`` assembles
a run, ``seqrl.offline`` trains and evaluates, ``seqrl.online`` finetunes); their helpers are
imported from there.
"""

from seqrl.offline import TrainResult, evaluate_checkpoint, quickstart, train
from seqrl.online.finetune import FinetuneResult, finetune
from seqrl.setup import build, load_dataset

__all__ = ["FinetuneResult", "TrainResult", "build", "evaluate_checkpoint", "finetune", "load_dataset", "quickstart",
           "train"]
