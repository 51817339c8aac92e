run:
  # A new folder per run; with `resume=<run_dir>`, that run's folder (tripose/resume.py).
  dir: ${tripose.run_dir_or:${resume},${paths.root_dir}/outputs/${task_name}/runs/${now:%Y-%m-%d_%H-%M-%S}}
output_subdir: ${tripose.hydra_subdir:${resume}}
sweep:
  # Relative to the working directory: the sweep folder is made before Hydra's runtime values
  # (which paths.root_dir reads) exist, so it cannot use them.
  dir: outputs/${task_name}/multiruns/${now:%Y-%m-%d_%H-%M-%S}
  subdir: ${hydra.job.num}
job:
  chdir: false
