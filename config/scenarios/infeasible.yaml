# Rules that cannot all hold: the start is a grass island inside a sidewalk ring 8 m wide,
# and the goal lies outside it. Every way out crosses at least 8 m of sidewalk, which takes
# over 7 s at the route speed under the 5 km/h limit, and rule 3 allows 5 s on a sidewalk:
# every route violates R1 or R3. The agent must end in a typed screening failure (no route
# satisfies the hard rules), hold, and land where it is, never fly a violating route
# (tests/sim/test_infeasible.py).
name: infeasible
description: a grass island in a sidewalk ring 8 m wide; no route out satisfies R1 and R3
seed: 0
world: {size_ne_m: [50, 50], origin_ne_m: [-25, -25], resolution_m: 0.1}
terrain:
  base: grass
  patches:
    - {label: sidewalk, kind: disc, centre_ne_m: [0, 0], radius_m: 11}
    - {label: grass, kind: disc, centre_ne_m: [0, 0], radius_m: 3}
start_ne_m: [0, 0]
goal_ne_m: [16, 0]
altitude_m: 10
wind: {north_m_s: 0.0, east_m_s: 0.0, gust_m_s: 0.0}
battery: {start_percent: 95, drain_factor: 1}
