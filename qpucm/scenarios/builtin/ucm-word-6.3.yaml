name: ucm-word-6.3
description: |
  Paper Sec. 6.3 / Table III: a curved tool (straight shaft 40 mm, then an arc of radius
  16 mm over 60 deg) under UCM (d_min 1, d_max 1.25, d_cri 1.5 mm) follows a 13 mm
  insertion line and then the word "μRoCS" (2.5 mm letters) in the plane 13 mm deep. The
  word's polyline letters are our reconstruction of Fig. 14(a); the tool's shaft length and
  arc angle are not given in Sec. 6.3 (radius from Sec. 7). v_tis 2 mm/s, beta -3, Te 0.01 s.
robot: ideal
controller: paper
Te_s: 0.01
max_time_s: 120
tool: {type: arc, shaft_length_mm: 40, radius_mm: 16, arc_angle_deg: 60, diameter_mm: 1.0}
incision: {centre_mm: [0, 0, 0], normal: [0, 0, -1], mode: ucm, d_min_mm: 1.0, d_max_mm: 1.25, d_cri_mm: 1.5}
path: {type: word, entry_mm: 13, height_mm: 2.5}
start: {phase: inside}
gains: {lambda: 1, gamma: 1, v_tis_mm_s: 2, beta: -3}
