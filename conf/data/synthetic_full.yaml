# The synthetic stand-in at the real dataset's size (282 objects, ~1035 images, ~8000 rectangles).
defaults:
  - synthetic
  - _self_
synthetic:
  n_objects: 282
  images_per_object: 3.67
