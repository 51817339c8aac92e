"""tripose installs like a tool: a built wheel carries its configs and console scripts, and
trains, evaluates and predicts from a folder outside the checkout."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import sysconfig
import zipfile
from importlib import metadata
from pathlib import Path

import pytest

from tests.conftest import ROOT, TINY_REAL

SCRIPTS = ("tripose-train", "tripose-evaluate", "tripose-predict", "tripose-report", "tripose-preview", "tripose-diagnose",
           "tripose-export")


def _run(cmd: list[str], cwd: Path, env: dict, timeout: int = 600) -> subprocess.CompletedProcess:
    out = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert out.returncode == 0, f"{cmd}\n{out.stdout[-2000:]}\n{out.stderr[-3000:]}"
    return out


def test_declared_dependencies_are_the_installed_ones():
    """pyproject's requirements hold for the environment the tests run in (OpenCV 5, PyYAML, ...)."""
    from packaging.requirements import Requirement

    reqs = [Requirement(r) for r in metadata.requires("tripose") or []]
    core = [r for r in reqs if r.marker is None]
    names = {r.name.lower() for r in core}
    assert {"opencv-contrib-python-headless", "pyyaml", "torch"} <= names
    assert "h5py" not in names and "hydra-submitit-launcher" not in names  # extras: [bigbird], [slurm]
    for r in core:
        assert r.specifier.contains(metadata.version(r.name), prereleases=True), f"{r} but {metadata.version(r.name)}"


@pytest.mark.slow
def test_wheel_installs_and_runs_outside_the_checkout(tmp_path):
    # Build the wheel from the checkout (no build isolation: setuptools is already here, and no
    # network is needed).
    dist = tmp_path / "dist"
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(dist), str(ROOT)],
         tmp_path, dict(os.environ))
    wheel = next(dist.glob("tripose-*.whl"))
    names = zipfile.ZipFile(wheel).namelist()
    assert "tripose/conf/train.yaml" in names and "tripose/conf/experiment/lmo_colour.yaml" in names
    assert "tripose/conf/hydra/launcher/local.yaml" in names
    # A fresh venv: the wheel alone, its dependencies from this environment's site-packages
    # (a .pth file), so that the test needs no network; the checkout is not importable there.
    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)], tmp_path, dict(os.environ))
    py = venv / "bin" / "python"
    purelib = "import sysconfig; print(sysconfig.get_paths()['purelib'])"
    site = Path(subprocess.check_output([str(py), "-c", purelib], text=True).strip())
    (site / "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    _run([sys.executable, "-m", "pip", "--python", str(py), "install", "--no-deps", "-q", str(wheel)], tmp_path,
         dict(os.environ))
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH",)}
    env["PATH"] = f"{venv / 'bin'}{os.pathsep}{env['PATH']}"
    work = tmp_path / "elsewhere"
    work.mkdir()
    where = _run([str(py), "-c", "import tripose; print(tripose.__file__)"], work, env).stdout.strip()
    assert str(site) in where and str(ROOT) not in where
    for script in SCRIPTS:
        assert (venv / "bin" / script).is_file(), script
    for script in ("tripose-predict", "tripose-evaluate", "tripose-report", "tripose-diagnose", "tripose-export"):
        out = _run([str(venv / "bin" / script), "--help"], work, env, timeout=120)
        assert "usage: " + script in out.stdout, script
    assert "tripose-train" in _run([str(venv / "bin" / "tripose-train"), "--help"], work, env, timeout=120).stdout
    # Train one tiny epoch on the toy objects, evaluate it, predict one detection.
    cache = tmp_path / "cache"
    run_dir = work / "outputs" / "toy"
    _run([str(venv / "bin" / "tripose-train"), *TINY_REAL, "data.num_objects=2", "patch.channels=[rgb]",
          f"paths.cache_dir={cache}", f"hydra.run.dir={run_dir}"], work, env)
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert metrics["test/n"] > 0
    ev = work / "eval"
    _run([str(venv / "bin" / "tripose-evaluate"), f"run_dir={run_dir}", f"out={ev}", f"paths.cache_dir={cache}"], work, env)
    assert json.loads((ev / "metrics.json").read_text())["test/n"] == metrics["test/n"]
    # Predict: any colour image and box give an answer of the run's objects, as JSON.
    import cv2
    import numpy as np

    cv2.imwrite(str(work / "frame.png"), np.random.default_rng(0).integers(0, 255, (480, 640, 3), dtype=np.uint8))
    out = _run([str(venv / "bin" / "tripose-predict"), f"run_dir={run_dir}", "image=frame.png", "K=[572.4,573.6,325.3,242.0]",
                "bbox=[600,200,80,60]"], work, {**env, "TRIPOSE_CACHE": str(cache)})  # the box runs past the border
    res = json.loads(out.stdout)
    assert res["obj"] in (0, 1) and len(res["quaternion"]) == 4 and len(res["t"]) == 3
    # The run as a model file: the same answer from it alone.
    _run([str(venv / "bin" / "tripose-export"), f"run_dir={run_dir}", "out=toy.tripose", f"paths.cache_dir={cache}"], work, env)
    out = _run([str(venv / "bin" / "tripose-predict"), "model=toy.tripose", "image=frame.png", "K=[572.4,573.6,325.3,242.0]",
                "bbox=[600,200,80,60]"], work, env)
    assert json.loads(out.stdout) == res
