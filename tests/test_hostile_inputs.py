"""Hostile and broken inputs not covered elsewhere: each fails with an error (or warns) naming the
file or config key, and leaves no half-written output behind. docs/hostile-inputs.md lists these
and the ones tested next to their code (test_bop, test_meshes, test_config, ...)."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
import trimesh
from hydra.utils import instantiate

from tripose.data.bop import BopObjects
from tripose.run.config import ConfigError, validate
from tripose.run.overrides import check_overrides, exit_on_bad_overrides

from .bop_fixture import write_bop
from .conftest import compose

CUBE, SIZE = 0.3, 32


@pytest.fixture(scope="module")
def bop(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("bop")
    write_bop(root, num_objects=2, frames=2)
    return root


def _copy(bop: Path, tmp_path: Path) -> Path:
    dst = tmp_path / "bop"
    shutil.copytree(bop, dst)
    return dst


def _edit_json(path: Path, edit) -> None:
    d = json.loads(path.read_text())
    edit(d)
    path.write_text(json.dumps(d))


# --- data roots and BOP datasets ---------------------------------------------------------------
@pytest.mark.parametrize("data", ["linemod", "meshes", "bigbird"])
def test_data_root_not_set(data):
    cfg = compose([f"data={data}"])
    with pytest.raises(Exception, match=r"data\.root is not set: give"):
        instantiate(cfg.data.objects)


def _scene_dir(root: Path) -> Path:
    return root / "test" / "000001"


def _break(root: Path, breakage: str) -> dict:
    """Breaks the copied dataset at ``root``; returns BopObjects keyword arguments."""
    scene, models = _scene_dir(root), root / "models"
    if breakage == "empty_models_info":
        (models / "models_info.json").write_text("{}")
    elif breakage == "models_info_without_box":
        _edit_json(models / "models_info.json", lambda d: d["1"].pop("min_x"))
    elif breakage == "model_file_missing":
        (models / "obj_000002.ply").unlink()
    elif breakage == "gt_lists_empty":
        (scene / "scene_gt.json").write_text(json.dumps({"0": [], "1": []}))
    elif breakage == "gt_without_rotation":
        _edit_json(scene / "scene_gt.json", lambda d: d["0"][0].pop("cam_R_m2c"))
    elif breakage == "gt_rotation_of_8_numbers":
        _edit_json(scene / "scene_gt.json", lambda d: d["1"][0].update(cam_R_m2c=d["1"][0]["cam_R_m2c"][:8]))
    elif breakage == "gt_info_shorter_than_gt":
        _edit_json(scene / "scene_gt_info.json", lambda d: d.update({"0": []}))
    elif breakage == "min_visib_without_gt_info":
        (scene / "scene_gt_info.json").unlink()
        return {"min_visib": 0.5}
    elif breakage == "min_visib_out_of_range":
        return {"min_visib": 1.5}
    elif breakage == "split_missing":
        return {"split": "train"}
    elif breakage == "scene_missing":
        return {"scenes": [7]}
    elif breakage == "camera_without_frame":
        _edit_json(scene / "scene_camera.json", lambda d: d.pop("0"))
    elif breakage == "K_of_another_resolution":
        def double(d):  # the intrinsics of a 1280x960 camera for a 640x480 image
            K = np.array(d["0"]["cam_K"]).reshape(3, 3)
            K[:2] *= 2
            d["0"]["cam_K"] = K.reshape(-1).tolist()
        _edit_json(scene / "scene_camera.json", double)
    elif breakage == "rgb_missing":
        (scene / "rgb" / "000000.png").unlink()
    elif breakage == "rgb_corrupt":
        (scene / "rgb" / "000001.png").write_bytes(b"\x89PNG\r\n\x1a\n not really")
    elif breakage == "depth_corrupt":
        (scene / "depth" / "000001.png").write_bytes(b"garbage")
    else:
        raise AssertionError(breakage)
    return {}


BOP_BREAKAGES = [
    ("empty_models_info", ValueError, r"models_info\.json lists no objects"),
    ("models_info_without_box", ValueError, r"models_info\.json: object 1 lacks 'min_x'"),
    ("model_file_missing", FileNotFoundError, r"mesh file not found: .*obj_000002\.ply"),
    ("gt_lists_empty", ValueError, r"no ground-truth instances in .*test \(every scene_gt\.json is empty\)"),
    ("gt_without_rotation", ValueError, r"scene_gt\.json: frame 0, instance 0 needs obj_id, cam_R_m2c .*KeyError"),
    ("gt_rotation_of_8_numbers", ValueError, r"scene_gt\.json: frame 1, instance 0 needs .*ValueError: .* is not 9 finite numbers"),
    ("gt_info_shorter_than_gt", ValueError, r"scene_gt_info\.json: frame 0 lists 0 instances, scene_gt\.json 1"),
    ("min_visib_without_gt_info", FileNotFoundError, r"data\.min_visib=0\.5 needs visibilities, but .*scene_gt_info\.json is missing"),
    ("min_visib_out_of_range", ValueError, r"data\.min_visib must be in \[0, 1\], got 1\.5"),
    ("split_missing", FileNotFoundError, r"data\.split: split folder not found: .*train"),
    ("scene_missing", FileNotFoundError, r"data\.scenes: scene 7 not found: .*000007"),
    ("camera_without_frame", ValueError, r"scene_camera\.json: no cam_K for frame 0"),
    ("K_of_another_resolution", ValueError, r"cam_K of frame 0 .*scene_camera\.json\) puts the principal point at .* outside the 640x480 image"),
    ("rgb_missing", FileNotFoundError, r"colour image of frame 0 not found in .*000001/rgb"),
    ("rgb_corrupt", ValueError, r"could not read colour image .*rgb/000001\.png"),
    ("depth_corrupt", ValueError, r"could not read depth image .*depth/000001\.png"),
]


@pytest.mark.parametrize("breakage, error, match", BOP_BREAKAGES, ids=[b[0] for b in BOP_BREAKAGES])
def test_broken_bop_datasets(bop, tmp_path, breakage, error, match):
    root = _copy(bop, tmp_path)
    kwargs = _break(root, breakage)
    with pytest.raises(error, match=match):
        src = BopObjects(root, **kwargs)
        src.meshes()
        src.real_samples(CUBE, SIZE)


@pytest.mark.parametrize("breakage", ["rgb_corrupt", "depth_corrupt", "K_of_another_resolution"])
def test_failed_real_crops_leave_no_cache_file(bop, tmp_path, breakage):
    from tripose.data.samples import PatchSpec
    from tripose.data.sets import build_real

    root = _copy(bop, tmp_path)
    _break(root, breakage)
    cache = tmp_path / "cache"
    with pytest.raises(ValueError, match=r"\d{6}\.png"):
        build_real(BopObjects(root), PatchSpec(size=SIZE, cube=CUBE), str(cache))
    assert not cache.exists() or list(cache.iterdir()) == []  # no real-*.npz, no *.tmp, no .json


def test_mesh_100x_too_large_warns_from_models_info(bop, tmp_path):
    root = _copy(bop, tmp_path)
    p = root / "models" / "obj_000001.ply"
    m = trimesh.load(p, process=False)
    m.apply_scale(100.0)  # e.g. exported in 10 um units
    m.export(p)
    with pytest.warns(UserWarning, match=r"obj_000001\.ply: size .* disagrees with models_info diameter .*\(x100\): wrong units\?"):
        BopObjects(root).meshes()


def test_nan_and_negative_depth_read_as_missing(bop, tmp_path):
    root = _copy(bop, tmp_path)
    ddir = _scene_dir(root) / "depth"
    raw = cv2.imread(str(ddir / "000000.png"), cv2.IMREAD_ANYDEPTH).astype(np.float32)
    ys, xs = np.nonzero(raw)
    raw[ys[::3], xs[::3]] = np.nan  # a float depth TIFF, as some converters write
    raw[ys[1::3], xs[1::3]] = -raw[ys[1::3], xs[1::3]]
    raw[0, :10] = -np.inf
    (ddir / "000000.png").unlink()
    assert cv2.imwrite(str(ddir / "000000.tif"), raw)
    src = BopObjects(root)
    _, depth, _, _ = src.read_frame(1, 0)
    assert np.isfinite(depth).all() and (depth >= 0).all()
    assert (depth[ys[::3], xs[::3]] == 0).all() and (depth[ys[1::3], xs[1::3]] == 0).all()
    assert (depth[ys[2::3], xs[2::3]] > 0).all()
    a = src.real_samples(CUBE, SIZE)
    assert np.isfinite(a["depth"].astype(np.float32)).all()


# --- meshes ------------------------------------------------------------------------------------
def _textured_box() -> trimesh.Trimesh:
    from PIL import Image

    box = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    uv = np.random.default_rng(0).random((len(box.vertices), 2))
    visual = trimesh.visual.TextureVisuals(uv=uv, image=Image.new("RGB", (8, 8), (200, 30, 30)))
    return trimesh.Trimesh(box.vertices, box.faces, visual=visual, process=False)


@pytest.mark.parametrize("fmt", ["obj", "ply"])
def test_missing_texture_warns_and_falls_back(tmp_path, fmt):
    from tripose.render.mesh import load_mesh

    d = tmp_path / "models"
    d.mkdir()
    path = d / f"boxy.{fmt}"
    _textured_box().export(path)
    if fmt == "ply":  # BOP / MeshLab name the texture in the header
        text = path.read_bytes().replace(b"end_header", b"comment TextureFile boxy.png\nend_header", 1)
        path.write_bytes(text)
    for png in d.glob("*.png"):
        png.unlink()
    with pytest.warns(UserWarning, match=rf"boxy\.{fmt}: texture missing, using a plain colour"):
        m = load_mesh(path)
    assert (m.visual.vertex_colors[:, :3] == 180).all()


def test_empty_mesh_file(tmp_path):
    from tripose.data.meshes import MeshObjects

    (tmp_path / "empty.ply").write_bytes(b"")
    with pytest.raises(ValueError, match=r"could not read mesh .*empty\.ply"):
        MeshObjects(tmp_path).meshes()


def test_mesh_with_nan_vertices(tmp_path):
    from tripose.data.meshes import MeshObjects

    box = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    v = box.vertices.copy()
    v[0, 0] = np.nan
    trimesh.Trimesh(v, box.faces, process=False).export(tmp_path / "nan.ply")
    with pytest.raises(ValueError, match=r"nan\.ply.*non-finite"):
        MeshObjects(tmp_path).meshes()


# --- config values -----------------------------------------------------------------------------
@pytest.mark.parametrize(
    "overrides, key",
    [
        (["retrieval.k=0"], r"retrieval\.k must be >= 1"),
        (["retrieval.kind=lsh"], r"retrieval\.kind must be one of"),
        (["retrieval.backend=gpu"], r"retrieval\.backend must be auto, faiss or torch"),
        (["retrieval.refine=true"], r"retrieval\.refine .* needs retrieval\.k >= 2"),
        (["trainer.max_epochs=0"], r"trainer\.max_epochs must be >= 1"),
        (["views.inplane_step=0"], r"views\.inplane_step must be > 0"),
        (["views.db_level=-1"], r"views\.db_level and views\.train_level must be >= 0"),
        (["data.p_same_object=1.5"], r"data\.p_same_object must be in \[0, 1\]"),
        (["patch.cube=0"], r"patch\.cube must be > 0"),
        (["patch.render_scale=0"], r"patch\.render_scale must be >= 1"),
        (["loss=static", "loss.margin=0"], r"loss\.margin must be > 0"),
        (["loss.kind=hinge"], r"loss\.kind must be 'static' or 'dynamic'"),
        (["data.batch_size=0"], r"data\.batch_size must be >= 1"),
        (["data.steps_per_epoch=0"], r"data\.steps_per_epoch must be >= 1"),
    ],
)
def test_bad_config_values_name_their_key(overrides, key):
    cfg = compose(overrides)
    with pytest.raises(ConfigError, match=key):
        validate(cfg)


@pytest.mark.parametrize("channels, match", [("[]", "must name at least one of rgb, depth, normals"),
                                             ("[rgb,rgb]", r"repeated channel in \['rgb', 'rgb'\]")])
def test_empty_or_repeated_channels(channels, match):
    with pytest.raises(Exception, match=rf"patch\.channels.*{match}"):
        compose([f"patch.channels={channels}"])


# --- small rendered sets: batch size larger than the data, the Predictor's depth ------------------
@pytest.fixture(scope="module")
def templates(renderer):
    """Two toy objects on a level-0 grid: 12 templates of 32 px (renderer: 64 px = 32 x 2)."""
    from tripose.data.samples import PatchSpec, SampleSet
    from tripose.data.sets import grid_rotations, render_patches
    from tripose.data.toy import ToyObjects

    meshes = ToyObjects(2, seed=0).meshes()
    Rs = grid_rotations(0, False, 45.0, 15.0)
    a = render_patches(renderer, meshes, [Rs] * 2, [np.full(len(Rs), 0.6)] * 2, PatchSpec(size=32, cube=0.4), "db")
    return SampleSet.from_arrays(a), meshes


def test_batch_larger_than_the_training_set_samples_with_replacement(templates):
    from tripose.data.triplets import TripletSampler

    db, _ = templates
    train = db.subset(torch.tensor([0, len(db) - 1]))  # two training samples, one per object
    real = torch.tensor([True, False])
    for p_real in (None, 0.5):
        s = TripletSampler(train.obj, train.q, db.obj, db.q, seed=0, real=real, p_real=p_real)
        t = s.sample(50)  # 25x S_train: each sample drawn many times, each with its own pusher
        assert len(t.anchor) == 50 and set(t.anchor.tolist()) == {0, 1}
        assert (db.obj[t.puller] == train.obj[t.anchor]).all() and len(set(t.pusher.tolist())) > 2
    validate(compose(["data.batch_size=100000"]))  # allowed by the config checks too


def test_predictor_reads_nan_and_negative_depth_as_missing(templates, renderer):
    from tripose.data.patches import InputFormat
    from tripose.models.descriptor import DescriptorNet
    from tripose.predictor import Predictor

    db, meshes = templates
    torch.manual_seed(0)
    net = DescriptorNet(in_channels=4, descriptor_dim=8, patch_size=32)
    p = Predictor(net, InputFormat(("rgb", "depth"), "patch", 0.4), db, ["a", "b"], 32, k=2)
    K = np.array([[80.0, 0, 32], [0, 80.0, 32], [0, 0, 1]])
    renderer.set_mesh(meshes[1])
    view = renderer.render(K, np.asarray(trimesh.transformations.rotation_matrix(0.4, [1, 0, 0]))[:3, :3], np.array([0, 0, 0.6]))
    ys, xs = np.nonzero(view.mask)
    bbox = [int(xs.min()), int(ys.min()), int(np.ptp(xs) + 1), int(np.ptp(ys) + 1)]
    bad = view.depth.astype(np.float32).copy()
    bad[ys[::4], xs[::4]] = np.nan
    bad[ys[1::4], xs[1::4]] = -0.5
    bad[0, :8] = np.inf
    clean = np.where(np.isfinite(bad) & (bad > 0), bad, 0).astype(np.float32)
    assert p.predict(view.rgb, K, bbox=bbox, depth=bad).to_dict() == p.predict(view.rgb, K, bbox=bbox, depth=clean).to_dict()


# --- real backgrounds --------------------------------------------------------------------------
def _pair(folder: Path, depth: np.ndarray, rgb_size=(40, 30)) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    w, h = rgb_size
    cv2.imwrite(str(folder / "a_color.png"), np.full((h, w, 3), 90, np.uint8))
    cv2.imwrite(str(folder / ("a_depth.tif" if depth.dtype == np.float32 else "a_depth.png")), depth)


@pytest.mark.parametrize(
    "case, match",
    [
        ("no_valid_depth", r"background depth .*a_depth\.png has no valid pixel"),
        ("nan_depth_only", r"background depth .*a_depth\.tif has no valid pixel"),
        ("depth_size", r"background .*a_color\.png is 40x30 but its depth .*a_depth\.png is 20x15"),
        ("colour_corrupt", r"cannot read background colour image .*a_color\.png"),
        ("depth_3_channels", r"depth image .*a_depth\.png has 3 channels; expected one"),
    ],
)
def test_broken_background_folders(tmp_path, case, match):
    from tripose.augment.real import RealBackgrounds

    d = tmp_path / "bg"
    if case == "no_valid_depth":
        _pair(d, np.zeros((30, 40), np.uint16))
    elif case == "nan_depth_only":
        _pair(d, np.full((30, 40), np.nan, np.float32))
    elif case == "depth_size":
        _pair(d, np.full((15, 20), 1500, np.uint16))
    elif case == "colour_corrupt":
        _pair(d, np.full((30, 40), 1500, np.uint16))
        (d / "a_color.png").write_bytes(b"not a png")
    elif case == "depth_3_channels":
        _pair(d, np.full((30, 40, 3), 150, np.uint8))
    with pytest.raises(ValueError, match=match):
        RealBackgrounds.from_folder(str(d))


def test_negative_and_nan_background_depth_are_missing(tmp_path):
    from tripose.augment.real import RealBackgrounds

    z = np.full((30, 40), 1500.0, np.float32)
    z[:10] = np.nan
    z[10:20] = -1500.0
    _pair(tmp_path, z)
    bg = RealBackgrounds.from_folder(str(tmp_path))
    assert np.isfinite(bg.depth[0]).all() and (bg.depth[0][:20] == 0).all() and (bg.depth[0][20:] == 1.5).all()


# --- checkpoints and run directories ------------------------------------------------------------
def _save_net(path: Path, overrides: list[str], extra: dict | None = None, prefix: str = "net.") -> Path:
    net = instantiate(compose(overrides).model)
    torch.save({"state_dict": {prefix + k: v for k, v in net.state_dict().items()}, **(extra or {})}, path)
    return path


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda p: _save_net(p, ["model=wide"]), (r"features\.0\.weight is \(32, 4, 5, 5\), the model needs \(16, 4, 8, 8\) "
                                                  r"\(another network or patch size: check model=\.\.\. \(the config's is DescriptorNet\)")),
        (lambda p: _save_net(p, ["patch.size=32"]), r"does not fit the config: .* the model needs .*and patch\.size=64\)"),
        (lambda p: _save_net(p, ["patch.channels=[rgb]"]), r"the checkpoint takes 3 input planes, patch\.channels=\['rgb', 'depth'\] make 4"),
        (lambda p: torch.save({"weights": torch.zeros(3)}, p) or p, r"has no state_dict: not a Lightning checkpoint of tripose"),
        (lambda p: _save_net(p, [], prefix="encoder."), r"holds no descriptor network weights \(no 'net\.' keys\)"),
        (lambda p: _save_net(p, [], {"hparams": __import__("argparse").Namespace(lr=1)}), r"cannot read checkpoint .*UnpicklingError"),
        (lambda p: p.write_bytes(b"") or p, r"cannot read checkpoint .*other\.ckpt"),
    ],
    ids=["other_model", "other_patch_size", "other_channels", "not_lightning", "no_net_keys", "pickled_code", "empty_file"],
)
def test_checkpoints_that_do_not_fit(tmp_path, make, match):
    from tripose.run.folders import RunDirError, load_network

    ckpt = make(tmp_path / "other.ckpt")
    with pytest.raises(RunDirError, match=match):
        load_network(compose([]), ckpt)


def test_bad_run_directory_files(tmp_path):
    from tripose.run.folders import RunDirError, find_checkpoint, read_overrides

    run = tmp_path / "run"
    (run / ".hydra").mkdir(parents=True)
    with pytest.raises(RunDirError, match=r"checkpoint .*nope\.ckpt does not exist"):
        find_checkpoint(run, str(tmp_path / "nope.ckpt"))
    (run / ".hydra" / "overrides.yaml").write_text("- data=linemod\n- [unclosed: {")
    with pytest.raises(RunDirError, match=r"overrides\.yaml is not valid YAML"):
        read_overrides(run)
    (run / ".hydra" / "overrides.yaml").write_text("data: linemod\n")
    with pytest.raises(RunDirError, match=r"overrides\.yaml should be a list of override strings"):
        read_overrides(run)


# --- the prediction CLI --------------------------------------------------------------------------
def test_predict_cli_arguments(tmp_path):
    from tripose.predict import main

    base = [f"run_dir={tmp_path}", "K=[572.4,573.6,325.3,242.0]", "bbox=[1,2,3,4]"]
    with pytest.raises(SystemExit, match=r"unknown key 'imgae' \(did you mean 'image'\?\)"):
        main([*base, "imgae=x.png"])
    with pytest.raises(SystemExit, match=r"K must be \[fx, fy, cx, cy\], got \[572\.4, 573\.6, 325\.3\]"):
        main([f"run_dir={tmp_path}", f"image={tmp_path / 'x.png'}", "K=[572.4,573.6,325.3]", "bbox=[1,2,3,4]"])
    with pytest.raises(SystemExit, match=r"tripose.predict: image .*missing\.png not found"):
        main([*base, f"image={tmp_path / 'missing.png'}"])
    (tmp_path / "junk.png").write_bytes(b"not a png")
    with pytest.raises(SystemExit, match=r"cannot read image .*junk\.png \(missing or not an image\)"):
        main([*base, f"image={tmp_path / 'junk.png'}"])
    (tmp_path / "camera.json").write_text('{"fx": 572.4}')
    with pytest.raises(SystemExit, match=r"camera .*camera\.json lacks 'cx' \(a BOP camera\.json holds fx, fy, cx, cy\)"):
        main([f"run_dir={tmp_path}", "image=x.png", f"camera={tmp_path / 'camera.json'}", "bbox=[1,2,3,4]"])


# --- Hydra overrides with a typo ---------------------------------------------------------------
@pytest.mark.parametrize(
    "args",
    [
        [],
        ["data.batch_size=3", "trainer.max_epochs=2", "patch.channels=[rgb,depth]"],
        ["-m", "loss=static,dynamic", "data.batch_size=16,32", "seed=range(0,2)"],
        ["+experiment=demo", "hydra.job.chdir=true", "hydra.run.dir=/tmp/x", "hydra/launcher=basic"],
        ["data=linemod", "data.root=/x", "data.min_visib=0.5", "data.names.8=drill"],
        ["+new.key=1", "new.key=2", "++seed=3", "~ckpt_path"],
        ["--multirun", "data=glob(*)", "data.batch_size=2"],
        ["data=toy,linemod", "data.min_visib=0.2"],  # a key of one option of a sweep
        ["--cfg", "job", "-cn", "train", "seed=1"],
        ["--help", "data.batchsize=3"],  # no job runs
    ],
)
def test_valid_overrides_pass(args):
    check_overrides(args)


@pytest.mark.parametrize(
    "args, message",
    [
        (["data.batchsize=3"], "unknown config key 'data.batchsize' (did you mean 'data.batch_size'?)"),
        (["-m", "trainer.max_epoch=1,2"], "unknown config key 'trainer.max_epoch' (did you mean 'trainer.max_epochs'?)"),
        (["data=linemod", "data.min_visibility=0.5"], "unknown config key 'data.min_visibility' (did you mean 'data.min_visib'?)"),
        (["sed=1"], "unknown config key 'sed' (did you mean 'seed'?)"),
        (["dat=linemod"], "unknown config key 'dat' (did you mean 'data'?)"),
        (["frobnicate.x=1"], "unknown config key 'frobnicate.x' (to add a new key, write +frobnicate.x=...)"),
        (["data=linemd"], "unknown option 'linemd' for config group 'data' (did you mean 'linemod'? options: bigbird, bop, linemod, meshes, toy)"),
        (["noise=fractl"], "unknown option 'fractl' for config group 'noise' (did you mean 'fractal'? options: fractal, none, real, shapes, white)"),
        (["-m", "loss=static,dynamc"], "unknown option 'dynamc' for config group 'loss' (did you mean 'dynamic'? options: dynamic, static)"),
        (["+experiment=dem"], "unknown option 'dem' for config group 'experiment' (did you mean 'demo'?"),
    ],
)
def test_override_typos_suggest_the_nearest_key(args, message):
    with pytest.raises(ConfigError) as e:
        check_overrides(args)
    assert str(e.value).startswith(message)


def test_override_check_for_evaluate_composes_the_runs_own_overrides():
    base = ["data=linemod", "data.root=/x"]  # a run's .hydra/overrides.yaml
    check_overrides(["data.min_visib=0.5"], base=base)  # a key of the run's data group
    with pytest.raises(ConfigError, match=r"'data\.min_visib'"):
        check_overrides(["data.min_visib=0.5"])  # toy data has no visibility filter
    check_overrides(["data=toy", "data.num_objects=2"], base=base)  # a new group choice replaces the run's
    with pytest.raises(ConfigError, match=r"unknown config key 'chkpt' \(did you mean 'ckpt'\?\)"):
        check_overrides(["chkpt=last"], base=base, also=("run_dir", "ckpt", "out", "export"))


def test_exit_on_bad_overrides_is_one_line():
    with pytest.raises(SystemExit, match=r"^tripose\.train: unknown config key 'data\.batchsize' \(did you mean 'data\.batch_size'\?\)$"):
        exit_on_bad_overrides(["data.batchsize=3"], "tripose.train")
    exit_on_bad_overrides(["data.batch_size=3"], "tripose.train")
