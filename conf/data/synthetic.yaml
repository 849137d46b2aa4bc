# The embedded default: a synthetic dataset in the exact Cornell file format at the real Cornell
# set's size and shape (the paper's regime: ~6,400 training rectangles per fold). Real: 1035 images of 282
# objects, 8019 rectangles, 5110 positive (63.7 %); this draws 1034 images of 282 objects,
# about 8000 rectangles, about 64 % positive.
defaults:
  - synthetic_small
  - _self_
synthetic:
  n_objects: 282
  images_per_object: 3.65    # a mean: 1034 images at seed 0 (2..6 per object)
  rectangles_per_image: 8.0  # asked for; about 7.8 are found per image (real: 7.75)
  positive_fraction: 0.655   # asked for; label noise and hard positives not found give ~0.64
