"""Several processes: rank-aware batch streams, sharded evaluation, and a real 2-process DDP run."""
from __future__ import annotations

import json

import pytest
import torch

from tests.conftest import TINY_REAL
from tests.test_data import tiny_sets  # noqa: F401  (fixture)
from tests.test_evaluate import train_cli
from tripose.augment.noises import WhiteNoise
from tripose.data.datamodule import EvalBatches, TripletBatches
from tripose.data.patches import InputFormat
from tripose.data.streams import stream_seed
from tripose.data.triplets import TripletSampler
from tripose.evaluate import main as evaluate_main


def test_stream_seeds_differ_by_epoch_and_rank():
    seeds = {stream_seed(0, e, r) for e in range(20) for r in range(8)}
    assert len(seeds) == 160 and all(0 <= s < 2**63 for s in seeds)
    assert stream_seed(5, 3, 1) == stream_seed(5, 3, 1)
    with pytest.raises(ValueError, match="rank must be >= 0"):
        stream_seed(0, 0, -1)


def _batches(tiny, position):
    tr, db = tiny[0]["train"], tiny[0]["db"]
    sampler = TripletSampler(tr.obj, tr.q, db.obj, db.q, seed=0)
    ds = TripletBatches(tr, db, sampler, WhiteNoise(seed=3), InputFormat(("rgb", "depth")), batch=8, steps=2,
                        position=lambda: position)
    return torch.cat([b["x"] for b in ds])


def test_each_rank_and_epoch_draws_its_own_batches(tiny_sets):  # noqa: F811
    a = _batches(tiny_sets, (2, 0))
    assert torch.equal(a, _batches(tiny_sets, (2, 0)))  # replayable from (epoch, rank) alone
    assert not torch.equal(a, _batches(tiny_sets, (2, 1)))  # another rank: other triplets and noise
    assert not torch.equal(a, _batches(tiny_sets, (3, 0)))


def test_eval_shards_cover_the_set_once(tiny_sets):  # noqa: F811
    s = tiny_sets[0]["db"]
    fmt = InputFormat(("rgb",))
    idx = [torch.cat([b["index"] for b in EvalBatches(s, fmt, batch=5, rank=r, world=3)]) for r in range(3)]
    assert torch.equal(torch.cat(idx), torch.arange(len(s)))
    assert max(map(len, idx)) - min(map(len, idx)) <= 1
    with pytest.raises(ValueError, match="cannot be shared by"):
        EvalBatches(s.subset(torch.arange(2)), fmt, rank=0, world=3)


@pytest.mark.slow
def test_two_process_ddp_metrics_equal_a_single_process_evaluation(tmp_path):
    """``trainer=ddp`` with 2 CPU processes (gloo): the test figures that rank 0 writes, from
    the queries gathered across ranks, equal ``tripose.evaluate`` of the same checkpoint in
    one process."""
    cache = tmp_path / "cache"
    run = train_cli(tmp_path / "run", cache, ["trainer=ddp", "trainer.devices=2", "data.num_objects=2",
                                              "data.test_per_object=7", *TINY_REAL, "trainer.max_epochs=2"])
    assert (run / "train_ddp_process_1.log").is_file()  # the second rank's own Hydra log: 2 processes ran
    ddp = json.loads((run / "metrics.json").read_text())
    assert ddp["test/n"] == 14 and ddp["train/steps"] == 6
    single = evaluate_main([f"run_dir={run}", f"out={tmp_path / 'eval'}", f"paths.cache_dir={cache}"])
    keys = [k for k in ddp if k.startswith("test/")]
    assert len(keys) > 20
    for k in keys:
        assert single[k] == pytest.approx(ddp[k], abs=1e-6), k
