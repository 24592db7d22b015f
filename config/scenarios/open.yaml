# The paper's scenario as it was until 2026-12-16, without the hedge: most routes swing west of
# the stop sign, so rules 4.1/4.2 are often not triggered (`paper.yaml` makes the sign
# unavoidable). Kept because the issue-13 cause tests (tests/sim/test_campaign_causes.py)
# fly campaign trials of it: start and goal on grass separated by a sidewalk band, trees
# near the direct line, a stop sign near where the natural route meets the sidewalk, and a
# battery that crosses the 30 % low-battery threshold about midway.
# The band is 1.5 m wide: under 3 km/h (2.7 km/h after the shield's margin) a 2.5 m band takes
# over 3.3 s to cross, so the low-battery R1 and R3 could not both hold.
name: open
description: grass - sidewalk band - grass, two trees by the direct line, a stop sign, low battery midway
seed: 0
world: {size_ne_m: [60, 40], origin_ne_m: [-10, -20], resolution_m: 0.1}
terrain:
  base: grass
  patches:
    - {label: sidewalk, kind: strip, from_ne_m: [20, -20], to_ne_m: [20, 20], width_m: 1.5}
    - {label: water, kind: disc, centre_ne_m: [32, 12], radius_m: 3.0}
trees:
  - {ne_m: [10, 1.6], radius_m: 0.8}
  - {ne_m: [30, -1.8], radius_m: 0.8}
stop_signs:
  - {ne_m: [17.2, 1.0]}
start_ne_m: [0, 0]
goal_ne_m: [40, 0]
altitude_m: 5
wind: {north_m_s: 0.5, east_m_s: 0.3, gust_m_s: 0.2}
battery: {start_percent: 40, drain_factor: 4}
camera: {noise_std: 3}
