# A short version of the paper's scenario for the end-to-end tests (about 25 s of flight):
# a tree by the direct line, a sidewalk band to cross, and a battery that crosses the 30 %
# low-battery threshold a few seconds after take-off.
name: short
description: tree, sidewalk band, low battery early; 16 m
seed: 0
world: {size_ne_m: [30, 20], origin_ne_m: [-5, -10], resolution_m: 0.1}
terrain:
  base: grass
  patches:
    - {label: sidewalk, kind: strip, from_ne_m: [10, -10], to_ne_m: [10, 10], width_m: 1.5}
trees:
  - {ne_m: [5, 1.2], radius_m: 0.6}
start_ne_m: [0, 0]
goal_ne_m: [16, 0]
altitude_m: 4
wind: {north_m_s: 0.3, east_m_s: 0.2, gust_m_s: 0.1}
battery: {start_percent: 31.5, drain_factor: 4}
