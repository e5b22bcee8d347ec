# A 10 x 10 x 3 m hall with four obstacles (a column, a mezzanine shelf, a low block, a hanging duct) and twenty
# Crazyflies (downwash ellipsoid, obstacle radius 0.15 m) crossing from the x < 1.5 m side to the far side, each to
# the point mirrored through the hall's centre. Roadmap: 3D lattice, spacing 0.6 m, 26-connectivity, centred
# (x, y = 0.2 ... 9.8 m; z = 0.3 ... 2.7 m).
# Flown with motion capture; the 3 cm margin is below its error budget (`mapfly verify` itemises it: 4.7 cm at
# take-off), so `mapfly go` refuses it without --below-budget.
name: hall_3d
localisation: mocap
arena: {lo: [0, 0, 0], hi: [10, 10, 3]}
obstacles:
  - {lo: [4.0, 2.0, 0.0], hi: [5.0, 3.0, 3.0]}
  - {lo: [3.0, 5.0, 1.2], hi: [7.0, 6.0, 1.4]}
  - {lo: [6.0, 7.0, 0.0], hi: [8.0, 8.5, 1.0]}
  - {lo: [2.5, 7.5, 2.2], hi: [5.5, 8.2, 3.0]}
roadmap:
  lattice: {spacing: 0.6, connectivity: 26}
limits: {vmax: 1.0, amax: 2.0}
defaults: {speed: 0.5, body: crazyflie, obstacle_radius: 0.15, margin: 0.03}
agents:
  - {name: "1", start: [0.8, 2, 0.9], goal: [9.2, 8, 2.1]}
  - {name: "2", start: [0.8, 3.2, 0.9], goal: [9.2, 6.8, 2.1]}
  - {name: "3", start: [0.8, 4.4, 0.9], goal: [9.2, 5.6, 2.1]}
  - {name: "4", start: [0.8, 5.6, 0.9], goal: [9.2, 4.4, 2.1]}
  - {name: "5", start: [0.8, 6.8, 0.9], goal: [9.2, 3.2, 2.1]}
  - {name: "6", start: [1.4, 2, 0.9], goal: [8.6, 8, 2.1]}
  - {name: "7", start: [1.4, 3.2, 0.9], goal: [8.6, 6.8, 2.1]}
  - {name: "8", start: [1.4, 4.4, 0.9], goal: [8.6, 5.6, 2.1]}
  - {name: "9", start: [1.4, 5.6, 0.9], goal: [8.6, 4.4, 2.1]}
  - {name: "10", start: [1.4, 6.8, 0.9], goal: [8.6, 3.2, 2.1]}
  - {name: "11", start: [0.8, 2, 2.1], goal: [9.2, 8, 0.9]}
  - {name: "12", start: [0.8, 3.2, 2.1], goal: [9.2, 6.8, 0.9]}
  - {name: "13", start: [0.8, 4.4, 2.1], goal: [9.2, 5.6, 0.9]}
  - {name: "14", start: [0.8, 5.6, 2.1], goal: [9.2, 4.4, 0.9]}
  - {name: "15", start: [0.8, 6.8, 2.1], goal: [9.2, 3.2, 0.9]}
  - {name: "16", start: [1.4, 2, 2.1], goal: [8.6, 8, 0.9]}
  - {name: "17", start: [1.4, 3.2, 2.1], goal: [8.6, 6.8, 0.9]}
  - {name: "18", start: [1.4, 4.4, 2.1], goal: [8.6, 5.6, 0.9]}
  - {name: "19", start: [1.4, 5.6, 2.1], goal: [8.6, 4.4, 0.9]}
  - {name: "20", start: [1.4, 6.8, 2.1], goal: [8.6, 3.2, 0.9]}
