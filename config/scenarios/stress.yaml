# Stress: dense random trees (a new layout per seed), gusts, GPS noise and camera dropouts.
name: stress
seed: 0
world: {size_ne_m: [60, 40], origin_ne_m: [-10, -20]}
terrain:
  patches:
    - {label: sidewalk, kind: strip, from_ne_m: [25, -20], to_ne_m: [25, 20], width_m: 2.5}
random_trees: {count: 40, radius_m: [0.4, 1.0], min_ne_m: [3, -15], max_ne_m: [45, 15], keep_clear_m: 3}
start_ne_m: [0, 0]
goal_ne_m: [45, 0]
wind: {north_m_s: 1.0, east_m_s: -0.5, gust_m_s: 0.6, gust_period_s: 4}
camera: {noise_std: 8, blur_px: 0.8, dropout_probability: 0.1}
faults:
  - {kind: gps_noise, start_s: 20, duration_s: 5, magnitude: 0.8}
  - {kind: camera_dropout, start_s: 30, duration_s: 3}
  - {kind: gust, start_s: 40, duration_s: 6, magnitude: 1.5}
