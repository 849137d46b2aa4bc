# Which cross-validation splits the pipeline evaluates. Image-wise is the paper's Table 1
# protocol; add the object-wise split (unseen objects) with `evaluate.splits=[image,object]`.
splits: [image]
