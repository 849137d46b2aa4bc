# The submitit launcher's local executor: the same job submission path as SLURM, run as local
# processes (used by the tests to exercise the SLURM launcher without a cluster).
defaults:
  - submitit_local
timeout_min: 30
cpus_per_task: 1
