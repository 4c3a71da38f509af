name: endonasal-2
description: |
  Issue 27: two straight tools (1.5 mm, ideal robots) through two RCM
  ports 8 mm apart at the top of an endonasal workspace, a truncated cone 90 mm long widening
  from 12 mm to 25 mm across (Marinho et al. 2019's size). Each tool keeps to the cone
  through a canal of 4 stations on the cone's axis, of radius the cone's less the tool's.
  The tips, 80 and 84 mm deep, follow straight lines that cross in plan at (1, -1) mm, the
  right one reaching it just after the left one: blind to each other, the tools collide.
controller: qp
Te_s: 0.01
max_time_s: 20
gains: {lambda: 1, gamma: 1, v_tis_mm_s: 2, beta: -3}
qp: {coupling: coupled}
clearance: {tools_mm: 0.5, eta_per_s: 5}
instruments:
  - name: left
    robot: ideal
    tool: {type: straight, length_mm: 120, diameter_mm: 1.5}
    incision: {centre_mm: [-4, 0, 0], normal: [0, 0, -1], mode: rcm}
    path: {type: line, start_mm: [-3, -1, -80], direction: [1, 0, 0], length_mm: 6}
    start: {phase: inside}
    constraints:
      - &cone
        type: canal
        name: cone
        stations_mm: [[0, 0, -10], [0, 0, -30], [0, 0, -50], [0, 0, -70]]
        radii_mm: [6.0, 7.4, 8.9, 10.3]
  - name: right
    robot: ideal
    tool: {type: straight, length_mm: 120, diameter_mm: 1.5}
    incision: {centre_mm: [4, 0, 0], normal: [0, 0, -1], mode: rcm}
    path: {type: line, start_mm: [1, -4, -84], direction: [0, 1, 0], length_mm: 8}
    start: {phase: inside}
    constraints: [*cone]
