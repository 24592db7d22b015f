# Rules 4.1 and 4.2 alone: a stop sign beside the route; slow, stop, pause 3 s, go on.
name: stop
world: {size_ne_m: [40, 20], origin_ne_m: [-5, -10]}
stop_signs:
  - {ne_m: [15, 1.0]}
start_ne_m: [0, 0]
goal_ne_m: [30, 0]
