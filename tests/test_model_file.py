"""The model file: the container's checks, and a trained run exported, then loaded in a fresh
process without the run folder, the training data or pyrender, answering as the run does."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import torch

from tests.conftest import ROOT
from tests.test_evaluate import train_cli
from tripose.data.model_file import FORMAT, MAGIC, ModelFileError, read_header, read_model, write_model

from .bop_fixture import write_bop

TINY_BOP = ["data=linemod", "data.min_visib=0.5", "data.real_train_fraction=0", "views.db_level=0", "views.train_level=1",
            "views.inplane=false", "patch.size=32", "data.val_per_object=3", "data.batch_size=16",
            "data.steps_per_epoch=3", "trainer.max_epochs=1", "trainer.enable_progress_bar=false", "patch.channels=[rgb]",
            # The stored parts of matching in use: the verification (its rolled templates) and the gate.
            "retrieval.verify=edges", "retrieval.verify_k=8", "retrieval.aspect_tol=0.5"]


# --- the container ------------------------------------------------------------------------------
def test_a_payload_comes_back_as_written(tmp_path):
    payload = {"a": torch.arange(5), "b": [1, 2.5, "x", None], "c": {"d": torch.ones(2, 3)}}
    size = write_model(tmp_path / "m.tripose", payload, note="hi")
    assert size == (tmp_path / "m.tripose").stat().st_size
    head, back = read_model(tmp_path / "m.tripose")
    assert head["format"] == FORMAT and head["note"] == "hi" and read_header(tmp_path / "m.tripose") == head
    assert torch.equal(back["a"], payload["a"]) and back["b"] == payload["b"] and torch.equal(back["c"]["d"], torch.ones(2, 3))
    assert [p.name for p in tmp_path.iterdir()] == ["m.tripose"]  # no temporary left


def test_bad_files_get_a_clear_error(tmp_path):
    good = tmp_path / "m.tripose"
    write_model(good, {"w": torch.randn(1000)})
    data = good.read_bytes()
    (tmp_path / "cut.tripose").write_bytes(data[:-100])
    with pytest.raises(ModelFileError, match=r"cut.tripose is truncated"):
        read_model(tmp_path / "cut.tripose")
    flipped = bytearray(data)
    flipped[-50] ^= 0xFF
    (tmp_path / "bad.tripose").write_bytes(bytes(flipped))
    with pytest.raises(ModelFileError, match=r"bad.tripose is corrupt"):
        read_model(tmp_path / "bad.tripose")
    (tmp_path / "photo.png").write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(100))
    with pytest.raises(ModelFileError, match=r"photo.png is not a tripose model file"):
        read_model(tmp_path / "photo.png")
    head, rest = data[len(MAGIC):].split(b"\n", 1)
    newer = json.loads(head)
    newer["format"] = FORMAT + 1
    (tmp_path / "new.tripose").write_bytes(MAGIC + json.dumps(newer).encode() + b"\n" + rest)
    with pytest.raises(ModelFileError, match=rf"format {FORMAT + 1}; this tripose reads format {FORMAT}: update tripose"):
        read_model(tmp_path / "new.tripose")
    (tmp_path / "head.tripose").write_bytes(MAGIC + b"{not json\n" + rest)
    with pytest.raises(ModelFileError, match="header is damaged"):
        read_model(tmp_path / "head.tripose")
    with pytest.raises(FileNotFoundError, match="model file not found"):
        read_model(tmp_path / "none.tripose")


class _Code:
    """An object whose unpickling would run code: a model file must not be able to hold one."""

    def __reduce__(self):
        return (print, ("ran",))


def test_a_model_file_cannot_run_code_and_a_failed_write_leaves_nothing(tmp_path):
    write_model(tmp_path / "code.tripose", {"x": _Code()})
    with pytest.raises(ModelFileError, match="cannot be read"):
        read_model(tmp_path / "code.tripose")
    with pytest.raises(Exception):
        write_model(tmp_path / "lambda.tripose", {"f": lambda: 0})  # not picklable: torch.save fails
    assert sorted(p.name for p in tmp_path.iterdir()) == ["code.tripose"]


# --- a trained run, exported ------------------------------------------------------------------------
@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    base = tmp_path_factory.mktemp("model_file")
    root = base / "bop"
    write_bop(root, num_objects=2, frames=6, depth_frames=0)
    run = train_cli(base / "run", base / "cache", [*TINY_BOP, f"data.root={root}"])
    out = subprocess.run([sys.executable, "-m", "tripose.export", f"run_dir={run}", f"out={base / 'm.tripose'}",
                          f"paths.cache_dir={base / 'cache'}"], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "model file" in out.stdout and "2 objects" in out.stdout
    return run, root, base


def _frames(root):
    from tripose.data.bop import BopObjects

    objs = BopObjects(root, min_visib=0.5)
    frames = []
    for s, f in sorted(objs.frames()):
        rgb, _, K, _ = objs.read_frame(s, f)
        boxes = [objs.instance_box(s, f, k) for k in range(len(objs.frame_instances(s, f)))]
        frames.append((rgb, K, boxes))
    return frames


def _answers(p, frames):
    return [[o.to_dict() for o in p.predict(rgb, K, bbox=boxes)] for rgb, K, boxes in frames]


LOAD_ELSEWHERE = textwrap.dedent("""
    import json, sys, time
    sys.modules["pyrender"] = None  # any import of the renderer fails
    import numpy as np
    t0 = time.perf_counter()
    from tripose import Predictor
    p = Predictor.load(sys.argv[1], device="cpu")
    load = time.perf_counter() - t0
    f = np.load(sys.argv[2])
    out = [[o.to_dict() for o in p.predict(f[f"rgb{i}"], f[f"K{i}"], bbox=f[f"box{i}"].tolist())] for i in range(int(f["n"]))]
    print(json.dumps({"answers": out, "load_s": load}))
