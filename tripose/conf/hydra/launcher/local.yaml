# @package hydra.launcher
# The cluster code path on one machine (submitit's local executor): every job of the sweep runs
# at once as its own process, with submitit's pickles and logs in <sweep dir>/.submitit/ as on
# SLURM. `python -m tripose.train +experiment=test_b -m hydra/launcher=local`.
# The jobs inherit the environment: with N jobs on C cores, OMP_NUM_THREADS=C/N avoids
# oversubscription (cpus_per_task and mem_gb mean nothing to the local executor).
defaults:
  - submitit_local
  - _self_

submitit_folder: ${hydra.sweep.dir}/.submitit/%j
name: tripose-${task_name}
timeout_min: 240   # a job still running then is killed
nodes: 1
tasks_per_node: 1
gpus_per_node: 0   # submitit sets CUDA_VISIBLE_DEVICES to the first N GPUs: set 1 with trainer=gpu
