# Rule 1 alone: a long open field; only the speed limit (5 km/h) binds.
name: speed
world: {size_ne_m: [60, 20], origin_ne_m: [-5, -10]}
start_ne_m: [0, 0]
goal_ne_m: [50, 0]
