"""Several instruments in one scenario: each a robot with its tool through its own incision,
steered by one QP over every joint (:mod:`qpucm.instruments.coupled`) with the tool-to-tool
and tool-to-anatomy distances as hard inequalities, or by the baselines (a blind QP per
instrument, the paper's controller per instrument), and graded by one monitor of every
clearance (:mod:`qpucm.instruments.run`). The scenarios are read by
:mod:`qpucm.scenarios.instruments`.

Example::

    from qpucm.scenarios.instruments import load_multi_scenario
    from qpucm.instruments.run import run_instruments

    rec = run_instruments(load_multi_scenario("bimanual-curved"))
    print(rec.clearance_mm())        # {"left~right": {"min": ..., "median": ...}, ...}
"""
