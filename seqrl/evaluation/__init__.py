from __future__ import annotations

# The evaluation's defaults, one source for the config (seqrl.config.EvalConfig) and the functions
# that evaluate (seqrl.evaluation.rollout); kept here, in a module with no imports, so that the CLI
# can list them without loading torch.
EVAL_PRECISIONS = ("auto", "fp32", "bf16")  # eval.precision; "auto": see seqrl.evaluation.agent.resolve_precision
EPISODES = 10  # per target return (the papers use 100)
MAX_EPISODE_STEPS = 1000  # an evaluation episode ends after this many steps
SEED = 1_000_000  # episode i of an evaluation resets with SEED + i
VECTOR_ENV = "auto"  # see seqrl.evaluation.rollout.resolve_vector_env
