# Distributed data parallel with Lightning: one process per device, gradients all-reduced.
# `trainer=ddp trainer.devices=2` on one machine's CPUs (gloo); `trainer=ddp trainer.accelerator=gpu
# trainer.devices=4 trainer.num_nodes=2` on GPUs (NCCL; under SLURM, Lightning reads the node list).
# Each rank draws its own data.batch_size triplets per step (an effective batch of
# devices x num_nodes x data.batch_size) from seeds derived from `seed`, the epoch and its rank.
defaults:
  - cpu
strategy: ddp
devices: 2
num_nodes: 1
# bf16 autocast is a CPU/AMX speed-up; on GPUs use `trainer.precision=bf16-mixed` where supported.
precision: bf16-mixed
