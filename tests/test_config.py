from __future__ import annotations

import pytest
from hydra.utils import instantiate

from tests.conftest import ROOT, compose
from tripose.run.config import ConfigError, validate

GROUPS = {p.name: sorted(f.stem for f in p.glob("*.yaml")) for p in (ROOT / "conf").iterdir() if p.is_dir()}
EXPERIMENTS = GROUPS.pop("experiment")
GROUPS.pop("hydra")
#: Groups of settings across the config (`# @package _global_`), not in the defaults list: added
#: with `+group=option`, as the experiments are.
GLOBAL = {g for g in GROUPS if all((ROOT / "conf" / g / f"{o}.yaml").read_text().startswith("# @package _global_")
                                   for o in GROUPS[g])}


@pytest.mark.parametrize("group,option", [(g, o) for g, opts in GROUPS.items() for o in opts])
def test_every_group_option_composes(group, option):
    if group in GLOBAL:
        validate(compose([f"+{group}={option}"]))
        return
    cfg = compose([f"{group}={option}"])
    validate(cfg)
    assert cfg[group] is not None


def test_the_in_plane_group_switches_every_set_and_the_roll():
    assert GLOBAL == {"inplane"}
    on, off = compose(["+inplane=with"]), compose(["+inplane=without"])
    assert (on.views.inplane_max, on.augment.inplane_deg) == (45.0, 7.5)
    assert (off.views.inplane_max, off.augment.inplane_deg) == (0.0, 0.0)


@pytest.mark.parametrize("name", EXPERIMENTS)
def test_every_experiment_composes_and_instantiates(name, tmp_path):
    from pathlib import Path

    cfg = compose([f"+experiment={name}"], output_dir=tmp_path)
    validate(cfg)
    if cfg.data.get("root") and not Path(cfg.data.root).is_dir():
        pytest.skip(f"{name} reads {cfg.data.root}, absent here")
    net = instantiate(cfg.model)
    loss = instantiate(cfg.loss)
    planes = {"rgb": 3, "depth": 1, "normals": 3}
    assert net.in_channels == sum(planes[c] for c in cfg.patch.channels)
    assert loss.kind == cfg.loss.kind
    instantiate(cfg.noise)
    instantiate(cfg.data.objects)
    instantiate(cfg.optimizer)(net.parameters())


def test_in_channels_follow_patch_channels():
    cfg = compose(["patch.channels=[depth]"])
    assert cfg.model.in_channels == 1
    assert instantiate(cfg.model).in_channels == 1
    assert compose(["patch.channels=[rgb,depth,normals]"]).model.in_channels == 7
    assert compose(["patch.channels=[depth,normals]"]).model.in_channels == 4
    with pytest.raises(Exception, match="patch.channels: unknown channel 'normal'"):
        compose(["patch.channels=[rgb,normal]"])  # fails while composing, naming the key


@pytest.mark.parametrize(
    "override,key",
    [
        ("loss.margin=3.0", "loss.margin"),
        ("model.descriptor_dim=0", "model.descriptor_dim"),
        ("patch.size=16", "patch.size"),
        ("data.num_objects=0", "data.num_objects"),
        ("views.distance=0.1", "views.distance"),
        ("loss.margin_scale=0", "loss.margin_scale"),
        ("patch.rgb_norm=imagenet", "patch.rgb_norm"),
        ("augment.inplane_deg=-5", "augment.inplane_deg"),
        ("ema_decay=1.0", "ema_decay"),
        ("ema_decay=0", "ema_decay"),
        ("early_stop_patience=0", "early_stop_patience"),
        ("early_stop_patience=2.5", "early_stop_patience"),
        ("early_stop_patience=5 callbacks.model_checkpoint.monitor=null", "early_stop_patience"),
        ("members=0", "members"),
        ("render_workers=0", "render_workers"),
        ("render_workers=many", "render_workers"),
        ("retrieval.aspect_tol=-0.1", "retrieval.aspect_tol"),
        ("retrieval.aspect_tol=true", "retrieval.aspect_tol"),
    ],
)
def test_bad_values_name_their_key(override, key):
    cfg = compose(override.split())
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        validate(cfg)


def test_members_are_refused_under_ddp():
    validate(compose(["members=2"]))
    with pytest.raises(ConfigError, match="members=2 .* trainer.strategy=ddp"):
        validate(compose(["members=2", "trainer=ddp"]))


def test_unknown_channel_names_key():
    with pytest.raises(Exception, match="patch.channels"):
        compose(["patch.channels=[rgb,thermal]"])


def test_bad_value_fails_before_rendering(tmp_path):
    from tripose.train import run

    cfg = compose(["loss.margin=2.0", f"paths.cache_dir={tmp_path / 'cache'}"], output_dir=tmp_path)
    with pytest.raises(ConfigError, match="loss.margin"):
        run(cfg)
    assert not (tmp_path / "cache").exists()


@pytest.mark.parametrize("override, key", [
    ("data.real_train_fraction=1.5", "data.real_train_fraction"),
    ("data.p_real=-0.1", "data.p_real"),
    ("data.p_real_background=2", "data.p_real_background"),
])
def test_real_data_keys_checked(override, key):
    from tripose.run.config import ConfigError, validate

    cfg = compose(["data=linemod", "data.root=/nowhere", override])
    with pytest.raises(ConfigError, match=key):
        validate(cfg)


def test_linemod_and_bigbird_configs_compose():
    cfg = compose(["data=linemod", "data.root=/x"])
    assert cfg.patch.cube == 0.25 and cfg.views.distance == 1.0 and cfg.augment.color.gain == [0.4, 1.2]
    assert cfg.trainer.max_epochs == 150 and cfg.data.names[8] == "driller"
    # Command-line values still win over what the data config sets.
    assert compose(["data=linemod", "patch.cube=0.3"]).patch.cube == 0.3
    cfg = compose(["data=bigbird", "data.root=/x"])
    assert cfg.data.objects._target_.endswith("BigBirdObjects") and cfg.views.distance == 0.7


def test_cpu_precision_is_bf16_only_where_the_cpu_runs_it():
    """The CPU trainer's precision follows the CPU: emulated bfloat16 (AVX2 only) is ~10x slower."""
    import torch

    from tripose.run.config import cpu_precision

    native = torch.ops.mkldnn._is_mkldnn_bf16_supported()
    assert cpu_precision() == ("bf16-mixed" if native else "32-true")
    assert compose([]).trainer.precision == cpu_precision()


def test_render_workers_auto_is_one_per_core_up_to_four(monkeypatch):
    """The default renders the large sets in one process per core (the sets do not depend on it)."""
    import os

    from tripose.run.config import MAX_AUTO_RENDER_WORKERS, render_workers

    assert compose([]).render_workers == "auto"
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(range(2)))
    assert render_workers("auto") == 2
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0})
    assert render_workers("auto") == 1
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(range(64)))
    assert render_workers("auto") == MAX_AUTO_RENDER_WORKERS == 4
    assert render_workers(3) == 3
