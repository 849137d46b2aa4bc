# Data contact sheet: a few synthetic images beside the real pcd0100 and pcd0312.
n_synthetic: 6
real_ids: [100, 312]