""")


def test_the_loaded_model_answers_as_the_run_without_the_run_data_or_renderer(exported, tmp_path):
    from tripose.predictor import Predictor

    run, root, base = exported
    frames = _frames(root)
    p = Predictor.from_run(run, overrides=[f"paths.cache_dir={base / 'cache'}"], device="cpu")
    want = _answers(p, frames)
    assert all(a["refined"] for f in want for a in f)  # the run's pose_refine=auto: colour
    np.savez(tmp_path / "frames.npz", n=len(frames), **{f"rgb{i}": f[0] for i, f in enumerate(frames)},
             **{f"K{i}": f[1] for i, f in enumerate(frames)}, **{f"box{i}": np.array(f[2]) for i, f in enumerate(frames)})
    # The run and its data moved away: the model file stands alone.
    shutil.move(str(root), str(tmp_path / "gone_bop"))
    shutil.move(str(run), str(tmp_path / "gone_run"))
    try:
        out = subprocess.run([sys.executable, "-c", LOAD_ELSEWHERE, str(base / "m.tripose"), str(tmp_path / "frames.npz")],
                             cwd=tmp_path, capture_output=True, text=True, timeout=600)
    finally:
        shutil.move(str(tmp_path / "gone_bop"), str(root))
        shutil.move(str(tmp_path / "gone_run"), str(run))
    assert out.returncode == 0, out.stderr[-3000:]
    got = json.loads(out.stdout)["answers"]
    assert len(got) == len(want) == 6
    for g_frame, w_frame in zip(got, want):
        for g, w in zip(g_frame, w_frame):
            assert g["obj"] == w["obj"] and g["name"] == w["name"] and [a["obj"] for a in g["alternatives"]] == [
                a["obj"] for a in w["alternatives"]]
            np.testing.assert_allclose(g["R"], w["R"], atol=1e-9)
            np.testing.assert_allclose(g["t"], w["t"], atol=1e-9)
            assert g["score"] == pytest.approx(w["score"], abs=1e-9) and g["distance"] == pytest.approx(w["distance"], abs=1e-9)


def test_the_loaded_predictor_holds_what_the_run_one_does(exported):
    from tripose.predictor import Predictor

    run, _, base = exported
    p = Predictor.from_run(run, overrides=[f"paths.cache_dir={base / 'cache'}"], device="cpu")
    q = Predictor.load(base / "m.tripose", device="cpu")
    p.refiner  # noqa: B018  (made at the first refinement; the loaded one has it from the file)
    assert sorted(vars(q)) == sorted(vars(p))
    assert q.verify == "edges" and q.verify_grow.keys() == p.verify_grow.keys() and q.aspect_tol == 0.5 and q.names == p.names
    assert torch.equal(q.index.db, p.index.db) and torch.equal(q.edges.positions, p.edges.positions)
    assert q.source["checkpoint"].endswith(".ckpt") and q.network_configs == p.network_configs
    # Settings given at load replace the saved ones.
    r = Predictor.load(base / "m.tripose", device="cpu", pose_refine="none", k=2)
    assert r.pose_refine == "none" and r.k == 2
    with pytest.raises(ValueError, match="refine must be one of"):
        Predictor.load(base / "m.tripose", pose_refine="icp")


def test_predict_takes_the_model_file(exported, tmp_path):
    run, root, base = exported
    rgb, K, boxes = _frames(root)[0]
    img = tmp_path / "f.png"
    import cv2

    cv2.imwrite(str(img), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    k = f"K=[{K[0, 0]},{K[1, 1]},{K[0, 2]},{K[1, 2]}]"
    box = "bbox=" + json.dumps(boxes[0])

    def predict(*args):
        return subprocess.run([sys.executable, "-m", "tripose.predict", *args], cwd=ROOT, capture_output=True, text=True,
                              timeout=600)

    a = predict(f"model={base / 'm.tripose'}", f"image={img}", k, box, f"draw={tmp_path / 'd.png'}")
    assert a.returncode == 0, a.stderr[-3000:]
    ans = json.loads(a.stdout)
    assert ans["refined"] is True and ans["obj"] in (0, 1) and (tmp_path / "d.png").stat().st_size > 1000
    # Bad input: both sources, a run's key with a model file, a file that is no model.
    from tripose.predict import main

    for args, said in (([f"model={base / 'm.tripose'}", f"run_dir={run}"], "not both"),
                       ([f"model={base / 'm.tripose'}", "ckpt=last"], "ckpt= goes with run_dir="),
                       ([f"model={img}"], "is not a tripose model file")):
        with pytest.raises(SystemExit, match=said):
            main([*args, f"image={img}", k, box])
    nomodel = predict(f"model={img}", f"image={img}", k, box)  # as a command: one line, no traceback
    assert nomodel.returncode != 0 and "is not a tripose model file" in nomodel.stderr
    assert "Traceback" not in nomodel.stderr


# --- folders of images and detection files --------------------------------------------------------
def _gt_detections(root, path, **changes):
    """A BOP detections file of the fixture's GT boxes (its entries' keys changed by ``changes``:
    entry index -> dict update)."""
    from tripose.data.bop import BopObjects

    objs = BopObjects(root, min_visib=0.5)
    dets = [{"scene_id": s, "image_id": f, "category_id": objs.obj_ids[o], "bbox": [float(v) for v in objs.instance_box(s, f, k)],
             "score": 0.9 - 0.1 * i} for i, (s, f, k, o, _, _, _) in enumerate(objs._kept())]
    for i, update in changes.items():
        dets[int(i)].update(update)
    path.write_text(json.dumps(dets))
    return path


def _predict(*args):
    return subprocess.run([sys.executable, "-m", "tripose.predict", *map(str, args)], cwd=ROOT, capture_output=True,
                          text=True, timeout=600)


def test_a_folder_and_its_detections_give_the_bop_results_of_tripose_evaluate(exported, tmp_path):
    run, root, base = exported
    dets = _gt_detections(root, tmp_path / "dets.json")
    out = _predict(f"model={base / 'm.tripose'}", f"images={root / 'test'}", f"detections={dets}", f"out={tmp_path / 'res'}",
                   f"draw={tmp_path / 'draw'}")
    assert out.returncode == 0, out.stderr[-3000:]
    summary = json.loads(out.stdout)
    assert summary["images"] == 6 and summary["detections"] == 6 and summary["detections_per_s"] > 0
    assert "detections/s" in out.stderr  # the progress bar
    csv = (tmp_path / "res" / "tripose_bop-test.csv").read_text().splitlines()
    lines = [json.loads(x) for x in (tmp_path / "res" / "predictions.jsonl").read_text().splitlines()]
    assert csv[0] == "scene_id,im_id,obj_id,score,R,t,time" and len(csv) == 7 and len(lines) == 6
    assert [x["entry"] for x in lines] == list(range(6)) and all(x["refined"] for x in lines)
    assert [x["detector"]["score"] for x in lines] == pytest.approx([0.9 - 0.1 * i for i in range(6)])
    assert sorted(p.name for p in (tmp_path / "draw").iterdir()) == [f"000001_{f:06d}.png" for f in range(6)]
    # tripose-evaluate on the same detections writes the same estimates (its time column aside).
    ev = subprocess.run([sys.executable, "-m", "tripose.evaluate", f"run_dir={run}", f"out={tmp_path / 'ev'}", "export=bop",
                         f"detections={dets}", f"paths.cache_dir={base / 'cache'}"], cwd=ROOT, capture_output=True, text=True,
                        timeout=600)
    assert ev.returncode == 0, ev.stderr[-3000:]
    want = (tmp_path / "ev" / "tripose_bop-test.csv").read_text().splitlines()
    strip = lambda rows: [r.rsplit(",", 1)[0] for r in rows]  # noqa: E731
    assert strip(csv) == strip(want)


def test_a_plain_folder_takes_one_K_and_ids_from_the_file_names(exported, tmp_path):
    import cv2

    _, root, base = exported
    frames = _frames(root)
    (tmp_path / "imgs").mkdir()
    for i, (rgb, _, _) in enumerate(frames[:2]):
        cv2.imwrite(str(tmp_path / "imgs" / f"frame_{i + 10}.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    K = frames[0][1]
    dets = [{"scene_id": 7, "image_id": 10 + i, "category_id": 1, "bbox": f[2][0], "score": 1.0} for i, f in enumerate(frames[:2])]
    (tmp_path / "d.json").write_text(json.dumps(dets))
    args = [f"model={base / 'm.tripose'}", f"images={tmp_path / 'imgs'}", f"detections={tmp_path / 'd.json'}",
            f"out={tmp_path / 'res'}"]
    no_k = _predict(*args)
    assert no_k.returncode != 0 and "holds plain image files: give their intrinsics, K=[fx,fy,cx,cy]" in no_k.stderr
    out = _predict(*args, f"K=[{K[0, 0]},{K[1, 1]},{K[0, 2]},{K[1, 2]}]")
    assert out.returncode == 0, out.stderr[-3000:]
    rows = (tmp_path / "res" / "tripose_imgs-test.csv").read_text().splitlines()[1:]
    assert [r.split(",")[:2] for r in rows] == [["7", "10"], ["7", "11"]]


def test_bad_folder_input_names_the_file_and_entry_and_writes_nothing(exported, tmp_path):
    from tripose.predict import main

    _, root, base = exported
    model = f"model={base / 'm.tripose'}"

    def fails(*args) -> str:
        with pytest.raises(SystemExit) as e:
            main([model, *map(str, args)])
        res = tmp_path / "res"
        assert not res.exists() or not any(res.iterdir()), "a failed run left results behind"
        return str(e.value)

    def with_dets(dets, images=root / "test"):
        return fails(f"images={images}", f"detections={dets}", f"out={tmp_path / 'res'}")

    d = tmp_path / "d.json"
    err = with_dets(_gt_detections(root, d, **{"2": {"category_id": 99}}))
    assert f"{d}: entry 2: category_id 99 is not an object of this dataset" in err
    err = with_dets(_gt_detections(root, d, **{"3": {"image_id": 77}}))
    assert f"{d}: entry 3 (scene 1, image 77," in err and "no such image" in err
    err = with_dets(_gt_detections(root, d, **{"4": {"bbox": [5000.0, 5000.0, 40.0, 40.0]}}))
    assert f"{d}: entry 4 (scene 1, image 4, bbox [5000.0, 5000.0, 40.0, 40.0]): bbox" in err and "no pixel inside" in err
    d.write_text(json.dumps([{"scene_id": 1, "image_id": 0, "category_id": 1, "score": 1.0}]))
    assert f"{d}: entry 0: lacks bbox" in with_dets(d)
    # An image that cannot be read: a copy of the split with one frame's file broken.
    broken = tmp_path / "broken" / "test"
    shutil.copytree(root / "test", broken)
    bad = sorted((broken / "000001" / "rgb").iterdir())[1]
    bad.write_bytes(b"not a png")
    err = with_dets(_gt_detections(root, d), images=broken)
    assert f"{d}: entry 1 (scene 1, image 1," in err and f"cannot read image {bad}" in err
    # Keys of one image with a folder, a drawing named like a file, no out=.
    folder = [f"images={root / 'test'}", f"detections={d}"]
    assert "bbox= is for one image" in fails(*folder, f"out={tmp_path / 'r'}", "bbox=[1,2,3,4]")
    assert "draw=<dir> is the folder of the pictures" in fails(*folder, f"out={tmp_path / 'r'}", "draw=x.png")
    assert "images=<dir> needs out=<dir>" in fails(*folder)
