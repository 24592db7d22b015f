# colour palette written by `safenav perception calibrate` (README, Perception)
fitted_from: 120 labelled frames in out/calib/frames
spread_k: 4.0
min_hue_spread: 6.0
iou_on_these_frames:
  grass: 0.9024
  sidewalk: 0.9356
  tree: 0.9298
  water: 0.9727
  stop_sign: 0.7112
labels:
  grass:
    bgr:
    - 45
    - 126
    - 75
    hue_spread: 6.0
    sat_spread: 23.72
    val_spread: 83.03
    pixels: 2400000
    hsv_mean:
    - 49.0
    - 163.0
    - 126.0
  sidewalk:
    bgr:
    - 137
    - 142
    - 136
    hue_spread: 90.0
    sat_spread: 23.72
    val_spread: 59.3
    pixels: 839999
    hsv_mean:
    - 65.0
    - 11.0
    - 142.0
  tree:
    bgr:
    - 22
    - 60
    - 25
    hue_spread: 11.86
    sat_spread: 53.37
    val_spread: 71.16
    pixels: 641371
    hsv_mean:
    - 57.0
    - 163.0
    - 60.0
  water:
    bgr:
    - 132
    - 86
    - 39
    hue_spread: 6.0
    sat_spread: 23.72
    val_spread: 59.3
    pixels: 318082
    hsv_mean:
    - 105.0
    - 179.0
    - 132.0
  stop_sign:
    bgr:
    - 26
    - 23
    - 124
    hue_spread: 6.0
    sat_spread: 41.51
    val_spread: 124.54
    pixels: 24676
    hsv_mean:
    - 179.0
    - 208.0
    - 124.0
