"""The README's own-object example, run as written: its commands, in a fresh working folder whose
``$HOME/cad`` holds two models in millimetres, and a photo (rendered) beside them.

The training line gets this suite's smallest settings appended (``TINY_REAL``: coarse grids,
32 px, 3 steps); everything else is the README's text, read from the file, so an example that
stops working (a key renamed, a value the parser refuses, a path that does not expand) fails here.
"""
from __future__ import annotations

import json
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import ROOT, TINY_REAL

pytestmark = pytest.mark.slow


def readme_block(heading: str) -> list[str]:
    """The commands of the first ``bash`` block under a README heading (continued lines joined)."""
    text = (ROOT / "README.md").read_text()
    section = text[text.index(heading):]
    block = re.search(r"```bash\n(.*?)```", section, re.S).group(1)
    return [line.strip() for line in block.replace("\\\n", " ").splitlines() if line.strip()]


def _photo(folder: Path, mesh_file: Path) -> tuple[list[int], np.ndarray]:
    """A 640x480 photo of a model at 0.6 m (colour and a millimetre depth PNG) with the README's
    intrinsics; returns the object's box [x, y, w, h] and its centre (metres)."""
    import cv2

    from tripose.data.meshes import MeshObjects
    from tripose.render.renderer import Renderer

    mesh = MeshObjects(mesh_file.parent, units=0.001).meshes()[0]
    K = np.array([[572.4, 0, 325.3], [0, 573.6, 242.0], [0, 0, 1]])
    t = np.array([0.0, 0.0, 0.6])
    R = np.array([[1.0, 0, 0], [0, -1, 0], [0, 0, -1]])  # looking down at the model's top
    with Renderer(640, 480) as r:
        r.set_mesh(mesh)
        view = r.render(K, R, t)
    cv2.imwrite(str(folder / "photo.png"), cv2.cvtColor((view.rgb * 255).round().astype(np.uint8), cv2.COLOR_RGB2BGR))
    cv2.imwrite(str(folder / "depth.png"), (view.depth * 1000).round().astype(np.uint16))
    ys, xs = np.nonzero(view.mask)
    return [int(xs.min()), int(ys.min()), int(np.ptp(xs) + 1), int(np.ptp(ys) + 1)], t


def _iou(a: list[float], b: list[float]) -> float:
    x0, y0 = max(a[0], b[0]), max(a[1], b[1])
    x1, y1 = min(a[0] + a[2], b[0] + b[2]), min(a[1] + a[3], b[1] + b[3])
    inter = max(0.0, x1 - x0) * max(0.0, y1 - y0)
    return inter / (a[2] * a[3] + b[2] * b[3] - inter)


def test_the_readme_own_object_example_runs_as_written(tmp_path):
    from tripose.data.toy import toy_mesh

    home, work = tmp_path / "home", tmp_path / "work"
    (home / "cad").mkdir(parents=True)
    work.mkdir()
    for i, name in enumerate(("mug", "drill")):
        m = toy_mesh(i, seed=5)
        m.apply_scale(1000.0)  # the README's models are in millimetres
        m.export(home / "cad" / f"{name}.ply")
    box, t = _photo(work, home / "cad" / "drill.ply")
    commands = readme_block("## Your own meshes")
    assert [shlex.split(c)[0] for c in commands] == ["tripose-train", "tripose-evaluate", "tripose-predict"]
    readme_box = json.loads(re.search(r"bbox=(\[[^\]]*\])", commands[2]).group(1))
    assert _iou(readme_box, box) > 0.5, (readme_box, box)  # the README's box is this photo's object

    bin_dir = Path(sys.executable).parent  # the console scripts of the environment under test
    env = {**os.environ, "HOME": str(home), "PATH": f"{bin_dir}{os.pathsep}{os.environ['PATH']}",
           "TRIPOSE_CACHE": str(tmp_path / "cache")}
    env.pop("XDG_CACHE_HOME", None)
    outputs = []
    for c in commands:
        if c.startswith("tripose-train"):
            c += " " + " ".join([*TINY_REAL, "data.test_per_object=5"])
        res = subprocess.run(["bash", "-c", c], cwd=work, env=env, capture_output=True, text=True, timeout=600)
        assert res.returncode == 0, f"{c}\n{res.stdout[-3000:]}\n{res.stderr[-3000:]}"
        outputs.append(res.stdout)
    run = work / "outputs" / "cad"
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["test/n"] == 10 and set(metrics) >= {"test/obj_mug/n", "test/obj_drill/n"}
    assert (run / "eval" / "meshes" / "metrics.json").is_file()
    pred = json.loads(outputs[2])
    assert pred["name"] in ("mug", "drill")
    # From the depth PNG in millimetres, the centre is within 5 cm of the truth after 3 steps.
    assert np.linalg.norm(np.array(pred["t"]) - t) < 0.05, pred["t"]
