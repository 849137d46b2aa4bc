# Grasp detection (issue 9; mmdelm.detection.DetectionSettings holds the same defaults and
# documents each one; tests/detection/test_detection.py checks that they agree).
# Object region: table surface fitted to depth, pixels in front of it, largest (colour-confirmed) component.
surface_degree: 3          # polynomial in pixel coordinates (the real Cornell table is not a plane in 3-D)
surface_sample_px: 2000    # pixels sampled for the table fit
ransac_iterations: 500     # quadratic trials; the largest consensus is the table
ransac_threshold_m: 0.02   # metres from a trial surface that still support it
min_height_m: 0.006        # metres in front of the table for a pixel to be on an object
low_height_m: 0.001        # the same for pixels whose colour changed vs the background image (low parts, flat objects)
despeckle_px: 5            # morphological opening kernel (px) against speckles
min_component_px: 100      # smallest component (px) that can be an object
max_components: 1          # the largest components kept
drop_border_components: true  # components touching the image border are not the object
background_threshold: 30.0 # grey levels of colour change vs the background image: confirms components, removes no pixel
seed: 0                    # seed of the table fit's sampling
# Candidates (Lenz et al. 2015): grid x orientations x openings x plate lengths, mostly on the object.
angles_deg: [0.0, 15.0, 30.0, 45.0, 60.0, 75.0, 90.0, 105.0, 120.0, 135.0, 150.0, 165.0]
stride_px: 12              # grid step of the rectangle centres (px)
openings_px: [20, 40, 60, 80]   # |p0p1| (px) where no training rectangles are given (detect() called directly)
openings_from_training: true    # detection: each fold's openings cover its labelled positives' widths; ship: all of them
opening_step_px: 20             # spacing (px) of those openings
plate_lengths_px: [15, 30]      # |p1p2| (px)
min_on_object: 0.25        # least fraction of a candidate's pixels on the object region (plates lie off it)
# Scoring.
prefilter_keep: 1000       # candidates the prefilter (scorer.prefilter, when set) passes to the pruning model
cascade_keep: 170          # candidates the pruning model passes to the final model (170: by the measured time, issue 18's 0.3 s per image; benchmarks/results_predict.md)
smooth_weight: 0.5         # share of the mean score of a candidate's one-step lattice neighbours in its score (0: none; 0.5 chosen on held-out training objects, benchmarks/select_smoothing.py)
nms_iou: 0.25              # overlap (IoU) above which the lower-scored rectangle is suppressed
