# Sensitivity sweep of one model over n_hidden x lambda (paper section 5.3, Figs. 10-12).
# The paper's full grid: n_hidden: [500, 1000, 1500, 2000, 2500, 3000, 3500, 4000, 4500, 5000]
# and lam: [1, 10, ..., 1e10] (`python -m stages.params sweep=paper`).
model: mm_delm
n_hidden: [500, 1000, 2000, 3000, 4000, 5000]
lam: [1.0, 100.0, 1.0e4, 1.0e6, 1.0e8, 1.0e10]
lam_scope: all        # all: every layer's lambda (Algorithm 1's lambda_h); classifier: the readout's only
split: image
fixed_lam: 1.0        # Fig. 11: accuracy against n_hidden at this lambda
fixed_n_hidden: 4000  # Fig. 12: accuracy against lambda at this n_hidden
