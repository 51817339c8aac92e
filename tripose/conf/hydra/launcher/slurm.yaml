# @package hydra.launcher
# SLURM cluster sweeps through hydra-submitit-launcher: one array job per sweep, one task per
# configuration. `python -m tripose.train +experiment=test_b -m hydra/launcher=slurm`
# (docs/cluster-sweeps.md). Sized for a CPU job (rendering + training in the main process,
# peak RSS ~2.6 GiB on LineMOD); for a GPU use hydra/launcher=slurm_gpu with trainer=gpu.
# Site settings come from the environment (unset: left out of the sbatch script) or from
# overrides, e.g. hydra.launcher.partition=cpu hydra.launcher.timeout_min=600.
defaults:
  - submitit_slurm
  - _self_

# sbatch scripts, pickled jobs and the jobs' stdout/stderr: <sweep dir>/.submitit/<array id>_<index>/
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
name: tripose-${task_name}
timeout_min: 240
nodes: 1
tasks_per_node: 1
cpus_per_task: 8
gpus_per_node: null   # null, not 0: some sites reject --gpus-per-node=0
mem_gb: 16
partition: ${oc.env:TRIPOSE_SLURM_PARTITION,null}
account: ${oc.env:TRIPOSE_SLURM_ACCOUNT,null}
qos: ${oc.env:TRIPOSE_SLURM_QOS,null}
constraint: ${oc.env:TRIPOSE_SLURM_CONSTRAINT,null}
# How many of a sweep's jobs run at once (sbatch --array=0-N%array_parallelism).
array_parallelism: 8
# Runs in the sbatch script before srun: one torch intra-op thread per allocated core. Add your
# site's lines here (module load ..., source .venv/bin/activate is not needed: jobs run the
# submitting interpreter, sys.executable, which must be on the shared filesystem).
setup:
  - if [ -n "$SLURM_CPUS_PER_TASK" ]; then export OMP_NUM_THREADS=$SLURM_CPUS_PER_TASK; fi
