"""The QP's runs and the stress variants of ``qpucm compare``.

Stress variants are where a soft spring has no guarantee and a hard inequality should show
its worth: faster tips, a narrower hole, a slower loop, a camera, the printed hierarchy.
"""

from __future__ import annotations

from qpucm.report.compare import LAMBDAS, Job

UCM_FORMS = ("polyhedral", "damper", "soc")


def stress_variants(name: str) -> list[tuple[str, tuple[str, ...]]]:
    """(variant name, overrides) for the scenario ``name`` (built-in)."""
    from qpucm.scenarios import load_scenario

    sc = load_scenario(name)
    v = sc.gains.v_tis * 1e3
    out: list[tuple[str, tuple[str, ...]]] = [
        ("v_tis x2", (f"gains.v_tis_mm_s={2 * v:g}",)),
        ("v_tis x4", (f"gains.v_tis_mm_s={4 * v:g}",)),
        ("Te 0.05 s", ("Te_s=0.05",)),
    ]
    inc = sc.incision
    if inc.mode == "ucm":
        d = [1e3 * inc.d_min / 2, 1e3 * inc.d_max / 2, 1e3 * inc.d_cri / 2]
        out.append(
            (
                "d_max / 2",
                (
                    f"incision.d_min_mm={d[0]:g}",
                    f"incision.d_max_mm={d[1]:g}",
                    f"incision.d_cri_mm={d[2]:g}",
                ),
            )
        )
    if _has_camera():
        out.append(("camera 20 Hz", (CAMERA,)))
    return out


#: The reliability issue's camera: 20 Hz, 0.05 mm position noise (sigma).
CAMERA = "sensing={rate_hz: 20, noise_position_mm: 0.05}"
#: The QP's safety margin under that camera: 3 sigma (benchmarks/results/noise_margin.md).
CAMERA_MARGIN = "qp.margin_mm=0.15"


def _qp_overrides(overrides: tuple[str, ...]) -> tuple[str, ...]:
    """A QP keeps a margin under d_max when it sees the pose through the noisy camera."""
    return (*overrides, CAMERA_MARGIN) if CAMERA in overrides else overrides


def _has_camera() -> bool:
    try:
        import qpucm.sensing  # noqa: F401
    except ImportError:
        return False
    return True


def extra_jobs(names: list[str], quick: bool) -> list[Job]:
    """The QP (weighted, lexicographic, each UCM form) and the stress variants."""
    from qpucm.scenarios import load_scenario

    jobs: list[Job] = []
    for name in names:
        sc = load_scenario(name)
        own = sc.gains.lam
        lams = [1.0] if quick else sorted(set(LAMBDAS) | {own})
        jobs += [Job(name, "qp", "qp", lam) for lam in lams]
        jobs.append(Job(name, "qp lexicographic", "qp", own, ("qp.hierarchy=lexicographic",)))
        if sc.incision.mode == "ucm":
            for form in UCM_FORMS[1:]:
                jobs += [
                    Job(name, f"qp {form}", "qp", lam, (f"qp.ucm_form={form}",)) for lam in lams
                ]
        if sc.path is None:
            continue
        for variant, overrides in stress_variants(name)[: 2 if quick else None]:
            jobs.append(Job(name, "paper", "paper", own, overrides, variant))
            qp_over = _qp_overrides(overrides)
            jobs.append(Job(name, "qp", "qp", own, qp_over, variant))
            if sc.incision.mode == "ucm" and not quick:
                jobs.append(Job(name, "qp soc", "qp", own, (*qp_over, "qp.ucm_form=soc"), variant))
        if not quick:
            jobs.append(
                Job(name, "paper printed", "paper", own, ("paper.priority=printed",), "printed")
            )
    return jobs
