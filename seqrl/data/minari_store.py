"""The local Minari store, as both dataset formats that live in it use it: vector datasets
(``seqrl.data.formats``) and Atari frame datasets (``seqrl.data.frame_minari``).

It names seqrl's datasets (``hopper-medium-v5`` is the Minari id ``seqrl/hopper-v5/medium-v0``),
opens a dataset by id or folder with clear errors, reads its episodes, and writes a new dataset
so that an interrupted write never leaves a partial one under its final id.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from seqrl.data.dataset import DatasetError
from seqrl.utils.io import replace_dir
from seqrl.utils.names import did_you_mean

SEQRL_NAMESPACE = "seqrl"
SHORT_NAME = re.compile(r"^(?P<env>[a-z0-9]+)-(?P<level>[a-z-]+?)-v(?P<version>\d+)$")


# ----------------------------------------------------------------------------------------------
# Names


def seqrl_dataset_id(env_name: str, level: str, env_version: int) -> str:
    """The Minari id under which seqrl stores a dataset it made: ``seqrl/hopper-v5/medium-v0``."""
    return f"{SEQRL_NAMESPACE}/{env_name}-v{env_version}/{level}-v0"


def resolve_minari_id(name: str) -> str:
    """Map a short seqrl name (``hopper-medium-v5``) to its Minari id; other ids pass through."""
    match = SHORT_NAME.match(name)
    if "/" not in name and match:
        return seqrl_dataset_id(match["env"], match["level"], int(match["version"]))
    return name


def short_name(dataset_id: str) -> str | None:
    """The inverse of ``resolve_minari_id`` for datasets seqrl makes: ``seqrl/hopper-v5/medium-v0``
    (or ``hopper-medium-v5`` itself) -> ``hopper-medium-v5``; None for other ids."""
    match = re.match(rf"^{SEQRL_NAMESPACE}/(?P<env>[a-z0-9]+)-v(?P<version>\d+)/(?P<level>[a-z-]+)-v0$", dataset_id)
    if match:
        return f"{match['env']}-{match['level']}-v{match['version']}"
    return dataset_id if "/" not in dataset_id and SHORT_NAME.match(dataset_id) else None


def minari_store_root() -> Path:
    return Path(os.environ.get("MINARI_DATASETS_PATH", Path.home() / ".minari" / "datasets"))


# ----------------------------------------------------------------------------------------------
# Reading


def open_minari(id_or_path: str | os.PathLike):
    """The ``minari.MinariDataset`` of an id in the local store or of a dataset folder."""
    import minari

    path = Path(id_or_path)
    source = str(id_or_path)
    try:
        if path.is_dir():
            data_dir = path / "data" if (path / "data").is_dir() else path
            return minari.MinariDataset(str(data_dir))
        return minari.load_dataset(resolve_minari_id(source))
    except FileNotFoundError:
        raise missing_dataset(source) from None
    except ValueError as exc:
        raise DatasetError(f"{source}: {exc}") from None
    except (OSError, KeyError) as exc:
        raise unreadable_minari(source, exc) from None


def missing_dataset(source: str) -> DatasetError:
    """Not in the local store: the error names a stored dataset the name may be a typo of and,
    for a short name, the command that makes it (which says whether seqrl can)."""
    hint = did_you_mean(source, stored_names())
    if SHORT_NAME.match(source) and "/" not in source:
        hint += f" ({'or ' if hint else ''}make it with: seqrl data make {source})"
    return DatasetError(f"{source}: no such dataset file, folder or Minari id in {minari_store_root()}{hint}")


def stored_names() -> list[str]:
    """Every name a dataset in the local store goes by: its Minari id and, for seqrl's, its short name."""
    root = minari_store_root()
    ids = [data.parent.relative_to(root).as_posix() for pattern in ("*/data", "*/*/data", "*/*/*/data")
           for data in root.glob(pattern) if data.is_dir()]
    return sorted(set(ids) | {short_name(dataset_id) for dataset_id in ids} - {None})


def unreadable_minari(source: str, exc: Exception) -> DatasetError:
    detail = str(exc).splitlines()[0] if str(exc) else ""
    return DatasetError(f"{source}: unreadable Minari dataset ({exc.__class__.__name__}: {detail})")


