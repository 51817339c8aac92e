"""The gradient verification's settings, chosen where no reported figure is (``retrieval.verify=edges``).

The verification's constants (:mod:`tripose.retrieval.verify`: the response's sharpness, the
query's gradient threshold) and ``retrieval.verify_shift`` are chosen by their mean acc_20_all on
two sets, neither of them reported:

- ``held-out scene crops``: cluttered scene crops rendered as ``scenes=cluttered`` renders the
  training ones (the object among others on a textured ground under a sampled light, cut from
  its visible box), from another seed, so no network trained on them;
- ``real tune crops``: the real test crops of the ``tune`` frames (:mod:`tripose.data.tune_split`).

The ``report`` crops' figures are printed beside them for the record, never to choose by. (The
ladder's rendered rungs are built from the test crops' own GT poses, distances and surroundings,
so they choose nothing here; ``tripose.diagnose`` shows them to explain a run.) Every set's
candidates are the run's own (its ``retrieval`` group: ``verify_k``, the box-shape gate); only the
scoring changes. Writes ``verify_settings.md`` and ``.json`` under ``out`` (default
``<run>/verify_settings``).

``python -m bench.verify_settings run_dir=<run> [out=DIR] [scenes_per_object=100] [overrides...]``
"""
from __future__ import annotations

import itertools
import logging
import sys
from dataclasses import replace

from tripose.analysis.ladder import network_inputs
from tripose.data.atomic import write_json_atomic, write_text_atomic
from tripose.data.samples import SampleSet
from tripose.data.scene_set import build_scenes
from tripose.metrics.pose import retrieval_metrics
from tripose.retrieval.embed import embed
from tripose.retrieval.match import match
from tripose.retrieval.verify import MIN_GRADIENT, QUERY_MIN_GRADIENT, SHARPNESS, EdgeTemplates, response_maps, verify
from tripose.run.builders import build_datamodule, retrieval_settings
from tripose.run.config import validate
from tripose.run.folders import cpu_bf16, load_ensemble, open_run, parse_run_args

log = logging.getLogger("bench.verify_settings")
OWN_KEYS = ("run_dir", "out", "ckpt", "scenes_per_object")
#: The grid: the response's exponent, the query's gradient threshold, the template's offsets.
SHARPNESS_GRID = (1.0, 4.0, 16.0, 32.0)
MIN_GRADIENT_GRID = (0.01, QUERY_MIN_GRADIENT, MIN_GRADIENT)
SHIFT_GRID = (0, 1, 2)
#: Seed offset of the held-out scene crops from the run's own.
HELD_OUT_SEED = 1000
CHOOSING = ("held-out scene crops", "real tune crops")
REPORTED = "real report crops (not chosen by)"


