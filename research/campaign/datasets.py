"""The statistics table of ``docs/datasets.md``, made from committed dataset records.

``collect_datasets`` writes one record per dataset of seqrl's that is in the local Minari store
(``research/results/campaign/datasets/<name>.json``: ``TrajectoryDataset.statistics`` and what
``make_dataset`` recorded beside it, seed, policy files and library versions); ``render`` puts
them beside D4RL's v2 figures; ``python -m research.campaign collect`` and ``python -m research.campaign report`` call these.
A record is rewritten only when its content changes, so collecting on another machine with the
same datasets changes nothing (a dataset made again, the same but for when, keeps its record:
``same_dataset_remade``); a record carries the fingerprint of the files it was made from
(``files_fingerprint``), and a dataset whose files still have it is not loaded again.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

from research.campaign.docblocks import current_block, replace_block
from seqrl.utils.io import atomic_write_text

DOC = Path("docs/datasets.md")
BEGIN = "<!-- datasets:begin (made by `python -m research.campaign report` from research/results/campaign/datasets/: do not edit by hand) -->"
END = "<!-- datasets:end -->"
FAMILIES = ("hopper", "halfcheetah", "walker2d", "ant")

# D4RL's v2 datasets (MuJoCo v2 simulator): return min, max, mean, std over episodes, as Table 2 of
# "Exploration of Sequence Modeling for Reinforcement Learning" gives them (no medium-replay or
# medium-expert rows there, no Ant)
D4RL_RETURNS = {
    "hopper-random": (2.9, 292.6, 18.4, 17.5),
    "hopper-medium": (315.9, 3222.4, 1422.1, 379.0),
    "hopper-expert": (1645.3, 3759.1, 3511.4, 328.6),
    "halfcheetah-random": (-524.0, -85.4, -288.8, 80.4),
    "halfcheetah-medium": (-310.2, 5309.4, 4770.3, 355.8),
    "halfcheetah-expert": (2045.8, 11252.0, 10656.4, 441.7),
    "walker2d-random": (-17.0, 75.0, 1.9, 5.8),
    "walker2d-medium": (-6.6, 4226.9, 2852.1, 1095.4),
    "walker2d-expert": (763.4, 5011.7, 4920.5, 136.4),
}
# the targets seqrl's levels are made to (docs/datasets.md, "Levels"): the medium mean within 20%
# of D4RL's, the expert mean at least 90% of it
MEDIUM_TOLERANCE, EXPERT_FRACTION = 0.20, 0.90


# ----------------------------------------------------------------------------------------------
# Records


def dataset_folder(name: str) -> tuple[str, Path]:
    """The Minari id of seqrl dataset ``name`` (e.g. ``hopper-medium-v5``) and its folder in the local store."""
    from seqrl.data.formats import minari_store_root, resolve_minari_id

    dataset_id = resolve_minari_id(name)
    return dataset_id, minari_store_root() / dataset_id


def files_fingerprint(folder: Path) -> str:
    """A digest of a stored dataset's files: its Minari metadata and provenance but for when it was
    made (``made_at``), and the size of each data file. A dataset made differently changes at least
    one of them; the same dataset made again keeps the fingerprint, so it is not loaded again."""
    from seqrl.collection.datasets import PROVENANCE

    digest = hashlib.sha256()
    for path in sorted(p for p in folder.rglob("*") if p.is_file()):
        digest.update(str(path.relative_to(folder)).encode())
        if path.name == PROVENANCE:
            digest.update(json.dumps(_timeless(json.loads(path.read_text())), sort_keys=True).encode())
        else:
            digest.update(path.read_bytes() if path.suffix == ".json" else str(path.stat().st_size).encode())
    return digest.hexdigest()


def _timeless(provenance: dict[str, Any] | None) -> dict[str, Any] | None:
    return None if provenance is None else {k: v for k, v in provenance.items() if k != "made_at"}


def dataset_record(name: str) -> dict[str, Any] | None:
    """The record of seqrl dataset ``name`` in the local Minari store, or None if the store lacks it."""
    from seqrl.collection.datasets import read_provenance
    from seqrl.data.formats import load_dataset

    dataset_id, folder = dataset_folder(name)
    if not (folder / "data").is_dir():
        return None
    statistics = load_dataset(name).statistics()
    return {"name": name, "minari_id": dataset_id, "statistics": statistics, "provenance": read_provenance(folder),
            "files_fingerprint": files_fingerprint(folder)}


def collect_datasets(dest: str | Path) -> list[Path]:
    """Write the record of every dataset seqrl makes that the local store holds into ``dest``;
    returns the files written (new or changed)."""
    from seqrl.collection.datasets import makeable

    written = []
    for name in makeable():
        path = Path(dest) / f"{name}.json"
        _, folder = dataset_folder(name)
        if path.exists() and (folder / "data").is_dir() and \
                json.loads(path.read_text()).get("files_fingerprint") == files_fingerprint(folder):
            continue  # recorded from these very files
        record = dataset_record(name)
        if record is None:
            continue
        text = json.dumps(record, indent=1, sort_keys=True) + "\n"
        if path.exists() and same_dataset_remade(old := json.loads(path.read_text()), record):
            if old.get("files_fingerprint") == record["files_fingerprint"]:
                continue
            # a record from before the fingerprint left out made_at: keep when it was first made
            text = json.dumps({**record, "provenance": old["provenance"]}, indent=1, sort_keys=True) + "\n"
        if path.exists() and path.read_text() == text:
            continue
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(path, text)
        written.append(path)
    return written


def same_dataset_remade(old: dict[str, Any], new: dict[str, Any]) -> bool:
    """Whether ``new`` records the dataset ``old`` does, made again (a wiped machine remakes its
    datasets every session): the same statistics and provenance but for the time it was made. The
    committed record then keeps its first ``made_at`` instead of changing with every remake."""
    return (old.get("statistics") == new["statistics"] and old.get("provenance") is not None
            and _timeless(old["provenance"]) == _timeless(new["provenance"]))


def load_records(folder: str | Path) -> dict[str, dict[str, Any]]:
    return {p.stem: json.loads(p.read_text()) for p in sorted(Path(folder).glob("*.json"))}


# ----------------------------------------------------------------------------------------------
# The table


def versus_d4rl(family: str, level: str, mean: float) -> str:
    """seqrl's mean return as a share of D4RL's, and whether the level's target is met. Without a
    D4RL dataset figure (Ant), expert and medium are judged against D4RL's expert reference score
    (the normalisation's 100) and a third of it, the definitions the levels are made to."""
    d4rl = D4RL_RETURNS.get(f"{family}-{level}")
    if d4rl is None:
        return _versus_reference_score(family, level, mean)
    share = mean / d4rl[2]
    if level == "medium":
        return f"{share:.0%} (target ±{MEDIUM_TOLERANCE:.0%}: {'met' if abs(share - 1) <= MEDIUM_TOLERANCE else 'not met'})"
    if level == "expert":
        return f"{share:.1%} (target ≥ {EXPERT_FRACTION:.0%}: {'met' if share >= EXPERT_FRACTION else '**not met**'})"
    return f"{share:.0%}"


def _versus_reference_score(family: str, level: str, mean: float) -> str:
    from seqrl.envs.scores import ENV_INFO

    expert = ENV_INFO[family].ref_max_score
    if level == "expert":
        share = mean / expert
        verdict = "met" if share >= EXPERT_FRACTION else "**not met**"
        return f"{share:.1%} of D4RL's expert score {expert:g} (target ≥ {EXPERT_FRACTION:.0%}: {verdict})"
    if level == "medium":
        share = mean / (expert / 3)
        verdict = "met" if abs(share - 1) <= MEDIUM_TOLERANCE else "not met"
        return f"{share:.0%} of a third of D4RL's expert score (target ±{MEDIUM_TOLERANCE:.0%}: {verdict})"
    return ""


def made_with(provenance: dict[str, Any] | None) -> str:
    if not provenance:
        return "not recorded"
    versions = provenance.get("made_with") or {}
    return f"seed {provenance['seed']}, MuJoCo {versions.get('mujoco')}, seqrl {versions.get('seqrl')}"


def _row(label: str, episodes: Any, transitions: Any, returns: tuple, versus: str, made: str) -> str:
    numbers = " | ".join(f"{v:.1f}" for v in returns)
    return f"| {label} | {episodes} | {transitions} | {numbers} | {versus} | {made} |"


def _order(record: dict[str, Any]) -> tuple[int, int, int]:
    """Family, then level in D4RL's order, then the newer simulator version first."""
    from seqrl.collection.datasets import LEVELS, parse_name

    family, level, env_id = parse_name(record["name"])
    return FAMILIES.index(family), LEVELS.index(level), -int(env_id.rsplit("-v", 1)[1])


def render(records: dict[str, dict[str, Any]]) -> str:
    from seqrl.collection.datasets import parse_name

    lines = ["| dataset | episodes | transitions | return min | return max | return mean | return std | vs D4RL mean | made with |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | --- | --- |"]
    shown = set()
    for record in sorted(records.values(), key=_order):
        family, level, _ = parse_name(record["name"])
        d4rl = f"{family}-{level}"
        if d4rl in D4RL_RETURNS and d4rl not in shown:
            shown.add(d4rl)
            lines.append(_row(f"D4RL {d4rl}-v2", "", 1000000, D4RL_RETURNS[d4rl], "", ""))
        s = record["statistics"]
        lines.append(_row(f"seqrl {record['name']}", s["episodes"], s["transitions"],
                          (s["return_min"], s["return_max"], s["return_mean"], s["return_std"]),
                          versus_d4rl(family, level, s["return_mean"]), made_with(record.get("provenance"))))
    return "\n".join(lines) + "\n"


def write_report(records_dir: str | Path, doc: str | Path = DOC) -> None:
    doc = Path(doc)
    atomic_write_text(doc, replace_block(doc.read_text(), render(load_records(records_dir)), BEGIN, END, str(doc)))


def check_report(records_dir: str | Path, doc: str | Path = DOC) -> bool:
    """Whether ``doc``'s statistics block is what the records in ``records_dir`` give."""
    return current_block(Path(doc).read_text(), BEGIN, END, str(doc)) == render(load_records(records_dir))
