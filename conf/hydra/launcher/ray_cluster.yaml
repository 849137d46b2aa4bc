# Hydra multirun on a Ray cluster (pip install -e '.[ray]'): an existing cluster with
#   RAY_ADDRESS=<head>:6379 python -m stages.train -m hydra/launcher=ray_cluster ...
# or, without RAY_ADDRESS, the cluster a `ray start` on this machine started, else a new local
# Ray instance (address=local: always a new one). README, "Sensitivity sweeps": running on a cluster.
defaults:
  - ray
ray:
  init:
    address: null
  remote:
    num_cpus: 1
