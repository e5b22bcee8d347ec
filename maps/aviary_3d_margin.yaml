# aviary_3d.yaml with the default 3 cm margin: six Crazyflies (downwash ellipsoid 0.12 x 0.12 x 0.30 m, obstacle
# radius 0.12 m + 0.03 m margin = the same 0.15 m lattice) cross from the y = 0.15 m side at 0.55 m up to the far side
# at 1.15 m, reversing their order. Every pair keeps 3 cm beyond its envelope, every drone 3 cm beyond its obstacle
# sphere. SMT-CBS^R does not prove a plan optimal on it within a minute (the margin forbids the exactly-touching
# passes of the margin-free optimum); with `--timeout` it returns the prioritized plan (makespan 7.534 s, planned
# in a fraction of a second) with its proven lower bound (optimum >= 7.098 s, gap 6.1 %).
# Obstacles: a 0.4 x 0.4 x 1.2 m pillar in the middle and a duct hanging from the ceiling. Roadmap: a 3D lattice,
# spacing 0.3 m, 26-connectivity, centred in the arena (layers z = 0.25 ... 1.75 m).
name: aviary_3d_margin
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
