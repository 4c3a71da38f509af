"""The QP core: build a problem from tasks and constraints at a state, and solve it.

* :func:`build_qp` is pure: ``build_qp(state, tasks, constraints) -> QPBuild``, inspectable
  and printable.
* :func:`solve` is the one-call form: ``solve(state, tasks, constraints, dt, solver=...)``.
* :mod:`qpucm.qp.weighted` and :mod:`qpucm.qp.lexicographic` solve the two hierarchies,
  :mod:`qpucm.qp.assemble` stacks the rows, :mod:`qpucm.qp.slack` adds slack variables,
  :mod:`qpucm.qp.corrections` the second-order corrections of the rows.
"""

from qpucm.qp.builder import BuildOptions, ConstraintRows, QPBuild, build_qp
from qpucm.qp.solve import solve
from qpucm.qp.solved import Solved

__all__ = ["BuildOptions", "ConstraintRows", "QPBuild", "Solved", "build_qp", "solve"]
