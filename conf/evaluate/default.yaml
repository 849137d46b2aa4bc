# Which cross-validation splits the pipeline evaluates (both are reported; image-wise is the
# paper's Table 1 protocol).
splits: [image, object]
