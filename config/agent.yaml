# safenav agent settings. Every key can be overridden by an environment variable:
# SAFENAV_<SECTION>__<KEY>, e.g. SAFENAV_VEHICLE__CONNECTION_URL=udpin://0.0.0.0:14550.
# Relative paths are relative to this file's folder.
rules_file: rules.yaml
output_dir: ../out
# goal in metres from home (north, east); may also come from --goal or an MQTT command
goal_north_east_m: null

vehicle:
  connection_url: udpin://0.0.0.0:14540   # PX4 SITL's offboard link (MAVSDK listens)
  vehicle_id: safenav-1
  connect_timeout_s: 30
  health_timeout_s: 60
  takeoff_altitude_m: 5.0

rates:
  control_hz: 20        # offboard setpoints; PX4 needs > 2 Hz, safenav requires >= 20
  perception_hz: 5
  planning_hz: 2
  monitor_dt_s: 0.1     # STL sample period

camera:
  source: http://127.0.0.1:8554/stream.mjpg   # device index, file, RTSP or HTTP MJPEG URL
  width_px: 352
  height_px: 352
  fx_px: 300.0
  fy_px: 300.0
  pitch_deg: 45.0       # below the horizon; 90 = looking straight down (45: a stop sign 2 m up is in view from 11 m, at 60 only from 5 m)
  reconnect_backoff_s: 0.5
  stale_after_s: 2.0

segmenter:
  backend: color        # clipseg (extra "vlm") or color
  model: CIDAS/clipseg-rd64-refined   # hub id or local folder for clipseg
  threads: 2
  dtype: auto           # auto (bf16 where the CPU computes it natively), fp32 or bf16
  # colour backend: the palette fitted by `safenav perception calibrate` from labelled frames
  # of the simulator's renderer (python -m sitl frames); calibrate your own for a real camera
  palette: palettes/raycast.yaml

map:
  raised_labels_m: {stop_sign: 2.0}   # objects above the ground: height of their centre
  tall_obstacle_depth_m: {tree: 2.0}  # map a tree's blob only 2 m beyond its ground edge
  max_range_m: 12.0   # fuse ground cells up to 12 m away (farther: grazing, altitude-error prone)
  size_m: 100
  resolution_m: 0.25
  origin_north_m: -50
  origin_east_m: -50
  decay_per_s: 0.0
  unknown_cost_per_m: 2.0

modes:
  low_battery_percent: 30   # switch to low_battery below this ...
  dwell_s: 2.0              # ... for this long (debounce)
  hysteresis_percent: 2.0   # a dip must exceed this margin before the dwell starts
  use_px4_warning: true     # PX4's battery warning state also triggers the switch
  auto_switch: true         # false: never switch automatically (a "normal only" baseline)

planning:
  planner: rrtx             # rrtx: one RRT-X tree repaired each round (grid planner as fallback); grid
  screen: true              # screen every candidate against the hard STL specs before flying
  deadline_s: 5.0           # a plan not ready by then counts as failed (retried, hovering)
  retry_s: 20.0             # failed plans are retried this long, then the vehicle lands

recovery:                   # holds, their timeouts and escalations (docs/MISSION.md)
  resume_after_s: 1.0       # after a stale-state PX4 hold: state fresh this long -> resume
  stale_land_after_s: 10.0  # state stale this long -> PX4 LAND
  camera_hold_s: 20.0       # camera or perception lost this long -> land
  perception_fail_k: 5      # consecutive frames that fail segmentation = perception lost
  task_restarts_land: 6     # a task restarted this often -> land
  operator_hold_s: 600.0    # an operator hold longer than this -> land
  land_timeout_s: 120.0     # PX4 not reporting landed/disarmed by then -> exit non-zero
  energy_reserve_s: 5.0     # low battery: land when the goal (and the descent) is further
  critical_battery_percent: 7.0  # than the battery lasts to PX4's BAT_CRIT_THR, less the reserve

mqtt:
  enabled: false
  host: 127.0.0.1
  port: 1883                # 8883 for the TLS listener of config/mosquitto/mosquitto-safenav.conf
  # username: safenav-1     # = vehicle_id with config/mosquitto/acl.conf; password via
  #                         # SAFENAV_MQTT__PASSWORD
  tls: false
  # ca_file: /etc/safenav/mqtt-ca.crt       # the CA that signed the broker's certificate
  # cert_file: /etc/safenav/mqtt-client.crt # client certificate, if the broker requires one
  # key_file: /etc/safenav/mqtt-client.key
  topic_prefix: safenav
  # signed commands (README "MQTT ground link"): `safenav cmd keygen FILE`, same file on the
  # ground station; without a key the link only publishes (commands are refused)
  # command_key_file: /etc/safenav/command.key
  command_window_s: 5.0     # a command's ts_ms within +- this of the agent's clock
  allow_override: false     # true: `switch_mode ... override` may relax low-battery rules
  status_hz: 2

logging:
  level: info
  json_output: null         # null: JSON lines unless on a terminal
