# A small synthetic dataset in the exact Cornell file format (60 objects, ~240 images, ~1900
# rectangles, a quarter of the real set): for tests and quick looks. The default, data=synthetic,
# has the real set's size.
defaults:
  - limits: default
  - _self_
source: synthetic
path: null
urls: []
synthetic:
  seed: 0
  n_objects: 60            # the real set: 282 objects, 1035 images (data=synthetic)
  images_per_object: 4.0
  depth_format: tiff       # tiff (Kaggle re-release), pcd (original point clouds) or both
  rectangles_per_image: 8.0
  positive_fraction: 0.64
  label_noise: 0.03
