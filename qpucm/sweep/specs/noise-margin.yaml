name: noise-margin
description: |
  The QP's safety margin under d_max against camera noise (issue 7), on the hexapod's
  straight-tool spiral (d_max 0.75 mm, Te 50 ms): a 20 Hz camera with Gaussian position
  noise, 10 seeds of its noise stream per cell. `variant: default` keeps the QP's
  second-order corrections (they predict the next pose from the encoders);
  `corrections=0` lets the constraint see the camera only. With the current controller the
  two variants measure nearly the same (the table of issue 7, made with an older controller
  by a one-off script, had the default variant far better; that script, rerun on today's
  code, gives the figures of this sweep).
scenario: ucm-spiral-straight-7.3
controller: qp
set: {sensing.rate_hz: 20}
axes:
  sensing.noise_position_mm: [0.05, 0.1]
  variant:
    cases:
      default: {}
      corrections=0: {qp.corrections: 0}
  qp.margin_mm: [0, 0.05, 0.1, 0.15, 0.2]
  seed: {range: [0, 10]}
combine: grid
report:
  title: "UCM under camera noise: margin vs noise vs violations"
  x: qp.margin_mm
  group: sensing.noise_position_mm
  metrics: [inside.ucm_violations, inside.lateral_mm.max, inside.pf_error_mm.mean]
