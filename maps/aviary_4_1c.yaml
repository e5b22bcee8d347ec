# Another obstacle layout on the thesis' grid (our Fig. "4.1c"): a 0.5 x 0.5 m pillar in the middle of the aviary,
# so the centre vertex 4 has no edges and the drones fly the ring of the other eight.
name: aviary_4_1c
localisation: mocap
arena: {lo: [0, 0, 0], hi: [1.8, 1.8, 2.0]}
obstacles:
  - {center: [1.0, 1.0, 1.0], size: [0.5, 0.5, 2.0]}
roadmap: {mapR: aviary_4_1c.mapR, z: 1.0}
limits: {vmax: 0.5, amax: 1.0}
defaults: {speed: 0.2, body: crazyflie, obstacle_radius: 0.15}
agents:
  - {name: "1", start: 0, goal: 8}
  - {name: "2", start: 8, goal: 0}
  - {name: "3", start: 2, goal: 6}
