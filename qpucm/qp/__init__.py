"""The QP core: build a problem from tasks and constraints at a state, and solve it.

* :func:`build_qp` is pure: ``build_qp(state, tasks, constraints) -> QPBuild``, inspectable
  and printable.
* :func:`solve` is the one-call form: ``solve(state, tasks, constraints, dt, solver=...)``.
* :mod:`qpucm.qp.solve` has the weighted and lexicographic solves,
  :mod:`qpucm.qp.assemble` the stacking and slack, :mod:`qpucm.qp.corrections` the
  second-order corrections.
"""

from qpucm.qp.builder import BuildOptions, ConstraintRows, QPBuild, build_qp
from qpucm.qp.solve import Solved, solve

__all__ = ["BuildOptions", "ConstraintRows", "QPBuild", "Solved", "build_qp", "solve"]
