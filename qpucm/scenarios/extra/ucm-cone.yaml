name: ucm-cone
description: |
  Issue 11: a cone of directions. A straight tool under UCM (d_max 1.25 mm) follows a spiral
  of radius up to 2 mm in the plane 13 mm below the skin, while its axis at the incision stays
  within 5 deg of the wall's normal. Pivoting about the incision centre would tilt the tool by
  up to atan(2 / 13) = 8.7 deg; within the cone the tool must instead shift inside the hole
  (by 2 - 13 tan 5 deg = 0.86 mm < d_max at the widest point), so both bounds shape the motion.
  The paper's controller has no equivalent of the cone.
robot: ideal
controller: qp
Te_s: 0.01
max_time_s: 90
tool: {type: straight, length_mm: 50, diameter_mm: 0.5}
incision: {centre_mm: [0, 0, 0], normal: [0, 0, -1], mode: ucm, d_min_mm: 1.0, d_max_mm: 1.25, d_cri_mm: 1.5}
path: {type: spiral, start_mm: [0, 0, -13], r_max_mm: 2.0, turns: 3}
start: {phase: inside}
gains: {lambda: 1, gamma: 1, v_tis_mm_s: 2, beta: -3}
constraints:
  - {type: cone, name: cone, alpha_deg: 5, incision: main}
