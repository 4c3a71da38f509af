name: ucm-canal
description: |
  Issue 11: a canal (an ear canal, a nostril). The curved tool of Sec. 6.3 (shaft 40 mm, arc
  of radius 16 mm over 60 deg) passes the skin (UCM, d_max 1.25 mm) and a canal bent along
  the tool's own arc: 4 stations of radius 1.2 mm, 2.5 mm of arc apart, on the tool's body at
  the start pose (the tip 11.5 mm below the skin). The tip then advances 3 mm along the
  continuation of the arc while drifting 1.5 mm sideways (x): reachable (a tilt that keeps
  every station and the skin within 1 mm exists), but not by a translation, which would push
  the tool into the canal's wall. The paper's controller has no equivalent of the canal.
robot: ideal
controller: qp
Te_s: 0.01
max_time_s: 60
tool: {type: arc, shaft_length_mm: 40, radius_mm: 16, arc_angle_deg: 60, diameter_mm: 1.0}
incision: {centre_mm: [0, 0, 0], normal: [0, 0, -1], mode: ucm, d_min_mm: 1.0, d_max_mm: 1.25, d_cri_mm: 1.5}
path:
  type: polyline
  points_mm:
    - [0.0, 0.0, -11.5]
    - [0.25, 0.1869, -11.9637]
    - [0.5, 0.3883, -12.4214]
    - [0.75, 0.6038, -12.8725]
    - [1.0, 0.8334, -13.3167]
    - [1.25, 1.0767, -13.7535]
    - [1.5, 1.3335, -14.1824]
start: {phase: inside}
gains: {lambda: 1, gamma: 1, v_tis_mm_s: 2, beta: -3}
constraints:
  - type: canal
    name: canal
    stations_mm: [[0.0, -0.7129, -2.3935], [0.0, -1.0446, -4.8689], [0.0, -0.9871, -7.3657], [0.0, -0.5418, -9.8231]]
    radii_mm: [1.2, 1.2, 1.2, 1.2]
