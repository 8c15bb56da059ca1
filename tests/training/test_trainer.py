import numpy as np
import pytest
import torch

from seqrl.config import TrainConfig
from seqrl.data.formats import load_dataset
from seqrl.data.sampling import SamplerConfig, WindowSampler
from seqrl.models.decision_transformer import DecisionTransformer, DTConfig
from seqrl.training.optim import learning_rate_at
from seqrl.training.trainer import Trainer


def setup(hopper_hdf5, seed=0):
    dataset = load_dataset(hopper_hdf5)
    sampler = WindowSampler(dataset, SamplerConfig(context_length=5, batch_size=16), seed=seed)
    torch.manual_seed(seed)
    model = DecisionTransformer(DTConfig(observation_shape=(11,), act_dim=3, embed_dim=32, n_layer=1, n_head=2,
                                         context_length=5, dropout=0.1))
    return sampler, model


def straight_and_resumed(hopper_hdf5, cfg, tmp_path):
    """The same run trained straight to its end (in tmp_path/a), and stopped (with a checkpoint) at
    step 20 then resumed (in tmp_path/b); returns both trainers."""
    def run(run_dir, stop_at=None):
        sampler, model = setup(hopper_hdf5)
        trainer = Trainer(model, cfg, run_dir=run_dir, progress=False)
        trainer.fit(sampler, steps=stop_at, resume=True)
        return trainer

    straight = run(tmp_path / "a")
    run(tmp_path / "b", stop_at=20)
    return straight, run(tmp_path / "b")


def test_training_lowers_the_loss(hopper_hdf5):
    # actions that are a function of the state, so that there is something to learn (the fixture's
    # are random: a model starting near their mean has nothing left to lower)
    import dataclasses

    sampler, model = setup(hopper_hdf5)
    data = sampler.dataset
    learnable = dataclasses.replace(data, actions=np.tanh(data.observations[:, :3] * 3.0).astype(np.float32))
    sampler = WindowSampler(learnable, SamplerConfig(context_length=5, batch_size=16), seed=0)
    cfg = TrainConfig(steps=150, batch_size=16, learning_rate=1e-3, warmup_steps=10, log_every=1, num_threads=1)
    trainer = Trainer(model, cfg, progress=False)
    losses = []
    for _ in range(cfg.steps):
        from seqrl.training.trainer import batch_to_tensors

        losses.append(float(trainer.train_step(batch_to_tensors(sampler.sample(), trainer.device))["loss"]))
    assert np.mean(losses[-20:]) < 0.7 * np.mean(losses[:20])


def test_warmup_then_constant_and_cosine():
    cfg = TrainConfig(steps=100, learning_rate=1.0, warmup_steps=10, lr_schedule="cosine")
    assert learning_rate_at(4, cfg) == pytest.approx(0.5)
    assert learning_rate_at(10, cfg) == pytest.approx(1.0)
    assert learning_rate_at(100, cfg) == pytest.approx(0.1)
    assert learning_rate_at(55, cfg) == pytest.approx(0.5, abs=1e-9)


def test_resume_gives_bitwise_identical_weights_and_logs(hopper_hdf5, tmp_path):
    cfg = TrainConfig(steps=30, batch_size=16, warmup_steps=5, log_every=5, checkpoint_every=10, num_threads=1)
    straight, resumed = straight_and_resumed(hopper_hdf5, cfg, tmp_path)
    for (name, p), (_, q) in zip(straight.model.state_dict().items(), resumed.model.state_dict().items()):
        assert torch.equal(p, q), name

    def rows(d):
        return [{k: v for k, v in r.items() if k != "steps_per_s"} for r in map(eval_json, (d / "metrics.jsonl").read_text().splitlines())]

    assert rows(tmp_path / "a") == rows(tmp_path / "b")


def eval_json(line):
    import json

    return json.loads(line)


