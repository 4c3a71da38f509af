name: rcm-spiral-7.2
description: |
  Paper Sec. 7.2 (hexapod experiment): a straight tool under RCM follows a horizontal spiral
  (maximum radius 2 mm, 3 turns) with its tip 35 mm below the incision. The paper gives no
  depth; at 35 mm the pivot (2/35 rad, 3.3 deg) and the strokes it needs stay inside the
  SF-3000 BS model's range (at 25 mm the curved-tool run needs 170% of an X stroke). The run starts
  inside, at the spiral's centre. lambda 0.8, gamma 1, v_tis 4 mm/s, beta -8, Te 0.05 s.
robot: spacefab
controller: paper
Te_s: 0.05
max_time_s: 60
tool: {type: straight, length_mm: 70, diameter_mm: 2.4}
incision: {centre_mm: [0, 0, 0], normal: [0, 0, -1], mode: rcm}
path: {type: spiral, start_mm: [0, 0, -35], r_max_mm: 2.0, turns: 3}
start: {phase: inside}
gains: {lambda: 0.8, gamma: 1, v_tis_mm_s: 4, beta: -8}
