# Hyper-parameters the Table 1 models share (paper: lambda = 1, n_h = 4000, sigmoid hidden units,
# depth k1 + k2 = 4 for every network). Each conf/models/<name>.yaml reads the ones it takes by
# interpolation: set one here for every model (dvc exp run -S common.lam=100), or one model's own
# (dvc exp run -S models.mm_delm.lam=100).
n_hidden: 4000        # nodes of every hidden layer
lam: 1.0              # lambda of the final ELM classifier (eq. 5, 7, 8)
lam_ae: ${.lam}       # lambda of every ELM-AE layer (Algorithm 1's lambda_h); the paper uses one value
n_layers: 4           # ELM-AE layers of the single-modality and shallow-fusion networks (= MM-DELM's k1 + k2)
dtype: float32
random_state: 0
