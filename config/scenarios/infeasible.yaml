# Rules that cannot all hold: the start is a grass island inside a sidewalk ring 8 m wide,
# and the goal lies outside it. Every way out crosses at least 8 m of sidewalk, which takes
# over 7 s at the route speed under the 5 km/h limit, and rule 3 allows 5 s on a sidewalk:
# every route violates R1 or R3. The agent should end in a typed screening failure (no
# route satisfies the hard rules), hold, and land on the island.
# Today (2026-12-16) it does not, and this file is the reproducer: the camera looks ahead
# (60 degrees down), so the ring is seen only in the directions flown; routes through unseen
# cells are screened optimistically, and after ~40 s of screening failures along the
# island's edge one route enters the ring where its entry was not yet seen, and the vehicle
# lands on it ("no safe plan for 20 s"). Requiring every route's first braking distance to
# be seen keeps it on the island but stalls the paper flights whose camera has not looked
# sideways yet (6 of 20): the agent would have to turn to look before it moves.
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
