# @package hydra.launcher
# The cluster code path on one machine (submitit's local executor): every job of the sweep runs
# at once as its own process, with submitit's pickles and logs in <sweep dir>/.submitit/ as on
# SLURM. `python -m tripose.train +experiment=test_b -m hydra/launcher=local`.
defaults:
  - submitit_local
  - _self_

submitit_folder: ${hydra.sweep.dir}/.submitit/%j
name: tripose-${task_name}
timeout_min: 240
nodes: 1
tasks_per_node: 1
cpus_per_task: 1
gpus_per_node: 0   # CUDA_VISIBLE_DEVICES is emptied for 0; set 1 with trainer=gpu
