"""Cluster sweeps through hydra-submitit-launcher: conf/hydra/launcher/{slurm,slurm_gpu,local}.yaml.

The SLURM configs are checked without a cluster (composition, and the sbatch script submitit
writes, with a stand-in ``sbatch``); the local one runs a real 2-job sweep through submitit."""
from __future__ import annotations

import json
import os
import stat
import subprocess
import sys

import pytest
import yaml

from tests.conftest import ROOT, TINY_REAL, check_figures

PRESETS = sorted(p.stem for p in (ROOT / "conf" / "experiment").glob("*.yaml"))
SLURM_ENV = ("TRIPOSE_SLURM_PARTITION", "TRIPOSE_SLURM_ACCOUNT", "TRIPOSE_SLURM_QOS", "TRIPOSE_SLURM_CONSTRAINT")


def compose_hydra(overrides: list[str]):
    """conf/train.yaml with its hydra node, as a multirun would see it (nothing resolved yet)."""
    from hydra import compose, initialize_config_dir

    import tripose.run.config  # noqa: F401  (registers the resolvers)

    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        return compose(config_name="train", overrides=overrides, return_hydra_config=True)


@pytest.fixture
def no_site_env(monkeypatch):
    for k in SLURM_ENV:
        monkeypatch.delenv(k, raising=False)


@pytest.mark.parametrize("preset", PRESETS)
def test_slurm_launcher_composes_for_every_preset(preset, no_site_env):
    from omegaconf import OmegaConf

    cfg = compose_hydra([f"+experiment={preset}", "hydra/launcher=slurm"])
    assert cfg.hydra.runtime.choices["hydra/launcher"] == "slurm"
    launcher = cfg.hydra.launcher
    assert launcher._target_ == "hydra_plugins.hydra_submitit_launcher.submitit_launcher.SlurmLauncher"
    resolved = OmegaConf.to_container(launcher, resolve=True)
    expected = {"nodes": 1, "tasks_per_node": 1, "cpus_per_task": 8, "gpus_per_node": None, "mem_gb": 16,
                "timeout_min": 240, "array_parallelism": 8, "name": f"tripose-{cfg.task_name}", "max_num_timeout": 0,
                "partition": None, "account": None, "qos": None, "constraint": None}
    assert {k: resolved[k] for k in expected} == expected
    # submitit's pickles and logs live in the sweep folder, next to the run folders.
    assert resolved["submitit_folder"] == f"{OmegaConf.select(cfg, 'hydra.sweep.dir')}/.submitit/%j"
    assert resolved["submitit_folder"].startswith(f"outputs/{cfg.task_name}/multiruns/")
    assert any("OMP_NUM_THREADS" in line for line in resolved["setup"])


def test_slurm_site_settings_come_from_the_environment(monkeypatch):
    from omegaconf import OmegaConf

    for k, v in zip(SLURM_ENV, ("cpu", "proj42", "normal", "avx512")):
        monkeypatch.setenv(k, v)
    cfg = compose_hydra(["+experiment=test_b", "hydra/launcher=slurm", "hydra.launcher.timeout_min=30"])
    resolved = OmegaConf.to_container(cfg.hydra.launcher, resolve=True)
    assert [resolved[k] for k in ("partition", "account", "qos", "constraint", "timeout_min")] == [
        "cpu", "proj42", "normal", "avx512", 30]


@pytest.mark.parametrize("preset", PRESETS)
def test_gpu_and_local_launchers_compose(preset, no_site_env):
    from omegaconf import OmegaConf

    gpu = compose_hydra([f"+experiment={preset}", "trainer=gpu", "hydra/launcher=slurm_gpu"])
    assert gpu.trainer.accelerator == "gpu"
    g = OmegaConf.to_container(gpu.hydra.launcher, resolve=True)
    assert g["_target_"].endswith("SlurmLauncher") and g["gpus_per_node"] == 1 and g["mem_gb"] == 32
    local = compose_hydra([f"+experiment={preset}", "hydra/launcher=local"])
    assert local.hydra.launcher._target_ == "hydra_plugins.hydra_submitit_launcher.submitit_launcher.LocalLauncher"
    assert local.hydra.launcher.gpus_per_node == 0 and local.hydra.launcher.nodes == 1


