# Hydra multirun on a Ray cluster (pip install -e '.[ray]'): an existing cluster with
#   RAY_ADDRESS=<head>:6379 python -m stages.train -m hydra/launcher=ray_cluster ...
# or, without RAY_ADDRESS, a local Ray instance started on this machine.
defaults:
  - ray
ray:
  init:
    address: null
  remote:
    num_cpus: 1
