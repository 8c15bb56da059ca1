"""Frames kept LZ4-compressed in memory give back exactly the arrays they replace."""

import numpy as np
import pytest

from seqrl.data.atari import load_dqn_replay, stack_frames
from seqrl.data.frames import CompressedFrames

pytest.importorskip("lz4")


def random_frames(n=12, shape=(6, 5), seed=0):
    rng = np.random.default_rng(seed)
    frames = np.zeros((n, *shape), np.uint8)
    frames[:, 2:4] = rng.integers(0, 256, (n, 2, shape[1]), dtype=np.uint8)  # flat background, like Atari
    return frames


def test_every_kind_of_lookup_matches_the_array():
    frames = random_frames()
    store = CompressedFrames.from_array(frames)
    assert store.shape == frames.shape and len(store) == 12 and store.dtype == np.uint8 and store.ndim == 3
    np.testing.assert_array_equal(store[3], frames[3])
    np.testing.assert_array_equal(store[-1], frames[-1])
    np.testing.assert_array_equal(store[2:9:3], frames[2:9:3])
    index = np.array([[0, 5, 5], [11, 0, -2]])
    np.testing.assert_array_equal(store[index], frames[index])
    np.testing.assert_array_equal(store[index, 2, 1], frames[index, 2, 1])
    np.testing.assert_array_equal(store[4, 3], frames[4, 3])
    np.testing.assert_array_equal(np.asarray(store), frames)
    np.testing.assert_array_equal(np.asarray(store.take(np.array([7, 1]))), frames[[7, 1]])
    with pytest.raises(IndexError):
        store[12]
    with pytest.raises(IndexError):
        store[np.array([0, 12])]


def test_lookups_return_copies_that_do_not_alias_the_store():
    frames = random_frames()
    store = CompressedFrames.from_array(frames)
    got = store[np.array([1, 1])]
    got[0] = 255  # a write into one returned frame changes neither its twin nor the store
    np.testing.assert_array_equal(got[1], frames[1])
    np.testing.assert_array_equal(store[1], frames[1])


def test_extend_and_concatenate_keep_order_and_shape():
    frames = random_frames(10)
    store = CompressedFrames(frames.shape[1:])
    store.extend(frames[:4])
    store.extend(frames[4:])
    whole = CompressedFrames.concatenate([CompressedFrames.from_array(frames[:3]), store.take(np.arange(3, 10))], frames.shape[1:])
    np.testing.assert_array_equal(np.asarray(store), frames)
    np.testing.assert_array_equal(np.asarray(whole), frames)
    assert store.nbytes < frames.nbytes
    with pytest.raises(ValueError, match="shape"):
        store.extend(np.zeros((1, 4, 4), np.uint8))


@pytest.mark.parametrize("padding", ["reset", "zero"])
def test_stacks_from_compressed_frames_equal_stacks_from_the_array(padding):
    frames = random_frames(20)
    starts = np.array([0, 3, 11])
    indices = np.array([[0, 1, 2], [3, 4, 10], [11, 15, 19]])
    np.testing.assert_array_equal(stack_frames(CompressedFrames.from_array(frames), starts, indices, 4, padding),
                                  stack_frames(frames, starts, indices, 4, padding))


def test_real_frames_shrink_and_the_loaders_compress(tmp_path):
    from tests.atari.test_dqn_replay import raw_buffers, write_checkpoint

    log_dir = tmp_path / "dqn" / "Breakout" / "1" / "replay_logs"
    for suffix, arrays in raw_buffers().items():
        write_checkpoint(log_dir, suffix, arrays)
    kept = load_dqn_replay(tmp_path / "dqn", "breakout", trajectories_per_buffer=2)
    raw = load_dqn_replay(tmp_path / "dqn", "breakout", trajectories_per_buffer=2, compress=False)
    assert isinstance(kept.observations, CompressedFrames) and isinstance(raw.observations, np.ndarray)
    steps = np.arange(raw.num_transitions)
    np.testing.assert_array_equal(kept.stacked_observations(steps), raw.stacked_observations(steps))
    for key in ("actions", "rewards", "terminals", "episode_starts"):
        np.testing.assert_array_equal(getattr(kept, key), getattr(raw, key))
