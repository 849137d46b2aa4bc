# Sensitivity sweep of one model over n_hidden x lambda (paper section 5.3, Figs. 10-12).
# The default is a coarse grid (3 n_h x 6 lambda); the paper's
# full 10 x 11 grid (n_hidden 500..5000, lambda 10^0..10^10) is `dvc exp run -S sweep=paper`.
model: mm_delm
n_hidden: [500, 1000, 2000]
lam: [1.0, 100.0, 1.0e4, 1.0e6, 1.0e8, 1.0e10]
lam_scope: all        # all: every layer's lambda (Algorithm 1's lambda_h); classifier: the readout's only
split: image
fixed_lam: 1.0        # Fig. 11: accuracy against n_hidden at this lambda
fixed_n_hidden: 2000  # Fig. 12: accuracy against lambda at this n_hidden
