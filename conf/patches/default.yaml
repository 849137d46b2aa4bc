# Gripper-aligned 24x24 patches (paper section 5.1; Lenz et al. 2015 depth normalisation).
size: 24
depth_source: auto        # auto (tiff if present, else point cloud), tiff or pcd
on_missing_depth: skip    # skip (warn and leave the image out) or error
# A rectangle is valid with 4 readable 'x y' lines, finite corners, both sides >= 1 px, area >= 1 px^2
# and every corner on the image (the rule of mmdelm.features.patches). An invalid one:
on_invalid_rectangle: skip  # skip (warn naming file and line, count in metrics/patches.json) or error (the first)
depth_outlier_sigma: 4.0  # per-rectangle depth values beyond this many stds are dropped
depth_std_floor: 0.005    # metres; flat patches are not blown up to unit variance
