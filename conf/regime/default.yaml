# The hidden-nodes-against-training-samples figure: the main sweep's lambda curve at one n_h,
# repeated on a random `fraction` of the objects (a quarter: about the size of
# data=synthetic_small, fewer training rectangles per fold than hidden nodes).
model: ${sweep.model}
n_hidden: ${sweep.fixed_n_hidden}
lam: ${sweep.lam}
fraction: 0.25
seed: 0
