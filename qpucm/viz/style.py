"""Colours and relative sizes of the meshcat scene (:mod:`qpucm.viz.scene`)."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class Style:
    """Colours (0xRRGGBB) and relative sizes of the scene.

    The tool (blue), the wall (orange) and the path (magenta) have distinct hues; the rings
    and the region collars reuse the error plots' band colours (green, yellow, orange, red).
    Sizes are fractions of the tool diameter unless said otherwise. ``robot_opacity`` below 1
    makes the robot's bodies see-through (the replay's task view uses 0.3).
    """

    tool: int = 0x1E50FF
    holder: int = 0x60646C
    wall: int = 0xFF8800
    wall_opacity: float = 0.6
    path: int = 0xE000E0
    trace: int = 0x202020
    ring_d_min: int = 0x2ECC40
    ring_d_max: int = 0xFFC800
    ring_d_cri: int = 0xE00000
    robot: int = 0x9AA0A8
    robot_dark: int = 0x50545C
    robot_opacity: float = 1.0
    background: int = 0xFFFFFF
    regions: dict[str, int] = field(
        default_factory=lambda: {
            "free": 0x2ECC40,
            "safe": 0xFFC800,
            "critical": 0xFF6A00,
            "dangerous": 0xC00000,
            "rcm": 0x2ECC40,
            "outside": 0x9E9E9E,
        }
    )
    path_radius: float = 0.08
    trace_radius: float = 0.14
    ring_radius: float = 0.04
    collar_radius: float = 0.68
    wall_thickness: float = 0.25
