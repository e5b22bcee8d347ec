# aviary_3d_8.yaml with the default 3 cm margin (obstacle radius 0.12 m + 0.03 m: the same lattice). SMT-CBS^R
# does not prove a plan optimal on it within a minute: with `--timeout` it returns the prioritized plan (8.028 s)
# with its proven bound (optimum >= 7.098 s, gap 13.1 %). The tracking benchmark flies it.
name: aviary_3d_8_margin
localisation: mocap
arena: {lo: [0, 0, 0], hi: [1.8, 1.8, 2.0]}
obstacles:
  - {center: [0.9, 0.9, 0.6], size: [0.4, 0.4, 1.2]}
  - {lo: [0.0, 0.6, 1.3], hi: [0.6, 1.2, 2.0]}
roadmap:
  lattice: {spacing: 0.3, connectivity: 26}
limits: {vmax: 1.0, amax: 2.0}
defaults: {speed: 0.4, body: crazyflie, obstacle_radius: 0.12, margin: 0.03}
agents:
  - {name: "1", start: [0.15, 0.15, 0.55], goal: [1.65, 1.65, 1.15], uri: "radio://0/80/2M/E7E7E7E701"}
  - {name: "2", start: [0.45, 0.15, 0.55], goal: [1.35, 1.65, 1.15], uri: "radio://0/80/2M/E7E7E7E702"}
  - {name: "3", start: [0.75, 0.15, 0.55], goal: [1.05, 1.65, 1.15], uri: "radio://0/80/2M/E7E7E7E703"}
  - {name: "4", start: [1.05, 0.15, 0.55], goal: [0.75, 1.65, 1.15], uri: "radio://0/80/2M/E7E7E7E704"}
  - {name: "5", start: [1.35, 0.15, 0.55], goal: [0.45, 1.65, 1.15], uri: "radio://0/80/2M/E7E7E7E705"}
  - {name: "6", start: [1.65, 0.15, 0.55], goal: [0.15, 1.65, 1.15], uri: "radio://0/80/2M/E7E7E7E706"}
  - {name: "7", start: [0.15, 0.45, 0.55], goal: [1.65, 1.35, 1.15], uri: "radio://0/80/2M/E7E7E7E707"}
  - {name: "8", start: [1.65, 0.45, 0.55], goal: [0.15, 1.35, 1.15], uri: "radio://0/80/2M/E7E7E7E708"}
