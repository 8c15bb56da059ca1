"""Dataset making from behaviour policies: flags, determinism, level recipes, Minari round trip."""

import json

import numpy as np
import pytest
import torch

from seqrl.collection.datasets import make_dataset, parse_name, read_provenance, recipe
from seqrl.behaviour.policies import ActorMLP, load_behaviour_policy
from seqrl.data.dataset import DatasetError
from seqrl.data.formats import load_dataset


def write_actor(path, obs_dim, act_dim, seed):
    from safetensors.torch import save_file

    torch.manual_seed(seed)
    actor = ActorMLP([obs_dim, 32, 32, 2 * act_dim], -5.0, 2.0)
    meta = {"obs_dim": obs_dim, "act_dim": act_dim, "log_std_min": -5.0, "log_std_max": 2.0,
            "action_scale": [1.0] * act_dim, "action_bias": [0.0] * act_dim}
    path.parent.mkdir(parents=True, exist_ok=True)
    save_file({k: v.contiguous() for k, v in actor.state_dict().items()}, str(path),
              metadata={k: json.dumps(v) for k, v in meta.items()})


@pytest.fixture
def policy_dir(tmp_path):
    d = tmp_path / "policies" / "hopper-v5"
    write_actor(d / "medium.safetensors", 11, 3, 1)
    write_actor(d / "expert.safetensors", 11, 3, 2)
    write_actor(d / "replay" / "actor_a.safetensors", 11, 3, 3)
    manifest = {
        "medium": {"file": "medium.safetensors"},
        "expert": {"file": "expert.safetensors"},
        "replay": [{"file": None, "from_step": 0, "to_step": 150}, {"file": "replay/actor_a.safetensors", "from_step": 150, "to_step": 400}],
    }
    (d / "manifest.json").write_text(json.dumps(manifest))
    return d


def test_truncations_at_the_1000_step_limit_and_an_unterminated_tail():
    # HalfCheetah never terminates: every episode is cut by the 1000-step time limit
    make_dataset("halfcheetah-random-v5", transitions=2500, num_envs=2, progress=False)
    d = load_dataset("halfcheetah-random-v5")
    assert d.num_transitions == 2500
    assert d.episode_lengths.tolist() == [1000, 1000, 500]
    assert np.flatnonzero(d.timeouts).tolist() == [999, 1999]
    assert not d.terminals.any()
    # the tail (cut by the budget) carries neither flag
    assert not d.timeouts[-1] and not d.terminals[-1]


def test_terminations_are_terminals_not_timeouts():
    make_dataset("hopper-random-v5", transitions=600, num_envs=4, progress=False)
    d = load_dataset("hopper-random-v5")
    assert not d.timeouts.any()
    ends = d.episode_starts + d.episode_lengths - 1
    assert d.terminals[ends[:-1]].all()  # every complete episode ended by falling
    assert d.terminals.sum() == d.num_episodes - 1 or d.terminals[-1]
    # next_observations of a terminal step are the final observation, not the next reset
    mid = d.episode_starts[1:]
    assert not np.allclose(d.next_observations[mid - 1], d.observations[mid])


def test_same_seed_same_dataset_other_seed_other_dataset(policy_dir, minari_store):
    kwargs = dict(transitions=500, num_envs=3, progress=False, policy_dir=policy_dir)
    make_dataset("hopper-medium-v5", seed=7, **kwargs)
    first = load_dataset("hopper-medium-v5")
    make_dataset("hopper-medium-v5", seed=7, overwrite=True, **kwargs)
    second = load_dataset("hopper-medium-v5")
    for key in ("observations", "actions", "rewards", "terminals", "timeouts"):
        assert np.array_equal(getattr(first, key), getattr(second, key)), key
    make_dataset("hopper-medium-v5", seed=8, overwrite=True, **kwargs)
    assert not np.array_equal(load_dataset("hopper-medium-v5").actions, first.actions)


def test_medium_expert_is_half_and_half_and_segments_do_not_merge(policy_dir):
    make_dataset("hopper-medium-expert-v5", transitions=401, num_envs=2, progress=False, policy_dir=policy_dir)
    d = load_dataset("hopper-medium-expert-v5")
    assert d.num_transitions == 401
    # the medium segment ends at row 199 (200 = 401 // 2 steps): an episode boundary there
    assert d.terminals[199] or d.timeouts[199]
    medium = load_behaviour_policy(policy_dir / "medium.safetensors")
    expert = load_behaviour_policy(policy_dir / "expert.safetensors")
    # actions of the first rows come from the medium actor's distribution, not the expert's
    m_mean, _ = medium.actor(torch.as_tensor(d.observations[:5]))
    e_mean, _ = expert.actor(torch.as_tensor(d.observations[:5]))
    assert not torch.allclose(m_mean, e_mean)


def test_medium_replay_follows_the_schedule(policy_dir):
    segments = recipe("medium-replay", json.loads((policy_dir / "manifest.json").read_text()), 10**6)
    assert [(s.policy_file, s.transitions) for s in segments] == [(None, 150), ("replay/actor_a.safetensors", 250)]
    make_dataset("hopper-medium-replay-v5", num_envs=2, progress=False, policy_dir=policy_dir)
    assert load_dataset("hopper-medium-replay-v5").num_transitions == 400


