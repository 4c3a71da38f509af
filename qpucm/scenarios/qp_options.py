"""The ``qp:`` section of a scenario, read into :class:`qpucm.controllers.qp.QPOptions`.

Configuration lives here, in the scenarios layer; the controller only takes the options.
Ranges (in the key's unit) are engineering bounds beyond which a value is surely a typo:

=========================  ===============  ============================================
key                        range            meaning
=========================  ===============  ============================================
``solver``                 name             QP backend (``qpucm bench`` lists them)
``ucm_form``               polyhedral ...   form of the UCM inequality
``facets``                 3 .. 64          facets of the polyhedral UCM
``damper_xi``              (0, 10]          velocity damper gain
``margin_mm``              [0, 10] mm       safety margin inside d_max
``hierarchy``              weighted ...     weighted or lexicographic objective
``eps_twist``              (0, 1000]        regulariser weight on the twist
``eps_joint``              (0, 1000]        regulariser weight on joint velocities
``refinements``            -1 .. 20         proximal re-solves (-1: 2 for active-set solvers)
``pivot_weight``           [0, 1e6]         price of lateral velocity at the incision
``stroke_margin_mm``       [0, 100] mm      margin inside the joint strokes
``slack_weight``           (0, 1e12]        price of the slack in ``on_infeasible: slack``
``residual_tolerance_mm``  (0, 1] mm        accepted residual of the equality rows
``corrections``            0 .. 100         second-order corrections per step
``seed_corrections``       true, false      seed them with the extrapolated last errors
``engine``                 auto ...         auto (default), reference or compiled
=========================  ===============  ============================================

The two engines give the same commands, to 1e-8 relative (the lock-step test,
``tests/test_compiled_step.py``).
"""

from __future__ import annotations

from typing import Any

from qpucm.constraints.ucm import UCM_FORMS
from qpucm.controllers.qp_base import ENGINES, HIERARCHIES, QPOptions
from qpucm.fields import Fields
from qpucm.units import M_PER_MM


def qp_options_from_spec(spec: Any, solver: str | None = None) -> QPOptions:
    """Options from a scenario's ``qp:`` section (mm at the edge); ``solver`` overrides.

    Raises:
        ConfigError: naming the field (``qp.margin_mm``) and its allowed range.
    """
    f = Fields(spec, "qp")
    d = QPOptions()
    opts = QPOptions(
        solver=solver or f.string("solver", ""),
        ucm_form=f.string("ucm_form", d.ucm_form, UCM_FORMS),
        facets=f.integer("facets", d.facets, minimum=3, maximum=64),
        damper_xi=f.number("damper_xi", d.damper_xi, positive=True, maximum=10.0),
        margin=f.number("margin_mm", 0.0, minimum=0.0, maximum=10.0, unit="mm") * M_PER_MM,
        hierarchy=f.string("hierarchy", d.hierarchy, HIERARCHIES),
        feedforward=f.boolean("feedforward", d.feedforward),
        eps_twist=f.number("eps_twist", d.eps_twist, positive=True, maximum=1e3),
        eps_joint=f.number("eps_joint", d.eps_joint, positive=True, maximum=1e3),
        refinements=f.integer("refinements", d.refinements, minimum=-1, maximum=20),
        pivot_weight=f.number("pivot_weight", d.pivot_weight, minimum=0.0, maximum=1e6),
        joint_limits=f.boolean("joint_limits", d.joint_limits),
        stroke_margin=f.number("stroke_margin_mm", 0.0, minimum=0.0, maximum=100.0, unit="mm")
        * M_PER_MM,
        on_infeasible=f.string("on_infeasible", d.on_infeasible, ("stop", "slack")),
        slack_weight=f.number("slack_weight", d.slack_weight, positive=True, maximum=1e12),
        residual_tolerance=f.number(
            "residual_tolerance_mm", 1e-6, positive=True, maximum=1.0, unit="mm"
        ),
        corrections=f.integer("corrections", d.corrections, minimum=0, maximum=100),
        seed_corrections=f.boolean("seed_corrections", d.seed_corrections),
        engine=f.string("engine", d.engine, ENGINES),
    )
    f.done()
    return opts