def measure(run_dir: str, overrides: list[str], out: str | None = None, per_object: int = 100) -> dict:
    """Scores every setting of the grid on each set; returns and writes the table."""
    ckpt, cfg, out_dir = open_run({"run_dir": run_dir, **({"out": out} if out else {})}, overrides, "verify_settings")
    validate(cfg)
    settings = retrieval_settings(cfg)
    if settings.verify is None:
        raise ValueError("bench.verify_settings measures retrieval.verify: the run (or an override) must set retrieval.verify=edges")
    dm = build_datamodule(cfg)
    dm.setup("test")
    if dm.scenes is None:
        raise ValueError("bench.verify_settings renders held-out scene crops: the run needs a scenes group (scenes=cluttered)")
    net, bf16 = load_ensemble(cfg, ckpt, []), cpu_bf16(cfg)
    db, test, meshes = dm.sets["db"], dm.sets["test"], dm.objects.meshes()
    index = settings.index(embed(net, network_inputs(dm.fmt, db.rgb.float() / 255, db.depth.float()), bf16))

    spec = replace(dm.scenes, seed=dm.scenes.seed + HELD_OUT_SEED, per_object=per_object)
    arrays, _ = build_scenes(meshes, dm.objects.key(), dm.views, dm.patch, spec, dm.cache_dir)
    scenes = SampleSet.from_arrays(arrays, scene=True)
    if not dm.test_subsets:
        raise ValueError("bench.verify_settings chooses on the real tune crops: the run's test set must be real "
                         "(data=linemod or data=bop)")
    sets = {  # name: (rgb in [0, 1], depth, true objects, true rotations, box shapes)
        CHOOSING[0]: (scenes.rgb.float() / 255, scenes.depth.float(), scenes.obj, scenes.q, scenes.box_aspect()),
    }
    for name, role in ((CHOOSING[1], "tune"), (REPORTED, "report")):
        part = test.subset(dm.test_subsets[role].nonzero().squeeze(1))
        sets[name] = (part.rgb.float() / 255, part.depth.float(), part.obj, part.q, part.box_aspect())
    plain = EdgeTemplates.from_patches(db.rgb, db.object_mask(), settings.verify_rolls, shift=0)
    grid = list(itertools.product(SHARPNESS_GRID, MIN_GRADIENT_GRID, SHIFT_GRID))
    rows: dict[tuple, dict[str, dict[str, float]]] = {g: {} for g in grid}
    for name, (rgb, depth, obj, q, shape) in sets.items():
        f = embed(net, network_inputs(dm.fmt, rgb, depth), bf16)
        gate = (shape, db.box_aspect()) if settings.aspect_tol is not None else None
        cand = match(index, db.obj, db.q, f, settings.verify_k, aspect=gate, aspect_tol=settings.aspect_tol)
        for sharp, thr, shift in grid:
            v = verify(cand, db.obj, db.q, replace(plain, shift=shift), response_maps(rgb, sharpness=sharp, min_gradient=thr))
            m = retrieval_metrics(v.obj, v.q, obj, q, dm.names, "x")
            rows[(sharp, thr, shift)][name] = {k: m[f"x/{k}"] for k in ("classification", "acc_20", "acc_20_all")}
        log.info(f"{name}: {len(obj)} crops scored at {len(grid)} settings")

    chosen = (SHARPNESS, QUERY_MIN_GRADIENT, settings.verify_shift)
    mean = {g: sum(r[n]["acc_20_all"] for n in CHOOSING) / len(CHOOSING) for g, r in rows.items()}
    names = list(sets)
    lines = [f"# Verification settings of {ckpt.parent.parent}\n",
             f"Checkpoint {ckpt}; candidates: the nearest {settings.verify_k} templates under the box-shape gate "
             f"{settings.aspect_tol}, rolls {list(settings.verify_rolls)}; {len(scenes)} held-out scene crops "
             f"(seed {spec.seed}), {len(test)} real test crops of {cfg.data.root} in their tune and report frames. "
             f"acc_20_all per set (classification in brackets); `mean` is over the sets that choose: "
             f"{', '.join(CHOOSING)}.\n",
             "| sharpness | query min gradient | shift | " + " | ".join(names) + " | mean |",
             "|---" * (len(names) + 4) + "|"]
    for g in sorted(grid, key=lambda g: -mean[g]):
        mark = " (now)" if g == chosen else ""
        cells = [f"{rows[g][n]['acc_20_all']:.3f} ({rows[g][n]['classification']:.3f})" for n in names]
        lines.append(f"| {g[0]:g}{mark} | {g[1]:g} | {g[2]} | " + " | ".join(cells) + f" | {mean[g]:.3f} |")
    md = "\n".join(lines) + "\n"
    result = {"checkpoint": str(ckpt), "sets": {n: len(s[2]) for n, s in sets.items()}, "chosen": list(chosen),
              "rows": [{"sharpness": g[0], "min_gradient": g[1], "shift": g[2], "mean": mean[g], **rows[g]} for g in grid]}
    out_dir.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out_dir / "verify_settings.md", md)
    write_json_atomic(out_dir / "verify_settings.json", result)
    log.info(md)
    return result


def main(argv: list[str] | None = None) -> dict:
    own, overrides = parse_run_args(sys.argv[1:] if argv is None else argv, OWN_KEYS, "bench.verify_settings", __doc__)
    return measure(own["run_dir"], overrides, own.get("out"), int(own.get("scenes_per_object", 100)))


if __name__ == "__main__":
    logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stdout)
    main()
