# Where data, caches and outputs live. TRIPOSE_DATA and TRIPOSE_CACHE (environment) override the
# defaults. Data and outputs are relative to the folder the command runs in; the cache (rendered
# templates and training views, real crops) is the user's cache folder, ~/.cache/tripose (or
# $XDG_CACHE_HOME/tripose), shared by every command from any folder.
root_dir: ${hydra:runtime.cwd}
data_dir: ${oc.env:TRIPOSE_DATA,${paths.root_dir}/../shared/data}
cache_dir: ${oc.env:TRIPOSE_CACHE,${tripose.user_cache:}}
output_dir: ${hydra:runtime.output_dir}
