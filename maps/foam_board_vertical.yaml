# Seed experiment 5.4 (vertical flight sequence). The 2 x 1 x 0.1 m foam board is held on stands as a wall across
# the aviary: its 2 m length along x (clipped to the 1.8 m arena: it spans wall to wall), 1 m tall (z 0.5-1.5 m),
# 0.1 m thick at y = 0.9 m. The only ways to the other side are under it (z < 0.5) or over it (z > 1.5): a 3D
# lattice, spacing 0.3 m, 18-connectivity, clearance 0.15 m (layers at z = 0.25 ... 1.75 m).
name: foam_board_vertical
localisation: lps-twr
arena: {lo: [0, 0, 0], hi: [1.8, 1.8, 2.0]}
obstacles:
  - {lo: [0.0, 0.85, 0.5], hi: [1.8, 0.95, 1.5]}
roadmap:
  lattice: {spacing: 0.3, connectivity: 18}
limits: {vmax: 0.5, amax: 1.0}
defaults: {speed: 0.3, body: crazyflie, obstacle_radius: 0.12, margin: 0.03}
agents:
  - {name: "1", start: [0.45, 0.45, 1.15], goal: [1.35, 1.35, 1.15], uri: "radio://0/80/2M/E7E7E7E701"}
  - {name: "2", start: [1.35, 1.35, 1.15], goal: [0.45, 0.45, 1.15], uri: "radio://0/80/2M/E7E7E7E702"}
