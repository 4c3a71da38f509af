name: ucm-spiral-straight-7.3
description: |
  Paper Sec. 7.3, straight tool (hexapod experiment): UCM with d_min 0.5, d_max 0.75,
  d_cri 1.0 mm, the spiral of Sec. 7.2 (maximum radius 2 mm) 35 mm below the incision.
  lambda 0.8, v_tis 2 mm/s, beta -4, Te 0.05 s.
robot: spacefab
controller: paper
Te_s: 0.05
max_time_s: 90
tool: {type: straight, length_mm: 70, diameter_mm: 0.5}
incision: {centre_mm: [0, 0, 0], normal: [0, 0, -1], mode: ucm, d_min_mm: 0.5, d_max_mm: 0.75, d_cri_mm: 1.0}
path: {type: spiral, start_mm: [0, 0, -35], r_max_mm: 2.0, turns: 3}
start: {phase: inside}
gains: {lambda: 0.8, gamma: 1, v_tis_mm_s: 2, beta: -4}
