# Hydra multirun on a SLURM cluster through hydra-submitit-launcher (pip install -e '.[slurm]'):
#   python -m stages.train -m hydra/launcher=slurm hydra.launcher.partition=<yours> \
#       common.n_hidden='range(500,5001,500)' common.lam=1,10,100,...
# One job per grid point; each writes result.json, `python -m stages.collect <sweep dir>` joins them.
defaults:
  - submitit_slurm
timeout_min: 60
cpus_per_task: 4
mem_gb: 16
nodes: 1
tasks_per_node: 1
array_parallelism: 64
