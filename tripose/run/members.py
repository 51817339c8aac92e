"""Ensembles trained by one command: ``members=K`` trains K networks on the same sets.

Member 0 is the run itself (seed ``seed``); members 1..K-1 are trained after it, one after
another in this process, with seeds ``seed+1`` .. ``seed+K-1`` (their triplets and initial weights
differ; the prepared sets, the real split and the test set are the run's), each into
``<run>/members/seed_<s>/``, a run folder of its own (``tripose.evaluate run_dir=<member>`` works
on it alone). The run's test figures are then the ensemble's: every network's descriptors of the
templates and queries side by side (:class:`tripose.models.ensemble.DescriptorEnsemble`);
member 0's own figures stay in ``metrics.json`` under ``single/``. ``tripose.evaluate``,
``tripose.diagnose`` and the Predictor load a run's finished members with it
(:func:`run_members`).

Why several seeds rather than several checkpoints of one run: on the real LM-O frames two seeds
of the colour preset gained 0.04-0.06 of acc_20 over either alone, two checkpoints of one run
(its best and its last) nothing (docs/real-photos.md).

A member whose ``metrics.json`` exists is finished and kept (so ``resume=`` of a run killed among
its members trains only the rest); an unfinished one is trained again from its start.
"""
from __future__ import annotations

import copy
import logging
import shutil
from collections.abc import Callable
from pathlib import Path

import yaml
from omegaconf import DictConfig, OmegaConf, open_dict

from tripose.data.atomic import write_text_atomic

log = logging.getLogger(__name__)

MEMBERS_DIR = "members"


def member_dirs(run_dir: str | Path, cfg: DictConfig) -> list[Path]:
    """The folders of members 1..K-1 of a run with ``members=K`` (finished or not)."""
    k = int(cfg.get("members", 1))
    return [Path(run_dir) / MEMBERS_DIR / f"seed_{int(cfg.seed) + i}" for i in range(1, k)]


def run_members(run_dir: str | Path) -> list[Path]:
    """A trained run's finished members (those with a ``metrics.json``), in seed order; none for a
    run trained without ``members``."""
    root = Path(run_dir) / MEMBERS_DIR
    if not root.is_dir():
        return []
    found = [p for p in root.glob("seed_*") if (p / "metrics.json").is_file()]
    return sorted(found, key=lambda p: int(p.name.split("_", 1)[1]))


def member_config(cfg: DictConfig, out: Path, seed: int) -> DictConfig:
    """The run's config for one member: its seed, one network, its own folder, no resume."""
    m = copy.deepcopy(cfg)
    _as_member(m, seed)
    with open_dict(m):
        m.paths.output_dir = str(out)
    return m


def _as_member(node: DictConfig, seed: int) -> None:
    """Sets, in place, what makes a config one member's: its seed, one network, no resume."""
    with open_dict(node):
        node.seed, node.members, node.resume, node.ckpt_path = seed, 1, None, None


def write_member_record(run_dir: Path, out: Path, seed: int, cfg: DictConfig) -> None:
    """``<member>/.hydra/{overrides,config}.yaml`` as Hydra writes them for a run, from the run's own
    (its command line plus ``seed=<s> members=1``), so that the member folder is a run folder."""
    hydra_dir = run_dir / ".hydra"
    extra = [f"seed={seed}", "members=1"]
    if (hydra_dir / "overrides.yaml").is_file():
        overrides = [o for o in yaml.safe_load((hydra_dir / "overrides.yaml").read_text()) or []
                     if o.split("=", 1)[0].lstrip("+~") not in ("seed", "members", "resume")]
        saved = OmegaConf.load(hydra_dir / "config.yaml")
    else:  # a run composed outside Hydra (tests, notebooks): its config as it stands, resolved
        overrides, saved = [], OmegaConf.create(OmegaConf.to_container(cfg, resolve=True))
    _as_member(saved, seed)
    write_text_atomic(out / ".hydra" / "overrides.yaml", yaml.safe_dump(overrides + extra))
    write_text_atomic(out / ".hydra" / "config.yaml", OmegaConf.to_yaml(saved))


def train_members(cfg: DictConfig, run: Callable[[DictConfig], dict]) -> list[Path]:
    """Trains members 1..K-1 of ``cfg`` (``members=K``) with ``run`` (:func:`tripose.train.run`)
    into their folders, skipping finished ones; returns their folders."""
    run_dir = Path(cfg.paths.output_dir)
    dirs = member_dirs(run_dir, cfg)
    for i, out in enumerate(dirs, start=1):
        seed = int(cfg.seed) + i
        if (out / "metrics.json").is_file():
            log.info(f"member {i} of {len(dirs) + 1} (seed {seed}) is trained: {out}")
            continue
        shutil.rmtree(out / "checkpoints", ignore_errors=True)  # an unfinished try: from its start
        log.info(f"training member {i} of {len(dirs) + 1} (seed {seed}) into {out}")
        write_member_record(run_dir, out, seed, cfg)
        run(member_config(cfg, out, seed))
    return dirs


def ensemble_figures(cfg: DictConfig, dm, ckpt: str | Path, members: list[Path]) -> dict[str, float]:
    """The test figures of the run's network (``ckpt``) and its members' best checkpoints as one
    ensemble (``members`` empty: the network alone), on ``dm``'s templates and test set (prepared),
    matched as ``tripose.evaluate`` matches: the ``retrieval`` group, its in-plane variants and
    box-shape gate included."""
    from tripose.metrics.evaluation import edge_inputs, edge_templates, evaluate_descriptors, gate_inputs, template_shapes
    from tripose.retrieval.embed import embed_rolled
    from tripose.run.builders import retrieval_settings
    from tripose.run.folders import cpu_bf16, load_ensemble

    net, bf16, settings = load_ensemble(cfg, ckpt, members), cpu_bf16(cfg), retrieval_settings(cfg)
    db, test = dm.sets["db"], dm.sets["test"]
    f_db, f_q = dm.embed(net, "db", bf16), dm.embed(net, "test", bf16)
    rolled = embed_rolled(net, dm.fmt, test.rgb, test.depth, test.mask, settings.inplane_tta, bf16, dm.eval_batch_size)
    ev = evaluate_descriptors(f_db, db.obj, db.q, f_q, test.obj, test.q, settings, dm.names, "test", dm.symmetries,
                              f_rolled=rolled, subsets=dm.test_subsets,
                              **gate_inputs(template_shapes(db, settings), test.box_aspect()),
                              **edge_inputs(edge_templates(db.rgb, db.object_mask(), settings, dm.cache_dir), test.rgb))
    return {**{k: float(v) for k, v in ev.metrics.items()}, "eval/networks": float(1 + len(members))}
