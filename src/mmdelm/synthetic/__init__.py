"""Synthetic stand-in for the Cornell Grasping Dataset, written in the exact Cornell file format.

Until the real data is brought in, this is what the pipeline trains on, so it imitates the real
set where it matters for grasp recognition from 24x24 gripper-aligned RGB-D patches:

- scenes like Cornell's: one object near the middle of a white foam board (sometimes cloth or
  wood), a board behind the table and carpet beyond it, seen by a Kinect-like camera
  (the Cornell image size of :mod:`mmdelm.data.cornell`, f = 525 px) 0.6-0.8 m above the
  table, looking down with a slight tilt;
- 8 object families (boxes, standing and lying cylinders, fruit-like ellipsoids, bowls and cups
  with rims, tools with handles, flat objects), several images per object (new pose, position,
  light), Cornell-like descriptions, one object id per physical object in ``z.txt``;
- Lambertian shading from the height-map normals, soft cast shadows, sensor noise in both
  modalities, depth holes at edges / in the projector's shadow / at random;
- both modalities matter: some objects are nearly the colour of the table (visible mostly in
  depth), some are dark, shiny or transparent (depth lost or very noisy over them);
- labels from geometry (:mod:`mmdelm.synthetic.grasps`), with some label noise; every image
  gets at least one rectangle.

Modules: :mod:`~mmdelm.synthetic.config` (:class:`SyntheticConfig`),
:mod:`~mmdelm.synthetic.objects` (shapes, colours, textures), :mod:`~mmdelm.synthetic.scene`
(camera, backdrop, ray casting, shading, sensors), :mod:`~mmdelm.synthetic.grasps` (rectangles
and labels), :mod:`~mmdelm.synthetic.dataset` (planning, rendering, writing the files),
:mod:`~mmdelm.synthetic.oracle` (each image's scene geometry, written beside the Cornell files,
and the labelling rule applied to any rectangle: is a detected grasp truly graspable).
The Cornell file writers, the image size and the rectangle geometry are the real-data code's
(:mod:`mmdelm.data.cornell`, :mod:`mmdelm.features.patches`).
"""

from mmdelm.synthetic.config import SyntheticConfig
from mmdelm.synthetic.dataset import generate_dataset

__all__ = ["SyntheticConfig", "generate_dataset"]