def submit_with_fake_sbatch(overrides, job_overrides, tmp_path, monkeypatch) -> str:
    """Launches through the real SlurmLauncher with stand-in ``sbatch`` and ``srun`` on PATH;
    returns the sbatch script submitit wrote (the jobs themselves never run)."""
    import submitit
    from hydra.core.utils import JobReturn
    from hydra.utils import instantiate

    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    for name, body in (("sbatch", f'cp "$1" {tmp_path / "script.sh"}\necho "Submitted batch job 4242"'),
                       ("srun", "exit 1")):  # submitit only checks that srun exists
        exe = bin_dir / name
        exe.write_text(f"#!/bin/sh\n{body}\n")
        exe.chmod(exe.stat().st_mode | stat.S_IEXEC)
    monkeypatch.setenv("PATH", f"{bin_dir}{os.pathsep}{os.environ['PATH']}")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(submitit.SlurmJob, "results", lambda self: [JobReturn()])

    cfg = compose_hydra(overrides)
    launcher = instantiate(cfg.hydra.launcher)
    launcher.config = cfg  # what Hydra's setup() hands it; launch() reads only the sweep folder from it
    returns = launcher.launch(job_overrides, initial_job_idx=0)
    assert len(returns) == len(job_overrides)
    return (tmp_path / "script.sh").read_text()


def test_slurm_sweep_is_one_array_job(tmp_path, monkeypatch, no_site_env):
    monkeypatch.setenv("TRIPOSE_SLURM_PARTITION", "cpu")
    script = submit_with_fake_sbatch(["+experiment=test_b", "hydra/launcher=slurm"],
                                     [["loss=static"], ["loss=dynamic"]], tmp_path, monkeypatch)
    for flag in ("--array=0-1%2", "--cpus-per-task=8", "--mem=16GB", "--time=240", "--nodes=1",
                 "--ntasks-per-node=1", "--partition=cpu", "--job-name=tripose-test_b", "--signal=USR2@120"):
        assert f"#SBATCH {flag}\n" in script, (flag, script)
    assert "--account" not in script and "--qos" not in script and "gpus" not in script
    assert 'export OMP_NUM_THREADS=$SLURM_CPUS_PER_TASK' in script
    assert f"srun --unbuffered --output {tmp_path}/outputs/test_b/multiruns/" in script
    assert "/.submitit/%A_%a/%A_%a_%t_log.out" in script
    assert f"{sys.executable} -u -m submitit.core._submit" in script  # the submitting interpreter
    (sweep,) = (tmp_path / "outputs" / "test_b" / "multiruns").iterdir()
    for task in ("4242_0", "4242_1"):  # one pickled job per array task, run by submitit.core._submit
        assert (sweep / ".submitit" / task / f"{task}_submitted.pkl").is_file()


def test_slurm_gpu_requests_one_gpu(tmp_path, monkeypatch, no_site_env):
    script = submit_with_fake_sbatch(["+experiment=test_e", "trainer=gpu", "hydra/launcher=slurm_gpu"],
                                     [["loss=static"], ["loss=dynamic"]], tmp_path, monkeypatch)
    assert "#SBATCH --gpus-per-node=1\n" in script and "#SBATCH --mem=32GB\n" in script
    assert "#SBATCH --partition" not in script


@pytest.mark.slow
def test_local_submitit_sweep_runs_both_jobs(tmp_path):
    """test_b's sweep reduced to 2 jobs (descriptor length 3 only), each a submitit process."""
    cmd = [sys.executable, "-m", "tripose.train", "-m", "+experiment=test_b", "model.descriptor_dim=3",
           "data.num_objects=2", *TINY_REAL, f"paths.cache_dir={tmp_path / 'cache'}", "hydra/launcher=local",
           f"hydra.sweep.dir={tmp_path / 'sweep'}"]
    out = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=900, check=False)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "Submitit 'local' sweep output dir" in out.stdout + out.stderr
    sweep = tmp_path / "sweep"
    runs = sorted(p for p in sweep.iterdir() if (p / ".hydra").is_dir())
    assert sorted("loss=dynamic" in p.name for p in runs) == [False, True]
    for run in runs:
        metrics = json.loads((run / "metrics.json").read_text())
        assert metrics["train/epochs"] == 1
        check_figures(metrics, descriptors=run / "test_descriptors.npz")
        saved = yaml.safe_load((run / ".hydra" / "config.yaml").read_text())
        assert saved["loss"]["kind"] == ("dynamic" if "loss=dynamic" in run.name else "static")  # the job its name says
        assert (run / "checkpoints" / "last.ckpt").is_file()
    # One submitit folder per job (named by its process id locally, <array>_<index> on SLURM).
    logs = [d for d in (sweep / ".submitit").iterdir() if list(d.glob("*_log.out"))]
    assert len(logs) == 2
    for d in logs:
        assert "Starting with JobEnvironment" in next(d.glob("*_log.out")).read_text()
        assert list(d.glob("*_result.pkl"))
        assert "Trainer.fit` stopped" in next(d.glob("*_log.err")).read_text()
