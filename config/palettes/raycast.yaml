# colour palette written by `safenav perception calibrate` (README, Perception)
fitted_from: 120 labelled frames in out/calib/frames
spread_k: 5.0
min_hue_spread: 3.0
iou_on_these_frames:
  grass: 0.9003
  sidewalk: 0.9586
  tree: 0.9276
  water: 0.9743
  stop_sign: 0.7058
labels:
  grass:
    bgr:
    - 45
    - 125
    - 74
    hue_spread: 7.41
    sat_spread: 29.65
    val_spread: 103.78
    pixels: 2400000
    hsv_mean:
    - 49.0
    - 163.0
    - 125.0
  sidewalk:
    bgr:
    - 137
    - 142
    - 136
    hue_spread: 90.0
    sat_spread: 29.65
    val_spread: 74.13
    pixels: 849556
    hsv_mean:
    - 65.0
    - 11.0
    - 142.0
  tree:
    bgr:
    - 22
    - 60
    - 25
    hue_spread: 14.83
    sat_spread: 66.72
    val_spread: 88.96
    pixels: 701630
    hsv_mean:
    - 57.0
    - 163.0
    - 60.0
  water:
    bgr:
    - 131
    - 85
    - 39
    hue_spread: 7.41
    sat_spread: 29.65
    val_spread: 66.72
    pixels: 352818
    hsv_mean:
    - 105.0
    - 179.0
    - 131.0
  stop_sign:
    bgr:
    - 26
    - 22
    - 122
    hue_spread: 7.41
    sat_spread: 51.89
    val_spread: 148.26
    pixels: 23166
    hsv_mean:
    - 179.0
    - 208.0
    - 122.0
histogram:
  file: raycast.hist.npz
  sigma_bins: 0.5
  iou_on_these_frames:
    grass: 0.994
    sidewalk: 0.9834
    tree: 0.879
    water: 0.9935
    stop_sign: 0.7461
