# tripose training: `python -m tripose.train [+experiment=NAME] [key=value ...]`
defaults:
  - _self_
  - views: default
  - patch: default
  - noise: fractal
  - augment: default
  - model: wohlhart
  - loss: dynamic
  - optimizer: adam
  - scheduler: cosine
  - trainer: cpu
  - callbacks: default
  - logger: tensorboard
  - paths: default
  - hydra: default
  # Last: a data config may set other groups' keys (data=linemod sets patch, views, augment, trainer).
  - data: toy

task_name: train
seed: 0
# Resume from a checkpoint (e.g. <run>/checkpoints/last.ckpt).
ckpt_path: null
# Evaluate the best checkpoint (by callbacks.model_checkpoint.monitor) on the test set after training.
test_best: true
retrieval_backend: auto
