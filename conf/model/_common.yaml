# Hyper-parameters shared by the four Table 1 models (paper: lambda = 1, n_h = 4000, k1 = k2 = 2,
# sigmoid hidden units). The DVC pipeline trains all four from these; `python -m stages.train model=<name>`
# trains one.
n_hidden: 4000        # nodes of every hidden layer
lam: 1.0              # lambda of the final ELM classifier (eq. 5, 7, 8)
lam_ae: ${.lam}       # lambda of every ELM-AE layer (Algorithm 1's lambda_h); the paper uses one value
k1: 2                 # ELM-AE layers per modality (MM-DELM)
k2: 2                 # shared ELM-AE layers after fusion (MM-DELM)
n_layers: 4           # ELM-AE layers of the single-modality and shallow-fusion networks (= k1 + k2)
dtype: float32
random_state: 0