def test_read_jsonl_leaves_out_a_row_being_written_and_names_a_damaged_line(tmp_path):
    from seqrl.utils.logger import read_jsonl
    from seqrl.utils.runs import RunFolderError

    path = tmp_path / "metrics.jsonl"
    path.write_text('{"step": 1}\n\n{"step": 2}\n{"step": 3, "lo')  # a running process is writing row 3
    assert read_jsonl(path) == [{"step": 1}, {"step": 2}]
    path.write_text('{"step": 1}\nnot json\n')
    with pytest.raises(RunFolderError, match=f"^{path}: line 2 is not JSON"):
        read_jsonl(path)
    assert read_jsonl(tmp_path / "missing.jsonl") == []


@pytest.mark.parametrize("keep, kept", [(1, [30]), (2, [20, 30]), (0, [10, 20, 30])])
def test_keep_checkpoints_keeps_the_newest_n_or_all(hopper_hdf5, tmp_path, keep, kept):
    from seqrl.training.checkpoint import latest_training_checkpoint
    from seqrl.training.checkpoint import load_model

    cfg = TrainConfig(steps=30, batch_size=16, warmup_steps=5, log_every=10, checkpoint_every=10,
                      keep_checkpoints=keep, num_threads=1)
    sampler, model = setup(hopper_hdf5)
    trainer = Trainer(model, cfg, run_dir=tmp_path, progress=False)
    trainer.fit(sampler)
    folders = sorted((tmp_path / "checkpoints").glob("step_*"))
    assert [int(f.name.split("_")[1]) for f in folders] == kept
    assert latest_training_checkpoint(tmp_path / "checkpoints").name == "step_00000030"
    # an older kept checkpoint is a model folder of its own, with other weights than the last
    if len(folders) > 1:
        older, _ = load_model(folders[0], "cpu")
        assert not all(torch.equal(p, q) for p, q in zip(older.parameters(), trainer.model.parameters()))


def test_keep_checkpoints_must_not_be_negative():
    from seqrl.config import ConfigError

    with pytest.raises(ConfigError, match="train.keep_checkpoints"):
        TrainConfig(keep_checkpoints=-1)


def test_ema_averages_the_weights_step_by_step(hopper_hdf5):
    """torch's AveragedModel copies the weights at its first update, then ema = d * ema + (1 - d) * w."""
    from seqrl.training.trainer import batch_to_tensors

    sampler, model = setup(hopper_hdf5)
    trainer = Trainer(model, TrainConfig(steps=3, batch_size=16, warmup_steps=0, learning_rate=1e-2, ema_decay=0.9,
                                         num_threads=1), progress=False)
    weights = []
    for _ in range(3):
        trainer.train_step(batch_to_tensors(sampler.sample(), trainer.device))
        weights.append({k: v.clone() for k, v in trainer.model.state_dict().items()})
    averaged = trainer.policy_model.state_dict()
    for name, w in weights[-1].items():
        expected = 0.9 * (0.9 * weights[0][name] + 0.1 * weights[1][name]) + 0.1 * w
        assert torch.allclose(averaged[name].float(), expected.float(), atol=1e-6), name
    assert not torch.equal(averaged["embed_state.weight"], trainer.model.state_dict()["embed_state.weight"])


def test_ema_resumes_exactly_and_its_average_is_the_saved_model(hopper_hdf5, tmp_path):
    from seqrl.training.checkpoint import latest_training_checkpoint, load_model

    cfg = TrainConfig(steps=30, batch_size=16, warmup_steps=5, log_every=5, checkpoint_every=10, num_threads=1,
                      ema_decay=0.8)
    straight, resumed = straight_and_resumed(hopper_hdf5, cfg, tmp_path)
    for mine, theirs in ((straight.model, resumed.model), (straight.policy_model, resumed.policy_model)):
        for (name, p), (_, q) in zip(mine.state_dict().items(), theirs.state_dict().items()):
            assert torch.equal(p, q), name
    saved, _ = load_model(latest_training_checkpoint(tmp_path / "a" / "checkpoints"))
    for name, p in saved.state_dict().items():
        assert torch.equal(p, straight.policy_model.state_dict()[name]), name


def test_ema_decay_must_be_between_0_and_1():
    with pytest.raises(Exception, match="train.ema_decay must be in"):
        TrainConfig(ema_decay=1.0)
