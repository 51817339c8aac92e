root_dir: ${hydra:runtime.cwd}
data_dir: ${paths.root_dir}/../shared/data
cache_dir: ${paths.root_dir}/.cache/tripose
output_dir: ${hydra:runtime.output_dir}
