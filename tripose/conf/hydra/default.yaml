run:
  # A new folder per run; with `resume=<run_dir>`, that run's folder (tripose/run/resume.py).
  dir: ${tripose.run_dir_or:${resume},${paths.root_dir}/outputs/${task_name}/runs/${now:%Y-%m-%d_%H-%M-%S}}
output_subdir: ${tripose.hydra_subdir:${resume}}
sweep:
  # Relative to the working directory: the sweep folder is made before Hydra's runtime values
  # (which paths.root_dir reads) exist, so it cannot use them.
  dir: outputs/${task_name}/multiruns/${now:%Y-%m-%d_%H-%M-%S}
  subdir: ${hydra.job.num}
job:
  chdir: false
help:
  app_name: tripose
  header: |
    tripose-train (python -m tripose.train) trains a descriptor network; tripose-preview shows its
    training triplets. Both take Hydra overrides: group=option and key=value.
    Examples:
      tripose-train +experiment=lmo_colour data.root=/data/bop/lmo
      tripose-train -m +experiment=test_b
      tripose-preview data=linemod data.root=/data/bop/lmo
    Data: data.root, or the environment's TRIPOSE_DATA (the presets' data folder); caches: TRIPOSE_CACHE.
    The config below has the default data group's keys (data=toy); to see another data group's own keys, choose it:
      tripose-train data=meshes --help      tripose-train data=linemod --help
    An error ends the command in one line; --verbose (or HYDRA_FULL_ERROR=1) shows its traceback.
  footer: |
    Every config group's options are listed above and the composed config below; docs/config-keys.md explains the keys.
