# The mode switch alone: the battery crosses the low-battery threshold early in the flight.
name: low_battery
world: {size_ne_m: [50, 20], origin_ne_m: [-5, -10]}
trees:
  - {ne_m: [20, 1.9], radius_m: 0.6}
start_ne_m: [0, 0]
goal_ne_m: [40, 0]
battery: {start_percent: 33, drain_factor: 4}
