# Rule 2 alone: a gate of trees 3 m apart on the direct line; with the 1 m buffer the gate
# is passable (1 m of free corridor), with the 2 m buffer it is not.
name: buffer
world: {size_ne_m: [40, 24], origin_ne_m: [-5, -12]}
trees:
  - {ne_m: [15, -2.3], radius_m: 0.8}
  - {ne_m: [15, 2.3], radius_m: 0.8}
start_ne_m: [0, 0]
goal_ne_m: [30, 0]
