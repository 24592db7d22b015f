# Rule 3 alone: a sidewalk band 4 m wide across the route; crossing it takes under 5 s at the
# speed limit, lingering on it does not.
name: sidewalk
world: {size_ne_m: [40, 20], origin_ne_m: [-5, -10]}
terrain:
  patches:
    - {label: sidewalk, kind: strip, from_ne_m: [15, -10], to_ne_m: [15, 10], width_m: 4}
start_ne_m: [0, 0]
goal_ne_m: [30, 0]
