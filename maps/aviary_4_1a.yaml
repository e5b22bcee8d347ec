# Fig. 4.1a: the empty aviary (1.8 x 1.8 x 2 m) with the full 3 x 3 grid (spacing 0.6 m, inset 0.4 m) at 1.0 m.
# Two Crazyflies cross over the centre (swap corners).
name: aviary_4_1a
localisation: mocap
arena: {lo: [0, 0, 0], hi: [1.8, 1.8, 2.0]}
roadmap: {mapR: aviary_4_1a.mapR, z: 1.0}
limits: {vmax: 0.5, amax: 1.0}
defaults: {speed: 0.2, body: crazyflie, obstacle_radius: 0.15}
agents:
  - {name: "1", start: 0, goal: 8}
  - {name: "2", start: 8, goal: 0}
