"""Issue 25 item 1, the walls beyond the main incision: a port, a canal and a cone of
directions take their rows, margins and corrections from one set of kernels for every tool.

A straight or an arc tool runs the kernels' pose functions (the compiled step's plug-in); a
spline tool, whose closest point is its own Python code, runs the same kernels' snapshot
functions on the snapshots its closest point gives (``SnapshotStations``, ``SnapshotCone``).
Here:

* on a straight and an arc tool, the snapshot form (forced) gives the kernel form's rows,
  laterals, angles and corrections exactly (==): the pose functions are the snapshot ones on
  the kernels' snapshot;
* on a spline tool, a fault planted in a snapshot kernel reaches the object's rows: there is
  no other formula for them. Their finite differences are checked in
  ``tests/test_extra_constraints.py``, on all three tools.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_extra_constraints import offset_pose, state
from test_single_source import SHIFT, _planted
from test_tasks import twists

from qpucm.constraints.canal import Canal
from qpucm.constraints.cone import DirectionCone, SnapshotCone
from qpucm.constraints.port import UCMPort
from qpucm.constraints.stations import SnapshotStations
from qpucm.kernels import direction_cone as kcone
from qpucm.kernels import ports as kports

DT = 0.01


def walls(incision):
    """A port at the incision, a canal of three stations around it and a cone there."""
    centre, normal = incision.centre, incision.normal
    canal = Canal(
        np.array([centre + k * 4e-3 * normal for k in (-1, 0, 1)]),
        np.array([1.6e-3, 1.25e-3, 1.9e-3]),
        name="canal",
        facets=8,
    )
    return {
        "port": UCMPort.at(centre, normal, incision.d_max, "port", 12),
        "canal": canal,
        "cone": DirectionCone(incision, math.radians(25.0), facets=10),
    }


def force_snapshot_form(wall, tool) -> None:
    """Make ``wall`` take its snapshot form for ``tool``, as it does for a spline tool."""
    if isinstance(wall, DirectionCone):
        wall._snapshot_forms[id(tool)] = (tool, SnapshotCone(wall, tool))
    elif isinstance(wall, Canal):
        incisions = [port.incision for port in wall.ports]
        form = SnapshotStations(wall, tool, incisions, wall._stations(), wall.ports[0].normals, 0)
        wall._snapshot_forms[id(tool)] = (tool, form)
    else:
        form = SnapshotStations(wall, tool, [wall.incision], wall._station(), wall.normals, 0)
        wall._snapshot_forms[id(tool)] = (tool, form)
    wall._forms[id(tool)] = (tool, None)  # no kernel form: the wall takes the snapshot one


@pytest.mark.parametrize("name,s", [("straight", 0.030), ("arc", 0.047)])
@pytest.mark.parametrize("kind", ["port", "canal", "cone"])
def test_the_snapshot_form_is_the_kernel_form_on_the_kernels_snapshot(
    tools, incision, name, s, kind
):
    tool = tools[name]
    pose = offset_pose(tool, s, 0.7e-3, incision)
    x = twists(16, 1)[0] * 0.5
    now, after = state(tool, pose), state(tool, pose.moved(x, DT))
    got = {}
    for form in ("kernel", "snapshot"):
        wall = walls(incision)[kind]
        if form == "snapshot":
            force_snapshot_form(wall, tool)
        rows = wall.rows(now)
        got[form] = (
            rows.M,
            rows.v,
            wall.corrected(rows, now, x, after).v,
            wall.margin(now),
            wall.margin(after),
            wall.precondition(now),
        )
    kernel, snap = got["kernel"], got["snapshot"]
    for a, b in zip(kernel[:3], snap[:3], strict=True):
        assert np.array_equal(a, b)
    assert kernel[3:] == snap[3:]


@pytest.mark.parametrize(
    "kind,module,name,v_arg",
    [
        ("port", kports, "station_rows", 5),
        ("canal", kports, "station_rows", 5),
        ("cone", kcone, "rows_at", 6),
    ],
)
def test_a_spline_tools_wall_rows_are_the_kernels(
    monkeypatch, tools, incision, kind, module, name, v_arg
):
    tool = tools["spline"]
    st = state(tool, offset_pose(tool, 0.050, 0.7e-3, incision))
    wall = walls(incision)[kind]
    before = wall.rows(st).v.copy()
    _planted(monkeypatch, module, name, v_arg)
    assert np.array_equal(wall.rows(st).v, before + SHIFT)
