"""Atari frames kept compressed in memory, one LZ4 block per frame.

Atari screens are mostly flat colour: an 84x84 grayscale frame (7056 bytes) compresses to a few
hundred bytes losslessly (about 390 on Breakout), so a 500k-step dataset takes a few hundred MB
instead of 3.3 GiB. LZ4 rather than zlib: on Breakout frames it decompresses in 7 us a frame
against zlib's 21 us (level 1, 341 bytes a frame), and compresses 8x faster.
``CompressedFrames`` behaves like the (N, H, W) uint8 array it replaces for what the datasets and
the sampler do with it (``shape``, ``len``, integer, slice and index-array lookup); a lookup
decompresses only the distinct frames it returns, so the 4-frame stacks of a K-step window cost
K + 3 decompressions.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from seqrl.utils.extras import require

_lz4_block = None


def _lz4():
    global _lz4_block
    if _lz4_block is None:
        _lz4_block = require("lz4.block", "atari", "Atari")
    return _lz4_block


class CompressedFrames:
    """An append-only sequence of (H, W) uint8 frames stored as LZ4 blocks."""

    dtype = np.dtype(np.uint8)
    ndim = 3

    def __init__(self, frame_shape: tuple[int, int], blobs: list[bytes] | None = None):
        self.frame_shape = tuple(int(d) for d in frame_shape)
        self._blobs: list[bytes] = [] if blobs is None else blobs
        self._frame_size = int(np.prod(self.frame_shape))

    @classmethod
    def from_array(cls, frames: np.ndarray) -> CompressedFrames:
        frames = np.asarray(frames)
        if frames.ndim != 3 or frames.dtype != np.uint8:
            raise ValueError(f"frames must be (N, H, W) uint8, got {frames.shape} {frames.dtype}")
        store = cls(frames.shape[1:])
        store.extend(frames)
        return store

    @classmethod
    def concatenate(cls, parts: Iterable[CompressedFrames], frame_shape: tuple[int, int]) -> CompressedFrames:
        blobs: list[bytes] = []
        for part in parts:
            blobs.extend(part._blobs)
        return cls(frame_shape, blobs)

    def take(self, rows: np.ndarray) -> CompressedFrames:
        """The frames at ``rows``, still compressed (no decompression)."""
        return CompressedFrames(self.frame_shape, [self._blobs[int(i)] for i in np.asarray(rows).ravel()])

    def extend(self, frames: np.ndarray) -> None:
        frames = np.ascontiguousarray(frames, dtype=np.uint8)
        if frames.shape[1:] != self.frame_shape:
            raise ValueError(f"frames of shape {frames.shape[1:]} added to a store of {self.frame_shape} frames")
        compress = _lz4().compress
        self._blobs.extend(compress(frame.tobytes(), store_size=False) for frame in frames)

    @property
    def shape(self) -> tuple[int, int, int]:
        return (len(self._blobs), *self.frame_shape)

    @property
    def nbytes(self) -> int:
        """Bytes of compressed frame data (the blobs themselves)."""
        return sum(len(blob) for blob in self._blobs)

    def __len__(self) -> int:
        return len(self._blobs)

    def _frame(self, i: int) -> np.ndarray:
        raw = _lz4().decompress(self._blobs[i], uncompressed_size=self._frame_size)
        return np.frombuffer(raw, dtype=np.uint8).reshape(self.frame_shape)

    def __getitem__(self, key) -> np.ndarray:
        if isinstance(key, tuple):  # frames[rows, y, x]: rows first, then the pixel axes
            frames = self[key[0]]
            leading = frames.ndim - len(self.frame_shape)
            return frames[(slice(None),) * leading + key[1:]]
        if isinstance(key, slice):
            return self._gather(np.arange(*key.indices(len(self))))
        if isinstance(key, (int, np.integer)):
            i = int(key) + (len(self) if key < 0 else 0)
            if not 0 <= i < len(self):
                raise IndexError(f"frame {key} out of range for {len(self)} frames")
            return self._frame(i).copy()
        return self._gather(np.asarray(key))

    def _gather(self, indices: np.ndarray) -> np.ndarray:
        if indices.dtype == bool:
            indices = np.flatnonzero(indices)
        if not np.issubdtype(indices.dtype, np.integer):
            raise IndexError(f"frames are indexed by integers, got {indices.dtype}")
        flat = np.where(indices < 0, indices + len(self), indices).ravel()
        if flat.size and (flat.min() < 0 or flat.max() >= len(self)):
            raise IndexError(f"frame index out of range for {len(self)} frames")
        unique, inverse = np.unique(flat, return_inverse=True)
        decoded = np.empty((unique.size, *self.frame_shape), dtype=np.uint8)
        for row, i in enumerate(unique):
            decoded[row] = self._frame(int(i))
        return decoded[inverse].reshape(*indices.shape, *self.frame_shape)

    def __array__(self, dtype=None, copy=None) -> np.ndarray:
        frames = self._gather(np.arange(len(self)))
        return frames if dtype is None else frames.astype(dtype)
