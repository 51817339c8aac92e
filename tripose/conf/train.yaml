# tripose training: `python -m tripose.train [+experiment=NAME] [key=value ...]`
defaults:
  - _self_
  - views: default
  - patch: default
  - noise: fractal
  - augment: default
  - lighting: fixed
  - scenes: none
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
# Processes that render the template and training sets on a cache miss (each with its own
# OpenGL context); the sets are the same for any count. auto: one per core, at most 4 (sets under
# 2,000 views stay in this process). On 2 cores a 15-object preparation took 132 s in two
# workers against 193 s in one, at the same peak memory (bench/notes.md).
render_workers: auto
# Continue a killed run in its own folder, with its saved config: `resume=outputs/.../runs/<time>`
# (from its checkpoints/last.ckpt; see tripose/run/resume.py).
resume: null
# Start from a checkpoint's full training state in a new run folder (resume= is the usual choice).
ckpt_path: null
# Networks trained one after another on the same sets, seeds seed .. seed+members-1 (members
# 1.. in <run>/members/seed_<s>/); the test (and tripose.evaluate, the Predictor) matches with
# all their descriptors side by side. 1 = one network (tripose/run/members.py).
members: 1
# Exponential moving average of the weights, updated after every step (Lightning's
# EMAWeightAveraging): validation, the checkpoints and the test use the average. null = off;
# 0.999 averages over about the last 1,000 steps (10 epochs of 100 steps).
ema_decay: null
# Stop when the checkpoint's metric (callbacks.model_checkpoint.monitor) has not improved for this
# many epochs; the schedule still runs over trainer.max_epochs, so the best checkpoint is the one a
# full run would have kept up to that epoch. null = train every epoch.
early_stop_patience: null
# Evaluate the best checkpoint (by callbacks.model_checkpoint.monitor) on the test set after training.
test_best: true
# After the test, full 6D poses from a real BOP test set's GT boxes (retrieval.pose_refine'd and
# not), scored with BOP's errors into <run>/poses and metrics.json (*/bop/*, */pose/*), as
# tripose-evaluate export=bop gives them: true in the LM-O presets; a few minutes on 2 cores.
test_poses: false
# Template matching at evaluation (tripose.retrieval): the paper's 1-NN by default. `refine`
# averages the top-k same-object rotations near the top-1 (can beat the template grid).
retrieval:
  backend: auto   # auto (faiss if installed) | faiss | torch
  kind: flat      # flat (exact) | ivf | hnsw (approximate, for 10^5+ templates)
  k: 1
  refine: false
  vote: false     # the object the top-k vote for (inverse-distance weights) instead of the top-1's
  # Each test query also matched rolled in-plane by these degrees (e.g. [-7.5, 7.5]); the most
  # confident variant answers, its rotation rolled back (tripose.evaluate and a run's test figures).
  inplane_tta: []
  # The box-shape gate: templates whose silhouette box's |log(w/h)| differs from the query's
  # detection box's by more are not candidates (null: off; 0.26 is the real LM-O training crops'
  # 99th percentile against their GT-nearest template, docs/real-photos.md).
  aspect_tol: null
  # Re-rank the nearest verify_k templates by their colour gradients against the query's
  # (LINE-2D's similarity, tripose.retrieval.verify), each also tried rolled by verify_rolls
  # degrees and shifted by up to verify_shift pixels: null (off) | edges. Needs refine=false,
  # vote=false, inplane_tta=[] (it picks the pose itself); test figures, tripose.evaluate,
  # tripose.diagnose and the Predictor.
  verify: null
  verify_k: 50
  verify_rolls: [-10, -5, 5, 10]
  verify_shift: 1
  # Each 6D pose (the Predictor, tripose-predict, tripose-evaluate export=bop) refined against the
  # image (tripose.refine): colour (the contour against the image's colours) | depth (then ICP
  # against the depth image) | none | auto (depth when a depth image is given, else colour).
  pose_refine: auto
