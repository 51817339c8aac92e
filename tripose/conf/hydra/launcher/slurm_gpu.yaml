# @package hydra.launcher
# SLURM sweep with one GPU per job: pair with trainer=gpu,
# `python -m tripose.train +experiment=test_b -m trainer=gpu hydra/launcher=slurm_gpu`.
# Rendering and batch generation still run on the CPU cores of the job.
defaults:
  - slurm
  - _self_

gpus_per_node: 1
cpus_per_task: 8
mem_gb: 32
