"""Environments: MuJoCo and Atari creation (``make``, ``atari``), scores, the env worker process."""

# how evaluation steps its environments (seqrl.evaluation.rollout.run_episodes); kept here, in a
# module with no imports, so that the CLI can list them without loading torch
VECTOR_ENV_MODES = ("sync", "async", "pipelined")
