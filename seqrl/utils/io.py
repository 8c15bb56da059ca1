"""Atomic file writes: write to a temporary file beside the target, then rename into place.

An interrupted write leaves the previous file (or no file) behind, never a half-written one
that later loads as if it were valid. Folders (model folders, checkpoints, Minari datasets) are
built under a hidden temporary name and moved into place with ``replace_dir``.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import hashlib
import json
import os
import re
import shutil
import sys
import tempfile
from pathlib import Path
from typing import Any
from collections.abc import Iterator


def read_json(path: str | os.PathLike, error: type[Exception] = ValueError) -> Any:
    """The JSON value in ``path``; a file that is not valid JSON raises ``error`` naming it."""
    path = Path(path)
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise error(f"{path}: not valid JSON ({exc})") from None


def json_ready(value: Any) -> Any:
    """``value`` as JSON can hold it: mappings with string keys, lists for tuples and arrays, Python
    scalars for numpy and torch scalars, text for bytes and paths."""
    import numpy as np

    if isinstance(value, dict):
        return {str(k): json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(v) for v in value]
    if isinstance(value, bytes):
        return value.decode("utf-8", "replace")
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, np.ndarray):
        return value.tolist()
    if hasattr(value, "item") and callable(value.item):  # numpy and torch scalars
        try:
            return value.item()
        except (ValueError, RuntimeError):
            pass
    return value


def file_sha256(path: str | os.PathLike) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def named_os_error(exc: OSError, path: str | os.PathLike) -> OSError:
    """``exc`` naming ``path`` where it names no file (a write failing on a full disk does not)."""
    if exc.filename is not None:
        return exc
    return OSError(exc.errno, exc.strerror or str(exc), str(path))


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path in the target's folder; on success it is renamed to ``path``."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as exc:  # named as the file asked for, not as the temporary one
        raise OSError(f"{path}: cannot write a file there ({exc.strerror or exc})") from exc
    os.close(fd)
    tmp = Path(tmp_name)
    # mkstemp creates 0600 files; give the result the permissions a plain open() would
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    try:
        yield tmp
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        raise named_os_error(exc, path) from exc
    except Exception as exc:
        # safetensors reports a failed write (a full disk) as its own error, with the OS error's code
        code = re.search(r"\(os error (\d+)\)|Os \{ code: (\d+)", str(exc))
        if code is None:
            raise
        number = int(code[1] or code[2])
        raise named_os_error(OSError(number, os.strerror(number)), path) from exc
    finally:
        if tmp.exists():
            tmp.unlink()


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | os.PathLike, obj: Any) -> None:
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True) + "\n")


def safetensors_bytes(tensors: dict[str, Any], metadata: dict[str, str] | None = None) -> bytes:
    """``tensors`` (torch or numpy) serialised as safetensors, the header's keys in sorted order.

    safetensors writes its metadata map in a random order (a Rust ``HashMap``: a new order in every
    process), so the same tensors and metadata would give different bytes, and git would store
    every copy of a file again. The data section is kept as it is; only the header is rewritten.
    """
    import torch

    if any(isinstance(t, torch.Tensor) for t in tensors.values()):
        from safetensors.torch import save
    else:
        from safetensors.numpy import save
    data = save(tensors, metadata=dict(metadata) if metadata else None)
    size = int.from_bytes(data[:8], "little")
    header = json.dumps(json.loads(data[8:8 + size]), sort_keys=True, separators=(",", ":")).encode()
    header += b" " * (-len(header) % 8)  # the data starts 8-byte aligned, as safetensors writes it
    return len(header).to_bytes(8, "little") + header + data[8 + size:]


def save_safetensors(path: str | os.PathLike, tensors: dict[str, Any], metadata: dict[str, str] | None = None) -> None:
    """Write ``safetensors_bytes(tensors, metadata)`` to ``path`` atomically."""
    atomic_write_bytes(path, safetensors_bytes(tensors, metadata))


def save_png(fig, path: str | os.PathLike, **savefig_kwargs: Any) -> Path:
    """Write the matplotlib figure ``fig`` to ``path`` as a 256-colour palette PNG, atomically.

    A line plot has few colours, so the palette image looks like matplotlib's RGBA one (a mean
    difference well under one level of 255) at about a third of its size. The docs' plots are
    drawn again with every committed result and git keeps every version, so this matters.
    ``savefig_kwargs`` go to ``fig.savefig`` (``dpi``, ``bbox_inches``).
    """
    import io

    from PIL import Image

    rendered = io.BytesIO()
    fig.savefig(rendered, format="png", **savefig_kwargs)
    rgba = Image.open(rendered).convert("RGBA")
    opaque = Image.alpha_composite(Image.new("RGBA", rgba.size, "white"), rgba).convert("RGB")
    palette = io.BytesIO()
    opaque.quantize(256).save(palette, format="PNG", optimize=True)
    atomic_write_bytes(path, palette.getvalue())
    return Path(path)


def replace_dir(src: str | os.PathLike, dst: str | os.PathLike) -> None:
    """Move the complete folder ``src`` to ``dst``, replacing any folder already there.

    An existing ``dst`` is swapped with ``src`` in one atomic ``renameat2(RENAME_EXCHANGE)``
    (Linux), so that ``dst`` is always either the whole old folder or the whole new one; the old
    one, now at ``src``, is then deleted. Where the exchange is unavailable, ``dst`` is moved aside
    to ``.<name>.old`` first: a crash between the two renames leaves the previous folder there.
    """
    src, dst = Path(src), Path(dst)
    if not dst.exists():
        os.replace(src, dst)
        return
    if _exchange(src, dst):
        shutil.rmtree(src, ignore_errors=True)
        return
    old = dst.with_name(f".{dst.name}.old")
    shutil.rmtree(old, ignore_errors=True)
    os.replace(dst, old)
    os.replace(src, dst)
    shutil.rmtree(old, ignore_errors=True)


_AT_FDCWD = -100
_RENAME_EXCHANGE = 2


def _exchange(a: Path, b: Path) -> bool:
    """Atomically swap paths ``a`` and ``b``; False where the system or filesystem cannot."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        renameat2 = ctypes.CDLL(None, use_errno=True).renameat2  # glibc >= 2.28
    except (OSError, AttributeError):
        return False
    renameat2.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    if renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.EINVAL, errno.ENOSYS, errno.ENOTSUP):
        return False
    raise OSError(err, os.strerror(err), str(b))
