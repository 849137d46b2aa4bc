# The generated report (reports/index.md, reports/figures/).
n_verdict_images: 4   # rows of the Fig. 9-style verdict panel
n_detection_images: 8  # test images of the detection figure (half hits, half misses where possible)
n_failure_images: 4   # test images per cause in the failures figure (spread over the cause's scores)
predict_real_ids: [100, 101]  # real samples with depth that `mmdelm predict` is shown on
predict_top_k: 5
