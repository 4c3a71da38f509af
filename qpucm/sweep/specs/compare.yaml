name: compare
description: |
  The core of `qpucm compare` as a queryable table: every built-in scenario, four
  controllers (the paper's null-space scheme with its exact and its printed hierarchy,
  the weighted and the lexicographic QP), lambda 0.1, 1 and 10. The report folder of
  `qpucm compare` (the paper's published columns, the stress variants, the plots) stays
  with that command, which runs on the same Dask engine.
scenario: rcm-helix-6.2
axes:
  scenario: [outside-6.1, rcm-helix-6.2, rcm-spiral-7.2, ucm-word-6.3,
             ucm-spiral-straight-7.3, ucm-spiral-curved-7.3]
  label:
    cases:
      paper: {controller: paper}
      paper printed: {controller: paper, paper.priority: printed}
      qp: {controller: qp}
      qp lexicographic: {controller: qp, qp.hierarchy: lexicographic}
  gains.lambda: [0.1, 1, 10]
report:
  title: "Controllers on the built-in scenarios"
  x: gains.lambda
  group: label
  metrics: [inside.pf_error_mm.mean, inside.lateral_mm.max, breaches.total]