def minari_episodes(dataset, source: str, frame_shape: tuple[int, ...] | None = None) -> Iterator[tuple[np.ndarray, ...]]:
    """(observations (n + 1, ...), actions, rewards float32, terminations, truncations) of each
    non-empty episode; ``frame_shape``: the shape each observation must have.

    An episode cut without either flag is still an episode: its last step is marked truncated so
    that the flat layout does not join it to the next one (a last such episode is a tail anyway).
    """
    total_episodes = dataset.total_episodes
    for number, episode in enumerate(dataset.iterate_episodes()):
        n = len(episode.rewards)
        if n == 0:
            continue
        obs = np.asarray(episode.observations)
        if frame_shape is None and obs.shape[0] != n + 1:
            raise DatasetError(f"{source}: episode {episode.id} has {obs.shape[0]} observations for {n} steps (expected {n + 1})")
        if frame_shape is not None and obs.shape != (n + 1, *frame_shape):
            raise DatasetError(f"{source}: episode {episode.id} has observations {obs.shape} for {n} steps "
                               f"(expected {(n + 1, *frame_shape)})")
        terminations = np.asarray(episode.terminations, dtype=bool)
        truncations = np.asarray(episode.truncations, dtype=bool)
        if not (terminations[-1] or truncations[-1]) and number < total_episodes - 1:
            truncations = truncations.copy()
            truncations[-1] = True
        yield obs, np.asarray(episode.actions), np.asarray(episode.rewards, dtype=np.float32), terminations, truncations


def minari_env_id(metadata: dict) -> str | None:
    """The environment id in a Minari dataset's ``env_spec`` metadata, if it names one."""
    env_spec = metadata.get("env_spec")
    return json.loads(env_spec).get("id") if isinstance(env_spec, str) and env_spec else None


# ----------------------------------------------------------------------------------------------
# Writing


@contextlib.contextmanager
def _minari_root(root: str | os.PathLike) -> Iterator[None]:
    """Point Minari's store at ``root`` for the duration of the block."""
    previous = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(root)
    try:
        yield
    finally:
        if previous is None:
            del os.environ["MINARI_DATASETS_PATH"]
        else:
            os.environ["MINARI_DATASETS_PATH"] = previous


def new_dataset_root(dataset_id: str, overwrite: bool) -> Path:
    """The store's root, created if needed; refuses an id that is taken unless ``overwrite``."""
    root = minari_store_root()
    root.mkdir(parents=True, exist_ok=True)
    if (root / dataset_id).exists() and not overwrite:
        raise DatasetError(f"{dataset_id}: already exists in {root} (delete it, or pass overwrite)")
    return root


@contextlib.contextmanager
def making_lock(dataset_id: str) -> Iterator[None]:
    """Hold the store's lock on making ``dataset_id`` for the block: a second process that makes
    the same dataset waits for the first (and then finds it made) instead of making it twice."""
    import fcntl

    locks = minari_store_root() / ".seqrl-locks"  # hidden: Minari lists no hidden folder
    locks.mkdir(parents=True, exist_ok=True)
    with open(locks / f"{dataset_id.replace('/', '__')}.lock", "w") as lock_file:
        fcntl.flock(lock_file, fcntl.LOCK_EX)  # released when the file closes, also on a crash
        yield


@contextlib.contextmanager
def writing_minari(dataset_id: str, root: Path) -> Iterator[Path]:
    """Point Minari at a scratch store inside ``root`` for the block; when it succeeds, move the
    new dataset to ``root/dataset_id`` whole, so an interrupted write never leaves a partial
    dataset under the final id. Yields the final folder."""
    from minari.dataset.minari_dataset import parse_dataset_id
    from minari.namespace import create_namespace, list_local_namespaces

    final_dir = root / dataset_id
    scratch = Path(tempfile.mkdtemp(prefix=".seqrl-writing-", dir=root))
    try:
        with _minari_root(scratch):
            yield final_dir
        namespace = parse_dataset_id(dataset_id)[0]
        with _minari_root(root):
            if namespace is not None and namespace not in list_local_namespaces():
                create_namespace(namespace)
        final_dir.parent.mkdir(parents=True, exist_ok=True)
        # an existing dataset (overwrite) is swapped out whole, never deleted before its successor is in place
        replace_dir(scratch / dataset_id, final_dir)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def package_permalink() -> str:
    """What a dataset's ``code_permalink`` names: the homepage in seqrl's package metadata and the
    version that wrote it, e.g. ``https://host/seqrl (seqrl 0.1.0)``; the version alone without one."""
    import importlib.metadata

    from seqrl._version import __version__

    try:
        meta = importlib.metadata.metadata("seqrl")
    except importlib.metadata.PackageNotFoundError:
        return f"seqrl {__version__}"
    urls = dict(url.split(", ", 1) for url in meta.get_all("Project-URL") or [] if ", " in url)
    home = urls.get("Homepage") or urls.get("homepage") or meta.get("Home-page")
    return f"{home} (seqrl {__version__})" if home else f"seqrl {__version__}"
