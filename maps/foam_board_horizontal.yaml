# Seed experiment 5.3 (horizontal flight sequence with a real obstacle). The 1 x 1 x 0.1 m foam board stands upright
# on the floor in the middle of the aviary: 1 m wide along x, 0.1 m thick along y, 1 m tall. The drones fly at
# 0.5 m, below the board's top edge, so they must go around it. Lattice: one layer at 0.5 m, spacing 0.3 m,
# 18-connectivity (in one layer: the 8 horizontal neighbours), kept >= 0.15 m (Crazyflie obstacle radius) from the
# board and the walls. Two Crazyflies swap corners across the board.
name: foam_board_horizontal
localisation: lps-twr
arena: {lo: [0, 0, 0], hi: [1.8, 1.8, 2.0]}
obstacles:
  - {center: [0.9, 0.9, 0.5], size: [1.0, 0.1, 1.0]}
roadmap:
  lattice: {spacing: 0.3, connectivity: 18, heights: [0.5]}
limits: {vmax: 0.5, amax: 1.0}
defaults: {speed: 0.3, body: crazyflie, obstacle_radius: 0.12, margin: 0.03}
agents:
  - {name: "1", start: [0.45, 0.15, 0.5], goal: [1.35, 1.65, 0.5], uri: "radio://0/80/2M/E7E7E7E701"}
  - {name: "2", start: [1.35, 1.65, 0.5], goal: [0.45, 0.15, 0.5], uri: "radio://0/80/2M/E7E7E7E702"}