def test_made_dataset_loads_identically_through_minari(policy_dir):
    import minari

    make_dataset("hopper-medium-v5", transitions=300, num_envs=2, progress=False, policy_dir=policy_dir)
    ours = load_dataset("hopper-medium-v5")
    theirs = minari.load_dataset("seqrl/hopper-v5/medium-v0")
    episodes = list(theirs.iterate_episodes())
    assert np.array_equal(np.concatenate([e.actions for e in episodes]), ours.actions)
    assert np.array_equal(np.concatenate([e.observations[:-1] for e in episodes]).astype(np.float32), ours.observations)
    assert np.array_equal(np.concatenate([e.rewards for e in episodes]).astype(np.float32), ours.rewards)
    assert np.array_equal(np.concatenate([e.terminations for e in episodes]), ours.terminals)
    assert theirs.storage.metadata["ref_min_score"] == pytest.approx(-20.272305)
    assert theirs.spec.env_spec.id == "Hopper-v5"


def test_made_dataset_records_its_seed_policies_and_library_versions(policy_dir):
    import minari
    import mujoco

    path = make_dataset("hopper-medium-expert-v5", seed=3, transitions=300, num_envs=2, progress=False,
                        policy_dir=policy_dir)
    record = read_provenance(path)
    assert (record["name"], record["level"], record["seed"], record["transitions"]) == ("hopper-medium-expert-v5", "medium-expert", 3, 300)
    assert record["policy_files"] == ["expert.safetensors", "medium.safetensors"]
    assert record["made_with"]["mujoco"] == mujoco.__version__ and record["made_with"]["seqrl"]
    assert "seqrl/hopper-v5/medium-expert-v0" in minari.list_local_datasets()  # the extra file leaves Minari be
    assert read_provenance(path.parent) is None  # a folder without one


def test_bad_names_and_missing_policies_are_reported(tmp_path):
    with pytest.raises(DatasetError, match="not a dataset seqrl can make"):
        parse_name("hopper-superb-v5")
    with pytest.raises(DatasetError, match=r"medium-expert\); did you mean 'hopper-medium-v5'\?$"):
        parse_name("hoper-medium-v5")
    with pytest.raises(DatasetError, match="no behaviour policy for Walker2d-v5"):
        make_dataset("walker2d-medium-v5", policy_dir=tmp_path / "none", progress=False)


def test_a_second_maker_waits_for_the_first_and_leaves_its_dataset_alone(policy_dir, minari_store, monkeypatch):
    """Two campaign runs on one dataset: the second waits on the store's lock, then finds it made
    (before the lock it collected the dataset a second time or failed with "already in the store")."""
    import threading
    import time

    from seqrl.collection import datasets
    from seqrl.data.minari_store import making_lock, resolve_minari_id

    made = make_dataset("hopper-medium-v5", transitions=300, num_envs=2, progress=False, policy_dir=policy_dir)
    stored = minari_store / resolve_minari_id("hopper-medium-v5")
    parked = minari_store.parent / "parked"
    made.rename(parked)  # the store lacks it again; the "first maker" below puts it back
    collected = []
    monkeypatch.setattr(datasets, "collect", lambda *args: collected.append(args))
    second = {}
    with making_lock(resolve_minari_id("hopper-medium-v5")):  # the first maker, still at work
        waiter = threading.Thread(target=lambda: second.update(path=make_dataset(
            "hopper-medium-v5", transitions=300, policy_dir=policy_dir, progress=False, if_missing=True)))
        waiter.start()
        time.sleep(0.5)
        assert waiter.is_alive()  # waiting for the lock
        parked.rename(stored)
    waiter.join(timeout=30)
    assert second["path"] == stored and collected == []
    assert load_dataset("hopper-medium-v5").num_transitions == 300
    with pytest.raises(DatasetError, match="--if-missing and --overwrite"):
        make_dataset("hopper-medium-v5", policy_dir=policy_dir, if_missing=True, overwrite=True)


def test_v4_datasets_of_every_level_play_the_v5_policies_where_the_spaces_agree(minari_store):
    from seqrl.behaviour.shipped import own_policy_dir, shipped_policy_dir
    from seqrl.collection.datasets import makeable

    names = makeable()
    for task in ("hopper", "halfcheetah", "walker2d"):
        assert f"{task}-medium-v4" in names and f"{task}-medium-replay-v4" in names
        assert shipped_policy_dir(f"{task.capitalize()}-v4") == own_policy_dir(f"{task}-v5")
    assert "ant-random-v4" in names and "ant-medium-v4" not in names  # Ant-v4 observes 27 values, Ant-v5 105
    path = make_dataset("hopper-medium-v4", transitions=200, num_envs=2, progress=False)
    dataset = load_dataset("hopper-medium-v4")
    assert dataset.env_id == "Hopper-v4" and dataset.num_transitions == 200
    assert read_provenance(path)["policy_files"] == ["medium.safetensors"]
