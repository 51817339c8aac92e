"""BOP's protocol (data=bop): the test set is the targets file's instances, no test image
trains, real training frames come from their own split; and every instance has its own box."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from hydra.errors import InstantiationException

from tripose.data.bop import BopObjects
from tripose.run.config import ConfigError

from .bop_fixture import write_bop
from .conftest import TINY_REAL, compose


@pytest.fixture(scope="module")
def bop_root(tmp_path_factory):
    """A BOP root with a test split (8 frames), a train split of other poses (6 frames) and a
    targets file listing frames 0-3 of the test split."""
    root = tmp_path_factory.mktemp("bop")
    write_bop(root, num_objects=2, frames=8)
    other = tmp_path_factory.mktemp("other")
    write_bop(other, num_objects=2, frames=6, seed=1)
    shutil.move(str(other / "test"), str(root / "train"))
    gt = json.loads((root / "test" / "000001" / "scene_gt.json").read_text())
    targets = [{"scene_id": 1, "im_id": f, "obj_id": g["obj_id"], "inst_count": 1} for f in range(4) for g in gt[str(f)]]
    (root / "test_targets_bop19.json").write_text(json.dumps(targets))
    return root


def test_two_instances_of_one_object_have_their_own_boxes(bop_root, tmp_path):
    root = tmp_path / "two"
    shutil.copytree(bop_root, root)
    scene = root / "test" / "000001"
    gt, info = (json.loads((scene / f"{n}.json").read_text()) for n in ("scene_gt", "scene_gt_info"))
    # Frame 0 gets a second instance of its object, shifted 6 cm right, with a box of its own.
    g, i = gt["0"][0], info["0"][0]
    gt["0"].append({**g, "cam_t_m2c": [g["cam_t_m2c"][0] + 60.0, *g["cam_t_m2c"][1:]]})
    box = [i["bbox_visib"][0] + 40, i["bbox_visib"][1], i["bbox_visib"][2], i["bbox_visib"][3]]
    info["0"].append({**i, "bbox_visib": box, "bbox_obj": box})
    for n, d in (("scene_gt", gt), ("scene_gt_info", info)):
        (scene / f"{n}.json").write_text(json.dumps(d))
    src = BopObjects(root, min_visib=0.5)
    assert src.instance_box(1, 0, 0) == [float(v) for v in i["bbox_visib"]]
    assert src.instance_box(1, 0, 1) == [float(v) for v in box]
    arrays = src.real_samples(0.25, 32, "box")
    first = (arrays["frame"] == 0).nonzero()[0]
    assert arrays["inst"][first].tolist() == [0, 1]
    # Two windows, 40 px apart: two different crops (the first instance's was cut from its own box).
    assert not np.array_equal(arrays["rgb"][first[0]], arrays["rgb"][first[1]])
    one = BopObjects(bop_root, min_visib=0.5).real_samples(0.25, 32, "box")
    assert np.array_equal(one["rgb"][(one["frame"] == 0).nonzero()[0][0]], arrays["rgb"][first[0]])


def test_bop_protocol_tests_the_targets_and_trains_on_the_train_split(bop_root, tmp_path):
    from tripose.run.builders import build_datamodule

    cfg = compose(["data=bop", f"data.root={bop_root}", "data.train_split=train", "data.min_visib=0.5",
                   "data.train_min_visib=0.5", f"paths.cache_dir={tmp_path / 'cache'}", *TINY_REAL])
    dm = build_datamodule(cfg)
    dm.setup("fit")
    targets = json.loads((bop_root / "test_targets_bop19.json").read_text())
    assert len(dm.sets["test"]) == len(targets) == 4
    assert sorted(dm.real_test_info["frame"].tolist()) == [0, 1, 2, 3]
    train = dm.sets["train"]
    assert int(train.real.sum()) == 6  # the 6 frames of the train split, none of the test split
    assert dm.names == ["obj_01", "obj_02"]
    # No targets file: every instance (visib >= min_visib) of the test split is tested.
    cfg2 = compose(["data=bop", f"data.root={bop_root}", "data.targets=null", "data.min_visib=0.5",
                    f"paths.cache_dir={tmp_path / 'cache'}", *TINY_REAL])
    dm2 = build_datamodule(cfg2)
    dm2.setup("test")
    assert len(dm2.sets["test"]) == 8


def test_bop_protocol_bad_settings(bop_root, tmp_path):
    from tripose.run.builders import build_datamodule
    from tripose.run.config import validate

    # Errors of the objects' constructor come wrapped by Hydra's instantiate, message kept.
    base = ["data=bop", f"data.root={bop_root}", f"paths.cache_dir={tmp_path / 'cache'}", *TINY_REAL]
    with pytest.raises(ConfigError, match="data.protocol=bop trains on no test image, but data.real_train_fraction=0.5"):
        validate(compose([*base, "data.real_train_fraction=0.5"]))
    with pytest.raises(ConfigError, match="data.protocol must be 'paper'"):
        validate(compose([*base, "data.protocol=coco"]))
    with pytest.raises(ConfigError, match="data.train_split=test is the test split itself"):
        validate(compose([*base, "data.train_split=test"]))
    with pytest.raises(InstantiationException, match=r"BOP test targets \(data.targets\) not found: .*nothere.json"):
        build_datamodule(compose([*base, "data.targets=nothere.json"]))
    bad = tmp_path / "bad_targets.json"
    bad.write_text(json.dumps([{"scene_id": 1, "im_id": 0}]))
    with pytest.raises(InstantiationException, match=r"bad_targets.json: entry 0 is not \{scene_id, im_id, obj_id, inst_count\}"):
        build_datamodule(compose([*base, f"data.targets={bad}"]))
    with pytest.raises(ConfigError, match="data.train_split needs a BOP source"):
        build_datamodule(compose(["data=toy", "+data.train_split=train", *TINY_REAL]))
