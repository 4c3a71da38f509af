name: ur5-ucm-word-6.3
description: |
  ucm-word-6.3 (paper Sec. 6.3) held by a UR5 from example-robot-data: a curved tool (shaft
  40 mm, arc of radius 16 mm over 60 deg) under UCM (d_min 1, d_max 1.25, d_cri 1.5 mm)
  writes the word "μRoCS" 13 mm deep. Same robot declaration as ur5-rcm-helix-6.2.yaml.
robot:
  type: pinocchio
  model: ur5
  frame: tool0
  home_deg: [0, -90, 90, -90, -90, 0]
controller: qp
Te_s: 0.01
max_time_s: 120
tool: {type: arc, shaft_length_mm: 40, radius_mm: 16, arc_angle_deg: 60, diameter_mm: 1.0}
incision: {centre_mm: [0, 0, 0], normal: [0, 0, -1], mode: ucm, d_min_mm: 1.0, d_max_mm: 1.25, d_cri_mm: 1.5}
path: {type: word, entry_mm: 13, height_mm: 2.5}
start: {phase: inside}
gains: {lambda: 1, gamma: 1, v_tis_mm_s: 2, beta: -3}
