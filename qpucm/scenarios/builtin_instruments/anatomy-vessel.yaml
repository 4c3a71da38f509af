name: anatomy-vessel
description: |
  Issue 27: one curved tool (the 6.3 tool: a 40 mm shaft then an arc of radius 16 mm over
  60 deg, 1 mm across, ideal robot) through a UCM incision (d_max 1.25 mm). Its tip follows
  a 6 mm line 14 mm deep beside a vessel, a tube 2 mm across bent on a circle of radius
  20 mm, generated in code (20,000 triangles), whose wall pulses outwards by up to 0.3 mm at
  1.2 Hz. On the path, the tool's body would come within 0.2 mm of the vessel at rest and
  touch it at the pulse's peak; the body must keep 0.3 mm away, so the QP steers the tool
  off the path beside the vessel, and the paper's controller, which knows no obstacle, does
  not.
robot: ideal
controller: qp
Te_s: 0.01
max_time_s: 20
tool: {type: arc, shaft_length_mm: 40, radius_mm: 16, arc_angle_deg: 60, diameter_mm: 1.0}
incision: {centre_mm: [0, 0, 0], normal: [0, 0, -1], mode: ucm, d_min_mm: 1.0, d_max_mm: 1.25, d_cri_mm: 1.5}
path: {type: line, start_mm: [-3, 0, -14], direction: [1, 0, 0], length_mm: 6}
start: {phase: inside}
gains: {lambda: 1, gamma: 1, v_tis_mm_s: 2, beta: -3}
obstacles:
  - type: mesh
    name: vessel
    clearance_mm: 0.3
    generate:
      vessel:
        centreline_radius_mm: 20
        radius_mm: 1.0
        arc_angle_deg: 90
        n_around: 100
        n_along: 100
        position_mm: [0, 21.7, -14]
        rotation_deg: [0, 0, -135]
    motion: {type: pulse, mode: radial, amplitude_mm: 0.3, frequency_hz: 1.2}
