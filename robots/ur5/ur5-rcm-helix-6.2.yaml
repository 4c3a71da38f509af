name: ur5-rcm-helix-6.2
description: |
  rcm-helix-6.2 (paper Sec. 6.2) held by a UR5 from example-robot-data instead of the ideal
  robot: a straight tool under RCM follows a 13 mm insertion line, then a helix (radius
  1.5 mm, pitch 1 mm, 3 turns). The tool sticks out of tool0 along its +z axis (the default
  mount); the home configuration points it down, and the base is placed so that R_e sits at
  the scenario's home pose there.
robot:
  type: pinocchio
  model: ur5                          # ur_description/urdf/ur5_robot.urdf
  frame: tool0
  home_deg: [0, -90, 90, -90, -90, 0] # elbow up, wrist down: well away from the singularities
controller: qp
Te_s: 0.01
max_time_s: 60
tool: {type: straight, length_mm: 50, diameter_mm: 0.5}
incision: {centre_mm: [0, 0, 0], normal: [0, 0, -1], mode: rcm}
path: {type: helix, entry_mm: 13, radius_mm: 1.5, pitch_mm: 1.0, turns: 3}
start: {phase: inside}
gains: {lambda: 1, gamma: 1, v_tis_mm_s: 2, beta: -3}
