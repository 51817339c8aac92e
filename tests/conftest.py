"""Shared fixtures: small object sets and a composed config for fast real runs."""
from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = ROOT.parent / "shared" / "data"


@pytest.fixture(scope="session")
def renderer():
    from tripose.render.renderer import Renderer

    r = Renderer(64, 64)
    yield r
    r.close()


def compose(overrides: list[str] | None = None, output_dir: str | Path = "/tmp/tripose-test"):
    """Composes conf/train.yaml outside of @hydra.main, with hydra's runtime values filled."""
    from hydra import compose as hcompose
    from hydra import initialize_config_dir
    from omegaconf import OmegaConf, open_dict

    import tripose.run.config  # noqa: F401  (registers the resolvers)

    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = hcompose(config_name="train", overrides=overrides or [], return_hydra_config=True)
    # Outside @hydra.main, ${hydra:...} has no runtime: pin the paths it would give.
    with open_dict(cfg):
        cfg.paths.root_dir = str(ROOT)
        cfg.paths.output_dir = str(output_dir)
        del cfg["hydra"]
    OmegaConf.resolve(cfg)
    return cfg


#: The smallest real training through ``tripose.train.run``: coarse grids, 32 px, 3 steps. Its
#: runs answer with retrieval's own poses (``retrieval.pose_refine=none``): the tests built on them
#: check retrieval; refinement has its own (tests/test_refine_*.py, test_predictor's refine tests).
TINY_REAL = [
    "views.db_level=0", "views.train_level=1", "views.inplane=false", "patch.size=32", "data.val_per_object=3",
    "data.batch_size=16", "data.steps_per_epoch=3", "trainer.max_epochs=1", "trainer.enable_progress_bar=false",
    "retrieval.pose_refine=none",
]


def run_tiny(overrides: list[str], tmp_path: Path) -> dict:
    """Trains and tests with ``overrides + TINY_REAL`` into ``tmp_path/run``; returns the saved metrics.json."""
    import json

    from tripose.train import run

    out = tmp_path / "run"
    run(compose([*overrides, f"paths.cache_dir={tmp_path / 'cache'}", *TINY_REAL], output_dir=out))
    return json.loads((out / "metrics.json").read_text())


def check_figures(m: dict, prefix: str = "test", descriptors: Path | None = None) -> None:
    """Checks relations between a run's figures that any correct evaluation keeps and a broken one
    (a wrong per-object split, a swapped denominator, a metrics file from another model) misses:

    - acc_10 <= acc_20 <= acc_40, and acc_t_all = acc_t x classification (the paper's acc_t is over
      the correctly classified queries, acc_t_all over all of them);
    - the overall figures are the n-weighted means of the per-object ones;
    - with ``descriptors`` (the run's test_descriptors.npz), classification is the fraction of saved
      predictions that name the right object, and there is one saved query per counted one.
    """
    import numpy as np

    n = m[f"{prefix}/n"]
    cls = m[f"{prefix}/classification"]
    assert m[f"{prefix}/acc_10"] <= m[f"{prefix}/acc_20"] <= m[f"{prefix}/acc_40"]
    for t in (10, 20, 40):
        assert m[f"{prefix}/acc_{t}_all"] == pytest.approx(m[f"{prefix}/acc_{t}"] * cls, abs=1e-9)
    objs = sorted({k.split("/")[1] for k in m if k.startswith(f"{prefix}/obj_") and k.endswith("/n")})
    assert objs and sum(m[f"{prefix}/{o}/n"] for o in objs) == n
    for key in ("classification", "acc_20_all"):
        assert sum(m[f"{prefix}/{o}/{key}"] * m[f"{prefix}/{o}/n"] for o in objs) / n == pytest.approx(m[f"{prefix}/{key}"])
    if descriptors is not None:
        d = np.load(descriptors)
        assert len(d["obj"]) == n
        assert float((d["pred_obj"] == d["obj"]).mean()) == pytest.approx(cls)
