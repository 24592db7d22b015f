# Rule 5 alone: a sidewalk runs along the direct line; the grass beside it is a little longer.
name: preference
world: {size_ne_m: [40, 20], origin_ne_m: [-5, -10]}
terrain:
  patches:
    - {label: sidewalk, kind: strip, from_ne_m: [5, 0], to_ne_m: [25, 0], width_m: 2.5}
start_ne_m: [0, 0]
goal_ne_m: [30, 0]
