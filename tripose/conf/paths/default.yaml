# Where data, caches and outputs live. TRIPOSE_DATA and TRIPOSE_CACHE (environment) override the
# defaults, which are relative to the folder the command runs in.
root_dir: ${hydra:runtime.cwd}
data_dir: ${oc.env:TRIPOSE_DATA,${paths.root_dir}/../shared/data}
cache_dir: ${oc.env:TRIPOSE_CACHE,${paths.root_dir}/.cache/tripose}
output_dir: ${hydra:runtime.output_dir}
