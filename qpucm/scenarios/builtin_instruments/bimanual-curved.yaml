name: bimanual-curved
description: |
  Issue 27: two curved tools (a 40 mm shaft then an arc of radius 16 mm
  over 60 deg, 1 mm across, ideal robots) through two UCM ports 10 mm apart (d_max 1.25 mm).
  Their tips, 12 and 13 mm deep, follow mirrored arcs of radius 5 mm (120 deg, 10.5 mm)
  that cross in plan at (0, -3) and (0, 3) mm, both at the same instants: blind to each
  other, the tools collide.
controller: qp
Te_s: 0.01
max_time_s: 20
gains: {lambda: 1, gamma: 1, v_tis_mm_s: 2, beta: -3}
qp: {coupling: coupled}
clearance: {tools_mm: 0.5, eta_per_s: 5}
instruments:
  - name: left
    robot: ideal
    tool: &curved {type: arc, shaft_length_mm: 40, radius_mm: 16, arc_angle_deg: 60, diameter_mm: 1.0}
    incision: {centre_mm: [-5, 0, 0], normal: [0, 0, -1], mode: ucm, d_min_mm: 1.0, d_max_mm: 1.25, d_cri_mm: 1.5}
    path: {type: helix, start_mm: [-1.5, -4.330127, -12], radius_mm: 5, pitch_mm: 0, turns: 0.333333, axis: [0, 0, 1], rotation_deg: -60}
    start: {phase: inside}
  - name: right
    robot: ideal
    tool: *curved
    incision: {centre_mm: [5, 0, 0], normal: [0, 0, -1], mode: ucm, d_min_mm: 1.0, d_max_mm: 1.25, d_cri_mm: 1.5}
    path: {type: helix, start_mm: [1.5, -4.330127, -13], radius_mm: 5, pitch_mm: 0, turns: 0.333333, axis: [0, 0, 1], rotation_deg: -120, handedness: left}
    start: {phase: inside}
