# Ten interchangeable Crazyflies (downwash ellipsoid 0.12 x 0.12 x 0.30 m, obstacle radius 0.12 m, 3 cm margin)
# from two rows of pads into a two-layer formation: five at z = 1.2 m and five at z = 2.0 m, above the far side.
# The team's goals go to whichever drone suits them (`teams:`): SMT-CBS^R plans makespan-optimally over all
# assignments, prioritized planning assigns first (bottleneck assignment on shortest-path durations). Listed in
# member order the goals would send the front row (farther away) to the upper layer: with fixed goals that takes
# longer than letting the front row take the lower layer.
# Roadmap: a 3D lattice, spacing 0.4 m, 26-connectivity, lines at 0.4 ... 2.8 m (z 0.4 ... 2.0 m).
name: team_formation_10
localisation: mocap
arena: {lo: [0, 0, 0], hi: [3.2, 3.2, 2.4]}
roadmap:
  lattice: {spacing: 0.4, connectivity: 26, inset: 0.4}
limits: {vmax: 1.0, amax: 2.0}
defaults: {speed: 0.5, body: crazyflie, obstacle_radius: 0.12, margin: 0.03}
teams:
  formation:
    goals: [[0.8, 2.4, 2.0], [1.2, 2.4, 2.0], [1.6, 2.4, 2.0], [2.0, 2.4, 2.0], [2.4, 2.4, 2.0],
            [0.8, 2.4, 1.2], [1.2, 2.4, 1.2], [1.6, 2.4, 1.2], [2.0, 2.4, 1.2], [2.4, 2.4, 1.2]]
agents:
  - {name: cf1, start: [0.8, 0.4, 0.4], pad: [0.8, 0.4], team: formation, uri: "radio://0/80/2M/E7E7E7E701"}
  - {name: cf2, start: [1.2, 0.4, 0.4], pad: [1.2, 0.4], team: formation, uri: "radio://0/80/2M/E7E7E7E702"}
  - {name: cf3, start: [1.6, 0.4, 0.4], pad: [1.6, 0.4], team: formation, uri: "radio://0/80/2M/E7E7E7E703"}
  - {name: cf4, start: [2.0, 0.4, 0.4], pad: [2.0, 0.4], team: formation, uri: "radio://0/80/2M/E7E7E7E704"}
  - {name: cf5, start: [2.4, 0.4, 0.4], pad: [2.4, 0.4], team: formation, uri: "radio://0/80/2M/E7E7E7E705"}
  - {name: cf6, start: [0.8, 0.8, 0.4], pad: [0.8, 0.8], team: formation, uri: "radio://0/80/2M/E7E7E7E706"}
  - {name: cf7, start: [1.2, 0.8, 0.4], pad: [1.2, 0.8], team: formation, uri: "radio://0/80/2M/E7E7E7E707"}
  - {name: cf8, start: [1.6, 0.8, 0.4], pad: [1.6, 0.8], team: formation, uri: "radio://0/80/2M/E7E7E7E708"}
  - {name: cf9, start: [2.0, 0.8, 0.4], pad: [2.0, 0.8], team: formation, uri: "radio://0/80/2M/E7E7E7E709"}
  - {name: cf10, start: [2.4, 0.8, 0.4], pad: [2.4, 0.8], team: formation, uri: "radio://0/80/2M/E7E7E7E70A"}
