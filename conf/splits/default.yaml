# Image-wise and object-wise k-fold cross-validation (Lenz et al. 2015).
n_folds: 5
seed: 0
