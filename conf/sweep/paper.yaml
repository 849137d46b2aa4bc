# The paper's full grid (section 5.3): 10 x 11 points.
defaults:
  - default
  - _self_
n_hidden: [500, 1000, 1500, 2000, 2500, 3000, 3500, 4000, 4500, 5000]
fixed_n_hidden: 4000
lam: [1.0, 10.0, 100.0, 1.0e3, 1.0e4, 1.0e5, 1.0e6, 1.0e7, 1.0e8, 1.0e9, 1.0e10]
