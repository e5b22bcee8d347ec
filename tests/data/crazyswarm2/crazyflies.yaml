# A lab's crazyflies.yaml in Crazyswarm2's layout (crazyflie/config/crazyflies.yaml), written for mapfly's tests.
# The URIs are rewritten by the tests to point at simulated drones.
fileversion: 3

robots:
  cf1:
    enabled: true
    uri: radio://0/80/2M/E7E7E7E701
    initial_position: [0.0, 0.0, 0.0]
    type: cf21  # see robot_types
  cf2:
    enabled: true
    uri: radio://0/80/2M/E7E7E7E702
    initial_position: [0.5, 0.0, 0.0]
    type: cf21
    firmware_params:
      kalman:
        resetEstimation: 1
  cf3:
    enabled: false
    uri: radio://0/80/2M/E7E7E7E703
    initial_position: [1.0, 0.0, 0.0]
    type: cf21_mocap_deck
    role: spare
  cf4:
    enabled: true
    uri: radio://0/80/2M/E7E7E7E704
    initial_position: [1.5, 0.0, 0.0]
    type: cf21_mocap_deck
    firmware_params:
      locSrv:
        extPosStdDev: 2e-3  # this robot overrides all's value

robot_types:
  cf21:
    motion_capture:
      enabled: true
      marker: default_single_marker
      dynamics: default
    big_quad: false
    battery:
      voltage_warning: 3.8  # V
      voltage_critical: 3.7  # V
  cf21_mocap_deck:
    motion_capture:
      enabled: true
      marker: mocap_deck
      dynamics: default
    big_quad: false
    battery:
      voltage_warning: 3.8
      voltage_critical: 3.7
    firmware_params:
      ring:
        effect: 7

all:
  firmware_logging:
    enabled: false
    default_topics:
      pose:
        frequency: 10  # Hz
  firmware_params:
    commander:
      enHighLevel: 1
    stabilizer:
      estimator: 2  # 1: complementary, 2: kalman
      controller: 2  # 1: PID, 2: mellinger
    pid_attitude:
      roll_kp: 6.0
      yaw_kd: 0.35
    locSrv:
      extPosStdDev: 1e-3
      extQuatStdDev: 0.05
  broadcasts:
    num_repeats: 15
    delay_between_repeats_ms: 1
