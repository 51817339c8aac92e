from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from tests.conftest import check_figures, compose
from tripose.data.datamodule import EvalBatches
from tripose.retrieval.embed import embed
from tripose.run.builders import build_datamodule, build_trainer
from tripose.run.folders import cpu_bf16, find_checkpoint, load_network
from tripose.train import run

TINY = [
    "data.num_objects=2", "views.db_level=1", "views.train_level=1", "patch.size=32",
    "data.val_per_object=4", "data.test_per_object=6", "data.batch_size=16", "data.steps_per_epoch=3",
    "trainer.max_epochs=1", "trainer.enable_progress_bar=false",
]


def test_tiny_real_training_writes_metrics(tmp_path):
    out = tmp_path / "run"
    cfg = compose(TINY + [f"paths.cache_dir={tmp_path / 'cache'}"], output_dir=out)
    m = run(cfg)
    saved = json.loads((out / "metrics.json").read_text())
    assert set(saved) == set(m)  # every figure returned is on disk
    check_figures(saved, descriptors=out / "test_descriptors.npz")
    assert saved["test/n"] == 12 and saved["test/obj_toy0/n"] == 6
    assert saved["train/steps"] == 3 and saved["time/fit_s"] > 0
    assert (out / "checkpoints" / "last.ckpt").is_file()
    assert list((out / "tensorboard").rglob("events.out.tfevents*"))


def test_ema_checkpoints_hold_the_average_and_the_raw_weights(tmp_path):
    out = tmp_path / "run"
    cfg = compose(TINY + ["trainer.max_epochs=2", "ema_decay=0.5", f"paths.cache_dir={tmp_path / 'cache'}"], output_dir=out)
    assert [c.__class__.__name__ for c in build_trainer(cfg).callbacks].count("WeightEMA") == 1
    assert not any(c.__class__.__name__ == "WeightEMA" for c in build_trainer(compose(TINY)).callbacks)
    run(cfg)
    state = torch.load(out / "checkpoints" / "last.ckpt", weights_only=True, map_location="cpu")
    avg, raw = state["state_dict"], state["current_model_state"]
    assert state["averaging_state"]["n_averaged"].item() == 6  # one update per step, 2 epochs x 3
    assert set(avg) == set(raw)
    # The average trails the raw weights after 6 Adam steps: every weight tensor differs.
    weights = [k for k in avg if k.startswith("net.") and avg[k].is_floating_point() and "running" not in k]
    assert weights and all(not torch.equal(avg[k], raw[k]) for k in weights)
    # What evaluation loads (tripose.evaluate, the Predictor) is the average.
    net = load_network(cfg, out / "checkpoints" / "last.ckpt")
    for k, v in net.state_dict().items():
        assert torch.equal(v, avg[f"net.{k}"])
    # The training's own test ran the best checkpoint's average too: its saved descriptors are the
    # average's, not the raw weights'.
    dm = build_datamodule(cfg)
    dm.setup("test")
    best = find_checkpoint(out, "best")
    saved = torch.from_numpy(np.load(out / "test_descriptors.npz")["f"])
    batches = [b["x"] for b in EvalBatches(dm.sets["test"], dm.fmt, dm.eval_batch_size)]
    bf16 = cpu_bf16(cfg)  # as the training tested
    assert torch.allclose(embed(load_network(cfg, best), iter(batches), bf16), saved, atol=1e-5)
    raw_net = load_network(cfg, best)
    raw_net.load_state_dict({k[4:]: v for k, v in torch.load(best, weights_only=True)["current_model_state"].items()
                             if k.startswith("net.")})
    assert not torch.allclose(embed(raw_net, iter(batches), bf16), saved, atol=1e-3)


@pytest.mark.slow
def test_short_training_learns_three_objects(tmp_path):
    # A few minutes on 2 cores: 3 toy objects, coarse grids, must recognise them.
    cfg = compose(
        [
            "data.num_objects=3", "views.train_level=2", "data.steps_per_epoch=75", "data.batch_size=64",
            "trainer.max_epochs=4", "trainer.enable_progress_bar=false", f"paths.cache_dir={tmp_path / 'cache'}",
        ],
        output_dir=tmp_path / "run",
    )
    m = run(cfg)
    # A collapsed embedding (every descriptor on one point) scores chance, 1/3 here.
    assert m["test/classification"] >= 0.9
    assert m["test/acc_40"] >= 0.6
    assert m["train/steps"] == 300


@pytest.mark.parametrize("noise", ["shapes", "fractal"])
def test_tiny_rgbd_normals_training_and_preview(tmp_path, noise):
    # The 7-plane input (colour, depth, normals) trains end to end, and the preview writes its grids.
    import cv2

    from tripose.preview import run as preview

    out = tmp_path / "run"
    over = TINY + [f"paths.cache_dir={tmp_path / 'cache'}", "patch.channels=[rgb,depth,normals]", f"noise={noise}"]
    m = run(compose(over, output_dir=out))
    check_figures(m, descriptors=out / "test_descriptors.npz")
    paths = preview(compose(over, output_dir=out), batches=2, count=4)
    assert [p.name for p in paths] == ["batch_0.png", "batch_1.png"]
    img = cv2.imread(str(paths[0]))
    assert img.shape == (3 * (32 + 4), 4 * (3 * 32 + 4), 3)
    assert img.std() > 10  # not blank


def test_logging_the_training_triplets_changes_no_draw(tmp_path):
    """The TensorBoard triplet grid keeps a training batch's raw patches instead of drawing one:
    a run with the callback and one without train to the same figures."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from tests.conftest import TINY_REAL

    base = [*TINY_REAL, "trainer.max_epochs=2", "noise=shapes", "data.num_objects=2", f"paths.cache_dir={tmp_path / 'cache'}"]
    with_grid = run(compose([*base, "callbacks.triplets.every_n_epochs=1"], output_dir=tmp_path / "a"))
    without = run(compose([*base, "~callbacks.triplets"], output_dir=tmp_path / "b"))
    keys = [k for k in with_grid if k.startswith("test/") and "time" not in k]
    assert keys and all(with_grid[k] == without[k] for k in keys), {k: (with_grid[k], without[k]) for k in keys}
    events = list((tmp_path / "a" / "tensorboard").rglob("events.out.tfevents*"))
    acc = EventAccumulator(str(events[0].parent), size_guidance={"images": 0})
    acc.Reload()
    assert [e.step for e in acc.Images("train/triplets")] == [1, 4]  # each epoch's first batch (3 steps an epoch)


def test_early_stopping_ends_a_run_whose_metric_stalls(tmp_path):
    """With a zero learning rate the weights, and so the validation figures, never change: the
    first epoch stays the best and a patience of 2 ends the run two epochs later (of 8)."""
    out = tmp_path / "run"
    cfg = compose(TINY + ["trainer.max_epochs=8", "optimizer.lr=0", "early_stop_patience=2",
                          f"paths.cache_dir={tmp_path / 'cache'}"], output_dir=out)
    stop = [c for c in build_trainer(cfg).callbacks if c.__class__.__name__ == "EarlyStopping"]
    assert len(stop) == 1 and stop[0].monitor == cfg.callbacks.model_checkpoint.monitor and stop[0].patience == 2
    assert not any(c.__class__.__name__ == "EarlyStopping" for c in build_trainer(compose(TINY)).callbacks)
    m = run(cfg)
    assert m["train/epochs"] == 3 and m["train/steps"] == 9  # epochs 0, 1, 2 of 8, 3 steps each
    assert find_checkpoint(out, "best").name == "epoch_000.ckpt"  # ties never replace the best
