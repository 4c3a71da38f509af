name: outside-6.1
description: |
  Paper Sec. 6.1: the outside phase alone. A straight tool starts above and beside the
  incision, misaligned, and must align with it (lambda) and bring its tip onto the incision
  centre (gamma). The paper gives no start pose; ours (tip 6, 4, 8 mm from the centre,
  tilted 8 deg) is a plausible reconstruction of its Fig. 12(a).
robot: ideal
controller: paper
Te_s: 0.01
max_time_s: 150
tool: {type: straight, length_mm: 50, diameter_mm: 0.5}
incision: {centre_mm: [0, 0, 0], normal: [0, 0, -1], mode: rcm}
path: null
start: {phase: outside, tip_offset_mm: [6, 4, 8], tilt_deg: [8, -5, 0]}
gains: {lambda: 1, gamma: 1, v_tis_mm_s: 2, beta: -3, approach_tolerance_mm: 0.01}
