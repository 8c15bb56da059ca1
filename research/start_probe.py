"""What an episode's first steps decide: a trained DT's episodes with its first F actions taken
from one of the shipped behaviour policies (their mean actions, written into the DT's history with
``Policy.replace_action``), and the DT's first action on the dataset's own episode starts. Made for
the main table's walker2d-medium-expert row (docs/results/README.md); the records are in
research/results/start-probe/.

    python research/start_probe.py run RUN_DIR --arm 5000:expert:0 5000:expert:1 5000:expert:5 2500:medium:5
    python research/start_probe.py           # rewrite the block in docs/results/walker2d-medium-expert-start.md from the records
    python research/start_probe.py --check   # exit 1 if the block is out of step
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # run as a file: the repository's root
from research.campaign.docblocks import write_or_check  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
RECORDS = ROOT / "research" / "results" / "start-probe"
DOC = ROOT / "docs" / "results" / "walker2d-medium-expert-start.md"
BEGIN, END = "<!-- start-probe:begin (made by `python research/start_probe.py`: do not edit by hand) -->", \
    "<!-- start-probe:end -->"


def play(policy, env_id: str, target: float, guide, first: int, seeds: list[int]) -> list[dict]:
    """Episodes of ``policy`` whose first ``first`` actions are ``guide``'s mean actions."""
    import gymnasium as gym

    from seqrl.envs.scores import normalized_score

    env = gym.make(env_id)
    episodes = []
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        policy.reset(target)
        reward, total = None, 0.0
        for t in range(1000):
            action = policy.act(obs, reward)
            if t < first:
                action = guide.act(obs[None], deterministic=True)[0].astype(np.float32)
                policy.replace_action(action)
            obs, reward, terminated, truncated, _ = env.step(action)
            total += float(reward)
            if terminated or truncated:
                break
        episodes.append({"seed": seed, "length": t + 1, "return": total,
                         "normalized": float(normalized_score(env_id, total))})
    env.close()
    return episodes


def first_actions(policy, minari_id: str, split: float, every: int = 20) -> list[dict]:
    """The DT's first action on every ``every``-th episode start of the dataset (that episode's
    own return as the target), beside the action the episode took, grouped by return."""
    import minari

    high, low = f"return ≥ {split:g}", f"return < {split:g}"
    groups = {high: ([], []), low: ([], [])}
    dataset = minari.load_dataset(minari_id)
    for i, episode in enumerate(dataset.iterate_episodes()):
        if i % every:
            continue
        episode_return = float(episode.rewards.sum())
        policy.reset(episode_return)
        dt, data = groups[high if episode_return >= split else low]
        dt.append(policy.act(episode.observations[0]))
        data.append(episode.actions[0])
    return [{"group": name, "episodes": len(dt), "dt": np.mean(dt, 0).tolist(), "data": np.mean(data, 0).tolist()}
            for name, (dt, data) in groups.items() if dt]


def run(args) -> int:
    from seqrl.behaviour.policies import load_behaviour_policy
    from seqrl.behaviour.shipped import shipped_policy_dir
    from seqrl.policy import load_policy

    policy = load_policy(args.run_dir)
    config = policy.info["experiment"]
    env_id, dataset = policy.env_id, config["data"]["dataset"]
    seeds = [config["eval"]["seed"] + i for i in range(args.episodes)]
    arms = []
    for target, guide_name, first in args.arm:
        guide = load_behaviour_policy(shipped_policy_dir(env_id) / f"{guide_name}.safetensors")
        arms.append({"guide": guide_name, "first": first, "target": target,
                     "episodes": play(policy, env_id, target, guide, first, seeds)})
    folder = Path(args.run_dir).name
    step = int(folder.split("_")[1]) if folder.startswith("step_") else config["train"]["steps"]
    minari_id = json.loads((ROOT / "research/results/campaign/datasets" / f"{dataset}.json").read_text())["minari_id"]
    name = args.name or dataset
    record = {"run": name, "dataset": dataset, "env_id": env_id, "step": step,
              "arms": arms, "first_actions": first_actions(policy, minari_id, args.split)}
    RECORDS.mkdir(parents=True, exist_ok=True)
    (RECORDS / f"{name}.json").write_text(json.dumps(record, indent=1) + "\n")
    print(block([record]))
    return 0


def block(records: list[dict]) -> str:
    lines = []
    for record in records:
        lines += [f"**{record['run']}** ({record['env_id']}, the model after {record['step']} updates; "
                  f"episode seeds as its evaluation's):", "",
                  "| target | first actions taken from | episodes | return mean ± std | normalized | full length |",
                  "| ---: | --- | ---: | ---: | ---: | ---: |"]
        for arm in record["arms"]:
            returns = np.array([e["return"] for e in arm["episodes"]])
            scores = [e["normalized"] for e in arm["episodes"]]
            full = sum(e["length"] == 1000 for e in arm["episodes"])
            taken = "the DT (as evaluated)" if arm["first"] == 0 else f"the {arm['guide']} policy, first {arm['first']}"
            lines.append(f"| {arm['target']:g} | {taken} | {len(returns)} | {returns.mean():.0f} ± {returns.std():.0f} "
                         f"| {np.mean(scores):.1f} | {full} |")
        lines += ["", "The DT's first action on the dataset's episode starts (each with its own return as the "
                  "target), against the first action those episodes took (means over the episodes):", "",
                  "| episodes | count | DT's first action | the data's first action |", "| --- | ---: | --- | --- |"]
        for group in record["first_actions"]:
            lines.append(f"| {group['group']} | {group['episodes']} | {_vector(group['dt'])} | {_vector(group['data'])} |")
        lines.append("")
    return "\n".join(lines)


def arm(text: str) -> tuple[float, str, int]:
    try:
        target, level, first = text.split(":")
        return float(target), level, int(first)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--arm {text}: expected TARGET:LEVEL:F, e.g. 5000:expert:5") from None


def _vector(values: list[float]) -> str:
    return "(" + ", ".join(f"{v:.2f}" for v in values) + ")"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command")
    p = sub.add_parser("run", help="probe a trained run and write its record")
    p.add_argument("run_dir")
    p.add_argument("--name", help="the record's name (default: the dataset's)")
    p.add_argument("--arm", nargs="+", type=arm, required=True,
                   help="TARGET:LEVEL:F, episodes at target return TARGET whose first F actions are the "
                        "shipped LEVEL policy's (F = 0: the DT's own)")
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--split", type=float, default=4000.0, help="the episode return that splits the dataset's starts")
    parser.add_argument("--check", action="store_true")
    args = parser.parse_args(argv)
    if args.command == "run":
        return run(args)
    records = [json.loads(p.read_text()) for p in sorted(RECORDS.glob("*.json"))]
    return write_or_check(DOC, block(records), BEGIN, END, args.check, "python research/start_probe.py")


if __name__ == "__main__":
    sys.exit(main())
