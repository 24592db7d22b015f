# safenav rules for PX4 SITL SIH (and the lockstep vehicle fitted to it, `vehicle: px4_fit`):
# the paper's rules of rules.yaml, with `stopped` at the speed a hovering PX4 multicopter on
# SIH actually stays under. `safenav sim --px4` (and `--vehicle px4_fit`) uses this file
# unless `--rules` names another (README, "Fly against PX4 SITL").
#
# Why. The paper's rule 4.2 asks for "speed == 0" at a stop sign; a measured speed is never
# exactly zero, so `stopped` is a speed under a noise floor. rules.yaml's 0.2 km/h is our
# simulated vehicle's. On PX4 SIH, PX4 holds its own estimate still while SIH's truth moves:
# hovering on zero-velocity setpoints at 5 m with EKF2 set for SIH (bench/px4_hover.py,
# docs/BENCHMARKS.md "Real PX4"), the true speed's maxima were 0.72 and 1.08 km/h over 30 s
# and 1.30 and 0.70 km/h over 12 s after a 1 m/s leg; in the paper flights' stop-sign pauses
# at most 0.70 km/h. Even with an ideal velocity aid fused by EKF2 the truth moved at
# 0.22-0.52 km/h RMS. No agent that sees PX4's estimate can hold 0.2 km/h there.
# 1.5 km/h is above every measured maximum (1.30 km/h) and under `slow` (2 km/h), so rules
# 4.1 and 4.2 still ask for a stop, not for slow flight.
version: 1
extends: rules.yaml

definitions:
  stopped: speed_kph < 1.5
