"""Atari datasets in one import: the frame dataset (``seqrl.data.frame_dataset``), its Minari I/O
(``seqrl.data.frame_minari``) and the DQN Replay reader (``seqrl.data.dqn_replay``).

seqrl's own modules import from those three; this one keeps ``seqrl.data.atari`` working for
code written against it.
"""

from seqrl.data.dqn_replay import (REPLAY_ELEMENTS, is_replay_logs, load_dqn_replay, load_replay_logs,
                                   plan_replay_sample, read_gz_array, read_gz_array_scalar, replay_checkpoints,
                                   replay_file, replay_log_dir)
from seqrl.data.frame_dataset import (FRAME_STACK_KEY, STACK_PADDING_KEY, STACK_PADDINGS, FrameDataset, bytes_per_step,
                                      frames_from_stacks, stack_frames)
from seqrl.data.frame_minari import (COLLECTION_KEY, ENV_KWARGS_KEY, is_frame_minari, load_frame_minari,
                                     write_frame_minari)

__all__ = [
    "COLLECTION_KEY", "ENV_KWARGS_KEY", "FRAME_STACK_KEY", "REPLAY_ELEMENTS", "STACK_PADDINGS", "STACK_PADDING_KEY",
    "FrameDataset", "bytes_per_step", "frames_from_stacks", "is_frame_minari", "is_replay_logs", "load_dqn_replay",
    "load_frame_minari", "load_replay_logs", "plan_replay_sample", "read_gz_array", "read_gz_array_scalar",
    "replay_checkpoints", "replay_file", "replay_log_dir", "stack_frames", "write_frame_minari",
]
