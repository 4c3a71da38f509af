name: ucm-spiral-curved-7.3
description: |
  Paper Sec. 7.3, curved tool (hexapod experiment): a shaft of 60 mm then an arc of radius
  16 mm over 40 deg, UCM with d_min 0.5, d_max 0.75, d_cri 1.0 mm, the same spiral rotated
  by 90 deg about z, 35 mm below the incision. lambda 0.5, v_tis 2 mm/s, beta -3, Te 0.01 s.
  The paper: a larger lambda "generates poses not reachable" on the hexapod.
robot: spacefab
controller: paper
Te_s: 0.01
max_time_s: 90
tool: {type: arc, shaft_length_mm: 60, radius_mm: 16, arc_angle_deg: 40, diameter_mm: 1.0}
incision: {centre_mm: [0, 0, 0], normal: [0, 0, -1], mode: ucm, d_min_mm: 0.5, d_max_mm: 0.75, d_cri_mm: 1.0}
path: {type: spiral, start_mm: [0, 0, -35], r_max_mm: 2.0, turns: 3, rotation_deg: 90}
start: {phase: inside}
gains: {lambda: 0.5, gamma: 1, v_tis_mm_s: 2, beta: -3}
