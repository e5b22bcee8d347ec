# The thesis' scenario (Fig. 4.1b): the 1.8 x 1.8 x 2 m aviary, its 3 x 3 grid (spacing 0.6 m, inset 0.4 m) flown
# at 1.0 m, vertices 3 and 4 left without edges because an obstacle stands there (modelled as a floor-to-ceiling box
# keeping >= 0.3 m from every edge). Two drones as the thesis flew them: spheres of radius 0.2 m at 0.2 m/s.
# Its schedule (thesis_4_1b.schedule) validates against this scene. The drones keep the Crazyflie's 0.15 m obstacle
# sphere from walls and boxes (the thesis' 0.2 m spheres are what they keep from each other); margin 0: the thesis
# plan passes 2.4 cm outside the spheres, so a larger margin would refuse it.
name: aviary_4_1b
localisation: mocap
arena: {lo: [0, 0, 0], hi: [1.8, 1.8, 2.0]}
obstacles:
  - {lo: [0.75, 0.0, 0.0], hi: [1.25, 1.3, 2.0]}
roadmap: {mapR: aviary_4_1b.mapR, z: 1.0}
limits: {vmax: 0.5, amax: 1.0}
defaults: {speed: 0.2, body: {radius: 0.2}, obstacle_radius: 0.15, margin: 0.0}
agents:
  - {name: "1", start: 0, goal: 7, uri: "radio://0/80/2M/E7E7E7E701"}
  - {name: "2", start: 1, goal: 6, uri: "radio://0/80/2M/E7E7E7E702"}
