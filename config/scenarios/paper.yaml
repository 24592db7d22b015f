# The paper's scenario: start and goal on grass separated by a sidewalk band, trees near the
# direct line (the 1 m / 2 m buffers change the path), and a battery that crosses the 30 %
# low-battery threshold about midway (rules tighten: 3 km/h, 2 m, 3 s sidewalk exit, grass
# preference removed). A hedge of trees lines the south edge of the band with one gap, and
# the stop sign stands at the gap: every route to the goal passes it, so every flight slows,
# stops 3 s at the sign and goes on (rules 4.1/4.2), then crosses the band (rule 3) in
# whichever mode is in force by then (the campaign's battery jitter puts the switch before
# the crossing in about half the trials). The gap is 8.4 m clear (7.6 m at worst with the
# campaign's tree jitter): 4.4 m (3.6 m) free between the low-battery 2 m buffers.
# The band is 1.5 m wide: under 3 km/h (2.7 km/h after the shield's margin) a 2.5 m band takes
# over 3.3 s to cross, so the low-battery R1 and R3 could not both hold.
name: paper
description: grass - hedge with one gap at a stop sign - sidewalk band - grass; trees by the line; low battery midway
seed: 0
world: {size_ne_m: [60, 40], origin_ne_m: [-10, -20], resolution_m: 0.1}
terrain:
  base: grass
  patches:
    - {label: sidewalk, kind: strip, from_ne_m: [20, -20], to_ne_m: [20, 20], width_m: 1.5}
    - {label: water, kind: disc, centre_ne_m: [32, 12], radius_m: 3.0}
trees:
  # the two trees by the direct line
  - {ne_m: [10, 1.6], radius_m: 0.8}
  - {ne_m: [30, -1.8], radius_m: 0.8}
  # the hedge along the band's south edge (north 18.4); its one gap is clear from east -3.1 to 5.3
  - {ne_m: [18.4, -19.2], radius_m: 0.7}
  - {ne_m: [18.4, -17.8], radius_m: 0.7}
  - {ne_m: [18.4, -16.4], radius_m: 0.7}
  - {ne_m: [18.4, -15.0], radius_m: 0.7}
  - {ne_m: [18.4, -13.6], radius_m: 0.7}
  - {ne_m: [18.4, -12.2], radius_m: 0.7}
  - {ne_m: [18.4, -10.8], radius_m: 0.7}
  - {ne_m: [18.4, -9.4], radius_m: 0.7}
  - {ne_m: [18.4, -8.0], radius_m: 0.7}
  - {ne_m: [18.4, -6.6], radius_m: 0.7}
  - {ne_m: [18.4, -5.2], radius_m: 0.7}
  - {ne_m: [18.4, -3.8], radius_m: 0.7}
  - {ne_m: [18.4, 6.0], radius_m: 0.7}
  - {ne_m: [18.4, 7.4], radius_m: 0.7}
  - {ne_m: [18.4, 8.8], radius_m: 0.7}
  - {ne_m: [18.4, 10.2], radius_m: 0.7}
  - {ne_m: [18.4, 11.6], radius_m: 0.7}
  - {ne_m: [18.4, 13.0], radius_m: 0.7}
  - {ne_m: [18.4, 14.4], radius_m: 0.7}
  - {ne_m: [18.4, 15.8], radius_m: 0.7}
  - {ne_m: [18.4, 17.2], radius_m: 0.7}
  - {ne_m: [18.4, 18.6], radius_m: 0.7}
stop_signs:
  - {ne_m: [17.2, 1.0]}
start_ne_m: [0, 0]
goal_ne_m: [40, 0]
altitude_m: 5
wind: {north_m_s: 0.5, east_m_s: 0.3, gust_m_s: 0.2}
battery: {start_percent: 42, drain_factor: 4}
camera: {noise_std: 3}
