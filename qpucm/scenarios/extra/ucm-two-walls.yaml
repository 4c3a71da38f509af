name: ucm-two-walls
description: |
  Issue 11: a second wall. A straight tool passes the skin (the scenario's incision, UCM
  d_max 1.25 mm at z = 0) and an inner membrane (a second UCM port, d_max 1.5 mm at
  z = -8 mm), two instances of the same constraint. Its tip follows a spiral of radius up to
  3 mm, 13 mm below the skin: pivoting about the skin would move the tool 8 / 13 * 3 = 1.85 mm
  off the membrane's centre, so at the widest turns the tool must also shift in the skin
  (about 0.9 mm) to keep within the membrane. The paper's controller handles one incision.
robot: ideal
controller: qp
Te_s: 0.01
max_time_s: 90
tool: {type: straight, length_mm: 50, diameter_mm: 0.5}
incision: {centre_mm: [0, 0, 0], normal: [0, 0, -1], mode: ucm, d_min_mm: 1.0, d_max_mm: 1.25, d_cri_mm: 1.5}
path: {type: spiral, start_mm: [0, 0, -13], r_max_mm: 3.0, turns: 3}
start: {phase: inside}
gains: {lambda: 1, gamma: 1, v_tis_mm_s: 2, beta: -3}
constraints:
  - {type: port, name: membrane, centre_mm: [0, 0, -8], normal: [0, 0, -1], d_max_mm: 1.5}
