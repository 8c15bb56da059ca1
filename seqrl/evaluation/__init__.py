from __future__ import annotations

# the inference precisions of an evaluation (eval.precision; "auto": see
# seqrl.evaluation.agent.resolve_precision); kept here, in a module with no imports, so that the CLI
# can list them without loading torch
EVAL_PRECISIONS = ("auto", "fp32", "bf16")
