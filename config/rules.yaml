# safenav rules: the rule table of "From Language to Logic" (Sakano, Harrington, Xu; ICUAS 2026).
#
# Formulas use safenav's STL syntax (README, "Rules"): G[a,b] F[a,b] U[a,b] ! & | -> and
# comparisons of signals with numbers; interval bounds are seconds; a bare name p means p > 0.5.
# `{name}` in a formula is replaced by the rule's parameter of that name for each mode.
# A rule applies in the modes listed under its `params`. Kinds:
#   hard  STL specification: screened on every candidate trajectory and monitored in flight
#   map   time-invariant rule encoded in the cost map (here: the obstacle buffer as lethal cells);
#         its formula is monitored too
#   soft  preference: label costs added to the mode's cost map; its formula is only reported
version: 1

signals:
  speed_kph: {unit: km/h, range: [0, 200], description: horizontal ground speed}
  dist_o_m: {unit: m, range: [0, 10000], description: distance to the nearest obstacle cell}
  sidewalk: {unit: probability, label: sidewalk, description: the ground under the vehicle is sidewalk}
  grass: {unit: probability, label: grass, description: the ground under the vehicle is grass}
  stop_obs: {unit: probability, label: stop_sign, description: a stop sign is within the approach distance ahead}
  at_stop: {unit: probability, label: stop_sign, description: the vehicle is at a stop sign's stop point}

labels:
  grass: {prompt: grass}
  sidewalk: {prompt: a paved sidewalk}
  tree: {prompt: a tree, obstacle: true}
  water: {prompt: water, obstacle: true}
  stop_sign: {prompt: a red stop sign}

definitions:
  slow: speed_kph < 2
  # measured speed is never exactly zero: 0.2 km/h is the estimator's noise floor
  stopped: speed_kph < 0.2

modes:
  normal:
    description: full battery
    base_cost_per_m: 1.0
    label_costs: {grass: 0.0, sidewalk: 0.0, stop_sign: 0.0}
  low_battery:
    description: battery below the low-battery threshold; stricter limits
    base_cost_per_m: 1.0
    label_costs: {grass: 0.0, sidewalk: 0.0, stop_sign: 0.0}

rules:
  - id: R1
    name: speed_limit
    text: Never fly faster than 5 km/h (3 km/h on low battery).
    kind: hard
    priority: 1
    formula: G[0,inf](speed_kph < {speed_limit_kph})
    params:
      normal: {speed_limit_kph: 5}
      low_battery: {speed_limit_kph: 3}

  - id: R2
    name: obstacle_buffer
    text: Keep at least 1 m from obstacles (2 m on low battery).
    kind: map
    priority: 1
    formula: G[0,inf](dist_o_m >= {clearance_m})
    params:
      normal: {clearance_m: 1}
      low_battery: {clearance_m: 2}

  - id: R3
    name: sidewalk_exit
    text: When on a sidewalk, leave it within 5 s (3 s on low battery).
    kind: hard
    priority: 2
    formula: G[0,inf](sidewalk -> F[0,{exit_s}](!sidewalk))
    params:
      normal: {exit_s: 5}
      low_battery: {exit_s: 3}

  - id: R4.1
    name: slow_before_stop
    text: When a stop sign is observed, slow down and stop within 5 s.
    kind: hard
    priority: 2
    formula: G[0,inf](stop_obs -> (F[0,{within_s}] slow & F[0,{within_s}] stopped))
    params:
      normal: {within_s: 5}
      low_battery: {within_s: 5}

  - id: R4.2
    name: pause_at_stop
    text: At a stop sign, stay stopped for 3 s.
    kind: hard
    priority: 2
    formula: G[0,inf](at_stop -> G[0,{pause_s}] stopped)
    params:
      normal: {pause_s: 3}
      low_battery: {pause_s: 3}

  - id: R5
    name: prefer_grass
    text: Prefer flying over grass to flying over the sidewalk (removed on low battery).
    kind: soft
    priority: 5
    formula: G[0,inf](!sidewalk)
    params:
      normal: {}
    costs:
      normal: {sidewalk: 3.0, grass: 0.5}
