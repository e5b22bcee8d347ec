# A 3D mission in the aviary (1.8 x 1.8 x 2 m): six Crazyflies (downwash ellipsoid 0.12 x 0.12 x 0.30 m,
# obstacle radius 0.15 m) cross from the y = 0.15 m side at 0.55 m up to the far side at 1.15 m, reversing their order.
# Obstacles: a 0.4 x 0.4 x 1.2 m pillar in the middle and a duct hanging from the ceiling. Roadmap: a 3D lattice,
# spacing 0.3 m, 26-connectivity, centred in the arena (layers z = 0.25 ... 1.75 m).
name: aviary_3d
localisation: mocap
arena: {lo: [0, 0, 0], hi: [1.8, 1.8, 2.0]}
obstacles:
  - {center: [0.9, 0.9, 0.6], size: [0.4, 0.4, 1.2]}
  - {lo: [0.0, 0.6, 1.3], hi: [0.6, 1.2, 2.0]}
roadmap:
  lattice: {spacing: 0.3, connectivity: 26}
limits: {vmax: 1.0, amax: 2.0}
defaults: {speed: 0.4, body: crazyflie, obstacle_radius: 0.15, margin: 0.0}
agents:
  - {name: "1", start: [0.15, 0.15, 0.55], goal: [1.65, 1.65, 1.15], uri: "radio://0/80/2M/E7E7E7E701"}
  - {name: "2", start: [0.45, 0.15, 0.55], goal: [1.35, 1.65, 1.15], uri: "radio://0/80/2M/E7E7E7E702"}
  - {name: "3", start: [0.75, 0.15, 0.55], goal: [1.05, 1.65, 1.15], uri: "radio://0/80/2M/E7E7E7E703"}
  - {name: "4", start: [1.05, 0.15, 0.55], goal: [0.75, 1.65, 1.15], uri: "radio://0/80/2M/E7E7E7E704"}
  - {name: "5", start: [1.35, 0.15, 0.55], goal: [0.45, 1.65, 1.15], uri: "radio://0/80/2M/E7E7E7E705"}
  - {name: "6", start: [1.65, 0.15, 0.55], goal: [0.15, 1.65, 1.15], uri: "radio://0/80/2M/E7E7E7E706"}
