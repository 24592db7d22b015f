"""Simulation for safenav: a PX4-like vehicle on the MAVLink wire (pymavlink), world scenes
and a camera. PX4 SITL itself is not needed: any MAVSDK client flies the simulated vehicle
exactly as it would fly PX4 SITL (default link: it sends to 127.0.0.1:14540)."""
