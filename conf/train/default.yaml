# `python -m stages.train` (not a DVC stage): which model of `models` to cross-validate in memory.
model: mm_delm
