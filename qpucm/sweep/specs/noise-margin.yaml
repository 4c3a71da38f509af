name: noise-margin
description: |
  The QP's safety margin `qp.margin_mm` under d_max against camera noise, on the hexapod's
  straight-tool spiral (`ucm-spiral-straight-7.3`: d_max 0.75 mm, Te 50 ms): a 20 Hz camera
  with Gaussian position noise of 0.05 or 0.1 mm per axis, 10 seeds of its noise stream per
  cell. Breaches are measured on the true pose; a run stops at the first one ("robot
  stopped: UCM breached"), so `path done` (the mean fraction of the path done) tells how
  far a margin lets the tool go.
scenario: ucm-spiral-straight-7.3
controller: qp
set: {sensing.rate_hz: 20}
axes:
  sensing.noise_position_mm: [0.05, 0.1]
  qp.margin_mm: [0, 0.05, 0.1, 0.15, 0.2]
  seed: {range: [0, 10]}
combine: grid
report:
  title: "UCM under camera noise: margin vs noise vs breaches"
  x: qp.margin_mm
  group: sensing.noise_position_mm
  metrics: [breaches.total, inside.lateral_mm.max, inside.pf_error_mm.mean]
