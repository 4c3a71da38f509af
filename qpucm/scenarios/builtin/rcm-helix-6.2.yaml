name: rcm-helix-6.2
description: |
  Paper Sec. 6.2 / Table II: a straight (driller) tool under RCM follows a 13 mm insertion
  line along the incision axis, then a helix (radius 1.5 mm, pitch 1 mm, 3 turns; the paper
  gives no helix dimensions: ours are a reconstruction of Fig. 13(a)).
  v_tis 2 mm/s, beta -3, Te 0.01 s; the paper sweeps lambda over 0.1, 1, 10.
robot: ideal
controller: paper
Te_s: 0.01
max_time_s: 60
tool: {type: straight, length_mm: 50, diameter_mm: 0.5}
incision: {centre_mm: [0, 0, 0], normal: [0, 0, -1], mode: rcm}
path: {type: helix, entry_mm: 13, radius_mm: 1.5, pitch_mm: 1.0, turns: 3}
start: {phase: inside}
gains: {lambda: 1, gamma: 1, v_tis_mm_s: 2, beta: -3}
