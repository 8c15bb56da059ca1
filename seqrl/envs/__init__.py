"""Environments: MuJoCo and Atari creation (``make``, ``atari``), scores, the env worker process."""

# how evaluation steps its environments (seqrl.evaluation.rollout.run_episodes; "auto": see
# resolve_vector_env there); kept here, in a module with no imports, so that the CLI can list them
# without loading torch
VECTOR_ENV_MODES = ("auto", "sync", "async", "pipelined")

# the largest seed any seed setting takes (numpy's legacy seeding and JAX keys stop at 32 bits)
MAX_SEED = 2**32 - 1
