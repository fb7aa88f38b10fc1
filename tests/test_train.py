"""Training: the loss goes down on a few rendered views; checkpoints resume exactly."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest
import torch

from arm_nbv.config import to_dict
from arm_nbv.data import DataOptions, list_objects, load_object, object_list, render_dataset
from arm_nbv.errors import ArmNbvError
from arm_nbv.nn import ModelConfig, load_model
from arm_nbv.nn.loss import (view_calibration_loss, view_log_means, view_log_ratio, view_pair_ranking_loss,
                             view_ranking_loss)
from arm_nbv.train import TrainConfig, Trainer, TrainingData, train

TINY = ModelConfig(input_height=16, input_width=16, encoder_channels=(8, 8), feature_dim=8, pe_frequencies=2,
                   feat_hidden=16, agg_dim=8, lstm_hidden=8, out_hidden=16, steps=4)


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("views")
    render_dataset(out, object_list("11,12"), seed=0, opts=DataOptions(views=6, size=16), progress=False)
    return out


def _cfg(**kw) -> TrainConfig:
    base = dict(model=TINY, steps=60, lr=3e-3, lr_min=3e-3, warmup_steps=1, objects_per_batch=2, rays_per_object=64,
                log_every=10, checkpoint_minutes=100.0)
    base.update(kw)
    return TrainConfig(**base)


def test_loss_goes_down(data_dir):
    torch.set_num_threads(1)
    data = TrainingData(list_objects(data_dir), 16, 16, progress=False)
    trainer = Trainer(_cfg(), data, torch.device("cpu"))
    losses = [trainer.train_step().loss for _ in range(60)]
    assert np.all(np.isfinite(losses))
    assert np.mean(losses[-10:]) < np.mean(losses[:10]) - 0.5


def test_train_writes_log_and_checkpoints_and_resumes_exactly(data_dir, tmp_path):
    torch.set_num_threads(1)
    straight = train(_cfg(steps=12), data_dir, tmp_path / "a", progress=False)
    assert straight["steps"] == 12
    rows = list(csv.DictReader(open(tmp_path / "a" / "log.csv")))
    assert [int(r["step"]) for r in rows] == [10]
    model = load_model(tmp_path / "a" / "model.pt")
    assert model.config == TINY
    # a zero time budget stops before the first step
    first = train(_cfg(steps=12), data_dir, tmp_path / "b", progress=False, minutes=0.0)
    assert first["steps"] == 0 and first["stopped_by_time"]
    # 12 steps in one go == 6 steps, a checkpoint, then 6 more resumed from it
    blob_dir = tmp_path / "c"
    cfg6 = _cfg(steps=12)
    from arm_nbv.nn.checkpoint import save_checkpoint

    data = TrainingData(list_objects(data_dir), 16, 16, progress=False)
    tr = Trainer(cfg6, data, torch.device("cpu"))
    for _ in range(6):
        tr.train_step()
    save_checkpoint(blob_dir / "last.pt", tr.model, {"train_config": to_dict(cfg6)}, optimizer=tr.state(), step=tr.step)
    resumed = train(cfg6, data_dir, blob_dir, progress=False, resume=True)
    assert resumed["steps"] == 12
    a = load_model(tmp_path / "a" / "model.pt").state_dict()
    b = load_model(blob_dir / "model.pt").state_dict()
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=1e-6)
    # a run saved before a setting existed resumes when that setting is at its default ...
    old = to_dict(cfg6)
    del old["train_only"]
    save_checkpoint(tmp_path / "d" / "last.pt", tr.model, {"train_config": old}, optimizer=tr.state(), step=tr.step)
    assert train(cfg6, data_dir, tmp_path / "d", progress=False, resume=True)["steps"] == 12
    # ... and not with other settings
    from arm_nbv.errors import CheckpointError

    with pytest.raises(CheckpointError, match="other settings"):
        train(_cfg(steps=14), data_dir, tmp_path / "d", progress=False, resume=True)


def test_processes_share_each_step_and_train_as_one_process_does(data_dir, tmp_path):
    """Two data-parallel processes draw the same batches, average their gradients and end
    with the one-process run's weights (to float rounding), also when they resume a
    one-process checkpoint."""
    from arm_nbv.nn.checkpoint import read_checkpoint, save_checkpoint

    torch.set_num_threads(1)
    cfg = _cfg(steps=8, objects_per_batch=4, log_every=4)
    one = train(cfg, data_dir, tmp_path / "one", progress=False)
    two = train(cfg, data_dir, tmp_path / "two", progress=False, processes=2)
    assert one["steps"] == two["steps"] == 8
    a = load_model(tmp_path / "one" / "model.pt").state_dict()
    b = load_model(tmp_path / "two" / "model.pt").state_dict()
    start = Trainer(cfg, TrainingData(list_objects(data_dir), 16, 16, progress=False), torch.device("cpu"))
    assert max(float((a[k] - start.model.state_dict()[k]).abs().max()) for k in a) > 1e-3  # the runs did move
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=1e-5)
    rows_one = list(csv.DictReader(open(tmp_path / "one" / "log.csv")))
    rows_two = list(csv.DictReader(open(tmp_path / "two" / "log.csv")))
    assert [r["step"] for r in rows_two] == ["4", "8"]
    for r1, r2 in zip(rows_one, rows_two):  # the logged loss is the whole step's, not one process's
        assert float(r2["loss"]) == pytest.approx(float(r1["loss"]), abs=1e-4)
    assert read_checkpoint(tmp_path / "two" / "model.pt")["meta"]["processes"] == 2
    for _ in range(4):
        start.train_step()
    save_checkpoint(tmp_path / "half" / "last.pt", start.model, {"train_config": to_dict(cfg)},
                    optimizer=start.state(), step=start.step)
    assert train(cfg, data_dir, tmp_path / "half", progress=False, resume=True, processes=2)["steps"] == 8
    c = load_model(tmp_path / "half" / "model.pt").state_dict()
    for k in a:
        torch.testing.assert_close(a[k], c[k], rtol=0, atol=1e-5)
    with pytest.raises(ArmNbvError, match="multiple of --processes"):
        train(_cfg(objects_per_batch=3), data_dir, tmp_path / "odd", progress=False, processes=2)
    with pytest.raises(ArmNbvError, match="at least 1"):
        train(cfg, data_dir, tmp_path / "none", progress=False, processes=0)


def test_init_starts_from_a_checkpoint_and_may_only_grow_mlp_out(data_dir, tmp_path):
    """``init`` copies the weights of a first run (same architecture, or the same one with
    ``out_reads_marcher`` and/or ``out_reads_angles`` switched on); any other architecture
    is refused by name."""
    from dataclasses import replace

    from arm_nbv.errors import CheckpointError

    torch.set_num_threads(1)
    train(_cfg(steps=6), data_dir, tmp_path / "first", progress=False)
    start = load_model(tmp_path / "first" / "model.pt").state_dict()
    zero = train(_cfg(steps=6), data_dir, tmp_path / "same", progress=False, minutes=0.0,
                 init=tmp_path / "first" / "model.pt")
    assert zero["steps"] == 0
    same = load_model(tmp_path / "same" / "model.pt").state_dict()
    for k in start:
        torch.testing.assert_close(same[k], start[k], rtol=0, atol=0)
    grown_cfg = _cfg(steps=1, model=replace(TINY, out_reads_marcher=True))
    train(grown_cfg, data_dir, tmp_path / "grown", progress=False, init=tmp_path / "first" / "model.pt")
    grown = load_model(tmp_path / "grown" / "model.pt")
    assert grown.config.out_reads_marcher
    w = grown.mlp_out[0].weight
    assert w.shape[1] == start["mlp_out.0.weight"].shape[1] + TINY.lstm_hidden
    assert float(w[:, -TINY.lstm_hidden:].abs().max()) > 0  # one step has moved the new weights off zero
    both_cfg = _cfg(steps=1, model=replace(TINY, out_reads_marcher=True, out_reads_angles=True))
    train(both_cfg, data_dir, tmp_path / "both", progress=False, init=tmp_path / "grown" / "model.pt")
    both = load_model(tmp_path / "both" / "model.pt")
    assert both.config.out_reads_angles and both.mlp_out[0].weight.shape[1] == w.shape[1] + 3
    # a resumed run keeps where its weights came from
    train(_cfg(steps=4), data_dir, tmp_path / "more", progress=False, minutes=0.0, init=tmp_path / "first" / "model.pt")
    train(_cfg(steps=4), data_dir, tmp_path / "more", progress=False, resume=True, init=tmp_path / "first" / "model.pt")
    from arm_nbv.nn.checkpoint import read_checkpoint

    meta = read_checkpoint(tmp_path / "more" / "model.pt")["meta"]
    assert meta["steps"] == 4 and meta["init"] == str(tmp_path / "first" / "model.pt") and meta["init_steps"] == 6
    with pytest.raises(CheckpointError, match="architecture differs"):
        train(_cfg(steps=1, model=replace(TINY, agg_dim=12)), data_dir, tmp_path / "other", progress=False,
              init=tmp_path / "first" / "model.pt")


def test_train_only_moves_those_modules_and_keeps_the_rest(data_dir):
    torch.set_num_threads(1)
    data = TrainingData(list_objects(data_dir), 16, 16, progress=False)
    tr = Trainer(_cfg(train_only=("mlp_out",)), data, torch.device("cpu"))
    before = {k: v.clone() for k, v in tr.model.state_dict().items()}
    for _ in range(3):
        tr.train_step()
    after = tr.model.state_dict()
    moved = {k.split(".")[0] for k in before if not torch.equal(before[k], after[k])}
    assert moved == {"mlp_out"}
    with pytest.raises(ArmNbvError, match="no module marcher; its modules are encoder, "):
        Trainer(_cfg(train_only=("marcher",)), data, torch.device("cpu"))


def test_object_rays_draw_that_share_of_the_rays_on_the_object(data_dir):
    folders = list_objects(data_dir)
    data = TrainingData(folders, 16, 16, progress=False, masks=True)
    masks = [load_object(f, size=16, mask=True).mask.reshape(-1, 16 * 16) for f in folders]  # as stored on disk
    shares = {}
    for frac in (0.0, 0.75):
        trainer = Trainer(_cfg(object_rays=frac, objects_per_batch=2, rays_per_object=64), data, torch.device("cpu"))
        on = []
        for _ in range(20):
            for o, tgt, pix, _ in trainer.sample_batch()["drawn"]:
                assert masks[o][tgt].any()  # every view of the test objects sees the object
                on.append(masks[o][tgt][pix.numpy()])
        on = np.stack(on)  # (draws, rays)
        shares[frac] = (on[:, :48].mean(), on.mean())
    assert shares[0.75][0] == 1.0  # the first 75 % of the rays are all on the object
    assert shares[0.0][1] < 0.6 < shares[0.75][1]
    with pytest.raises(ValueError, match="object_rays"):
        _cfg(object_rays=1.5)


def test_loss_settings_are_checked():
    assert _cfg(nll_beta=0.5, depth_weight=0.0).nll_beta == 0.5
    for bad in (dict(nll_beta=-0.1), dict(nll_beta=1.5), dict(depth_weight=-1.0)):
        with pytest.raises(ValueError, match="nll_beta"):
            _cfg(**bad)
    with pytest.raises(ValueError, match="nearest_probability"):
        _cfg(nearest_probability=1.2)
    with pytest.raises(ValueError, match="view_weight"):
        _cfg(view_weight=-1.0)


def test_view_weight_adds_the_view_term_to_the_loss(data_dir):
    torch.set_num_threads(1)
    data = TrainingData(list_objects(data_dir), 16, 16, progress=False)
    losses = {}
    for w in (0.0, 2.0):
        trainer = Trainer(_cfg(view_weight=w, seed=3), data, torch.device("cpu"))
        batch = trainer.sample_batch()
        torch.manual_seed(0)
        losses[w] = trainer.forward(batch).loss.item()
        mu, logvar, _ = trainer.model(batch["origins"], batch["dirs"], trainer.references(batch))
    torch.manual_seed(0)  # the same draws as the forward above
    view = view_calibration_loss(mu, logvar, batch["target"], 64).mean().item()
    assert view > 0.01
    assert losses[2.0] - losses[0.0] == pytest.approx(2.0 * view, rel=1e-4)
    with pytest.raises(ArmNbvError, match="--view-weight calibrates .* entropy has its own loss"):
        Trainer(_cfg(view_weight=1.0), data, torch.device("cpu"), method="entropy")


def test_views_per_object_draw_each_object_that_many_times_and_the_rank_term_joins_the_loss(data_dir):
    """``views_per_object`` 2: the step's 4 entries are 2 objects twice each, every entry
    with its own target view; ``rank_weight`` adds the spread of the log ratios within each
    object (the same draws by hand)."""
    torch.set_num_threads(1)
    data = TrainingData(list_objects(data_dir), 16, 16, progress=False)
    trainer = Trainer(_cfg(objects_per_batch=4, views_per_object=2, seed=5), data, torch.device("cpu"))
    pairs, targets = [], []
    for _ in range(20):
        drawn = trainer.sample_batch()["drawn"]
        pairs += [drawn[0][0] == drawn[1][0], drawn[2][0] == drawn[3][0]]
        targets.append(drawn[0][1] != drawn[1][1])
    assert all(pairs) and 0 < np.mean(targets) < 1  # the same object, mostly another view
    losses = {}
    for w in (0.0, 3.0):
        trainer = Trainer(_cfg(objects_per_batch=4, views_per_object=2, view_weight=1.0, rank_weight=w, seed=3),
                          data, torch.device("cpu"))
        batch = trainer.sample_batch()
        torch.manual_seed(0)
        losses[w] = trainer.forward(batch).loss.item()
        mu, logvar, _ = trainer.model(batch["origins"], batch["dirs"], trainer.references(batch))
    torch.manual_seed(0)
    ratio = view_log_ratio(mu, logvar, batch["target"], 64)
    spread = ((ratio[0] - ratio[1]) ** 2 + (ratio[2] - ratio[3]) ** 2).item() / 8  # each is ± half its gap
    assert view_ranking_loss(ratio, 2).item() == pytest.approx(spread, rel=1e-5)
    assert losses[3.0] - losses[0.0] == pytest.approx(3.0 * spread, rel=1e-3, abs=1e-6)
    # the term ignores a factor shared by an object's views, and nothing else
    assert view_ranking_loss(torch.tensor([0.5, 0.5, -2.0, -2.0]), 2).item() == 0.0
    assert view_ranking_loss(torch.tensor([0.0, 1.0, 0.0, 0.0]), 2).item() == pytest.approx(0.125)
    with pytest.raises(ValueError, match="groups"):
        view_ranking_loss(torch.zeros(3), 2)
    with pytest.raises(ValueError, match="views_per_object"):
        _cfg(objects_per_batch=4, views_per_object=3)
    with pytest.raises(ValueError, match="rank_weight"):
        _cfg(rank_weight=1.0)
    with pytest.raises(ArmNbvError, match="whole objects"):
        Trainer(_cfg(objects_per_batch=4, views_per_object=4), data, torch.device("cpu"), world=2)


def test_the_pair_ranking_term_costs_only_misordered_pairs_by_their_error_gap(data_dir):
    """``view_pair_ranking_loss`` by hand, and ``rank_loss="pairs"`` puts it in the loss."""
    f = lambda x: 0.1 * math.log1p(math.exp(x / 0.1))  # noqa: E731  scale · softplus(x / scale)
    # one object of 3 views: errors (log) 0, 1, 3; uncertainties (log) 0, 2, 1
    u, e = torch.tensor([0.0, 2.0, 1.0]), torch.tensor([0.0, 1.0, 3.0])
    by_hand = (1.0 * f(-(2.0 - 0.0)) + 3.0 * f(-(1.0 - 0.0)) + 2.0 * f(-(1.0 - 2.0))) / 3  # pairs (1,0), (2,0), (2,1)
    assert view_pair_ranking_loss(u, e, 3).item() == pytest.approx(by_hand, rel=1e-5)
    assert by_hand == pytest.approx(2.0 * 1.0 / 3, rel=1e-3)  # only the misordered pair (2, 1) costs: |Δe| · |Δu|
    # a shared factor, a uniform shift of the errors or of the uncertainties changes nothing
    assert view_pair_ranking_loss(u + 5.0, e - 2.0, 3).item() == pytest.approx(by_hand, rel=1e-5)
    assert view_pair_ranking_loss(torch.tensor([0.0, 0.0]), torch.tensor([1.0, 1.0]), 2).item() == 0.0
    with pytest.raises(ValueError, match="groups"):
        view_pair_ranking_loss(torch.zeros(3), torch.zeros(3), 2)
    with pytest.raises(ValueError, match="rank_loss"):
        _cfg(objects_per_batch=4, views_per_object=2, rank_weight=1.0, rank_loss="order")
    torch.set_num_threads(1)
    data = TrainingData(list_objects(data_dir), 16, 16, progress=False)
    losses = {}
    for w in (0.0, 3.0):
        trainer = Trainer(_cfg(objects_per_batch=4, views_per_object=2, view_weight=1.0, rank_weight=w,
                               rank_loss="pairs", seed=3), data, torch.device("cpu"))
        batch = trainer.sample_batch()
        torch.manual_seed(0)
        losses[w] = trainer.forward(batch).loss.item()
        mu, logvar, _ = trainer.model(batch["origins"], batch["dirs"], trainer.references(batch))
    torch.manual_seed(0)
    log_unc, log_err = view_log_means(mu, logvar, batch["target"], 64)
    term = view_pair_ranking_loss(log_unc, log_err, 2).item()
    assert term > 0
    assert losses[3.0] - losses[0.0] == pytest.approx(3.0 * term, rel=1e-3, abs=1e-6)


def test_references_come_from_the_nearest_pool_with_that_probability(data_dir):
    data = TrainingData(list_objects(data_dir), 16, 16, progress=False)
    for p, expect in ((1.0, 1.0), (0.0, None)):
        trainer = Trainer(_cfg(nearest_probability=p, nearest_pool=3, min_references=2, max_references=2,
                               objects_per_batch=1), data, torch.device("cpu"))
        inside = []
        for _ in range(40):
            o, tgt, _, refs = trainer.sample_batch()["drawn"][0]
            # in the pool: no more than two other views are nearer to the target by direction
            cos = data.directions[o] @ data.directions[o][tgt]
            cos[tgt] = -np.inf
            inside.append(all((cos > cos[r]).sum() < 3 for r in refs))
        if expect is not None:
            assert np.mean(inside) == expect
        else:  # 2 of 5 other views anywhere: both in the pool of 3 with probability 3/10
            assert np.mean(inside) < 0.6


def test_bench_train_prints_each_configuration_against_one_process(data_dir, capsys):
    import argparse
    import json

    from arm_nbv.commands.bench import train as bench

    parser = argparse.ArgumentParser()
    bench.add_arguments(parser)
    assert bench.main(parser.parse_args(["--data", str(data_dir), "--steps", "20", "--configs", "2x1"])) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    figures = json.loads(lines[-1])
    assert figures["speedup_1x1"] == 1.0 and figures["s_per_step_1x1"] > 0
    assert 0.2 < figures["speedup_2x1"] < 4.0
    assert figures["max_weight_diff_2x1"] < 1e-4  # the same 20 steps as one process took
    assert any(line.startswith("2x1") for line in lines)
    from arm_nbv.bench.train import _configs

    with pytest.raises(ArmNbvError, match="PROCESSESxTHREADS"):
        _configs("two")


# Every flag of `arm-nbv train` before its flags came from TrainConfig's fields.
EARLIER_FLAGS = (
    "--data", "--out", "--steps", "--minutes", "--lr", "--lr-min", "--batch-objects", "--rays", "--depth-weight",
    "--nll-beta", "--view-weight", "--views-per-object", "--rank-weight", "--rank-loss", "--rank-scale",
    "--object-rays", "--nearest-probability", "--train-only", "--model-config", "--max-objects", "--seed",
    "--method", "--device", "--threads", "--processes", "--checkpoint-minutes", "--resume", "--init", "--no-progress",
)


def _train_args(*words: str):
    from arm_nbv.cli import build_parser

    argv = ["train", "--data", "DATA", "--out", "OUT", *words]
    return build_parser(argv).parse_args(argv)


def test_the_train_command_keeps_every_earlier_flag_and_fills_train_config_from_them(tmp_path):
    import argparse
    import re

    from arm_nbv.commands.train import add_arguments, train_config

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    listed = [line.strip().split("  ")[0] for line in parser.format_help().splitlines() if line.startswith("  -")]
    options = {word.rstrip(",") for line in listed for word in line.split() if word.startswith("-")}
    assert set(EARLIER_FLAGS) <= options
    assert {"--objects-per-batch", "--rays-per-object", "--warmup-steps", "--config"} <= options
    assert train_config(_train_args()) == TrainConfig()
    (tmp_path / "model.yaml").write_text("input_height: 16\ninput_width: 16\nlstm_hidden: 8\n")
    cfg = train_config(_train_args(
        "--steps", "7", "--lr", "1e-3", "--lr-min", "1e-5", "--batch-objects", "6", "--rays", "32",
        "--depth-weight", "0.5", "--nll-beta", "0.25", "--view-weight", "2", "--views-per-object", "2",
        "--rank-weight", "3", "--rank-loss", "pairs", "--rank-scale", "0.2", "--object-rays", "0.5",
        "--nearest-probability", "0.8", "--train-only", "mlp_out, encoder", "--seed", "4",
        "--checkpoint-minutes", "2.5", "--model-config", str(tmp_path / "model.yaml")))
    assert cfg == TrainConfig(
        model=ModelConfig(input_height=16, input_width=16, lstm_hidden=8), steps=7, lr=1e-3, lr_min=1e-5,
        objects_per_batch=6, rays_per_object=32, depth_weight=0.5, nll_beta=0.25, view_weight=2.0,
        views_per_object=2, rank_weight=3.0, rank_loss="pairs", rank_scale=0.2, object_rays=0.5,
        nearest_probability=0.8, train_only=("mlp_out", "encoder"), seed=4, checkpoint_minutes=2.5)
    assert train_config(_train_args("--objects-per-batch", "6", "--rays-per-object", "32")) == TrainConfig(
        objects_per_batch=6, rays_per_object=32)
    with pytest.raises(SystemExit):
        _train_args("--rank-loss", "order")
    with pytest.raises(ArmNbvError, match="the command line: views_per_object must be ≥ 1 and divide objects_per_b"):
        train_config(_train_args("--batch-objects", "3", "--views-per-object", "2"))


def test_the_train_command_trains_from_a_config_file_under_its_flags(data_dir, tmp_path, capsys):
    """``--config``: TrainConfig's fields, the model's among them, from YAML; a flag given
    wins over the file; an unknown key names the file and the key before anything runs."""
    import json
    import re

    import yaml

    from arm_nbv.commands import train as command
    from arm_nbv.errors import ConfigError

    torch.set_num_threads(1)
    settings = tmp_path / "settings.yaml"
    settings.write_text(yaml.safe_dump({**to_dict(_cfg()), "steps": 100}))
    args = _train_args("--config", str(settings), "--steps", "3", "--no-progress")
    args.data, args.out = str(data_dir), str(tmp_path / "run")
    assert command.main(args) == 0
    model = re.escape(str(tmp_path / "run" / "model.pt"))
    assert re.fullmatch(rf"trained 3 steps in [\d.]+ min on 2 objects; model: {model}\n", capsys.readouterr().out)
    saved = json.loads((tmp_path / "run" / "train_config.json").read_text())
    assert saved == to_dict(_cfg(steps=3))
    assert load_model(tmp_path / "run" / "model.pt").config == TINY
    settings.write_text("steps: 3\nbatch_objects: 2\n")
    unknown = f"^{re.escape(str(settings))}, key 'batch_objects': unknown key; known keys of TrainConfig"
    with pytest.raises(ConfigError, match=unknown):
        command.main(args)
