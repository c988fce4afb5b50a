"""Pure geometry of the 3D view: where the tool, the surface and the arrows are (numpy only).

World frame: x along the path from PSTART (0) to PFINISH (304.8 mm), y across the
weld, z up; the nominal surface is z = 0. Tool z points into the work (world -z),
and the disk is held at the contact angle (21.5 degrees, section 4) by a rotation
about world y. Scene units are metres (mm / 1000). Displacements along tool z
(the correction, the disturbance, the deflection) are millimetres on a 300 mm
workpiece, so they are drawn with a vertical exaggeration (default 10x) that the
view states.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

CONTACT_ANGLE_DEG = 21.5
WORKPIECE_LENGTH_MM = 304.8
MM = 1e-3


def quat_about_y(angle_rad: float) -> tuple[float, float, float, float]:
    """Unit quaternion (w, x, y, z) for a rotation about +y."""
    return (math.cos(angle_rad / 2), 0.0, math.sin(angle_rad / 2), 0.0)


def quat_mul(q1, q2):
    w1, x1, y1, z1 = q1
    w2, x2, y2, z2 = q2
    return (
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    )


TOOL_DOWN = (0.0, 1.0, 0.0, 0.0)
"""Rotation taking local +z to world -z (180 degrees about x)."""


@dataclass(frozen=True)
class ToolPose:
    """Pose of the tool for one sample, in scene units (m)."""

    contact: tuple[float, float, float]
    """The disk's contact point (edge) on the path."""
    flange_wxyz: tuple[float, float, float, float]
    surface_z: float
    """Actual surface height under the contact point."""
    in_contact: bool
    force_arrow_length: float
    reference_arrow_length: float
    correction_length: float


def tool_pose(
    s_mm: float,
    position_mm: float,
    d_mm: float,
    force_n: float,
    reference_n: float,
    correction_mm: float,
    *,
    exaggeration: float = 10.0,
    newtons_per_metre: float = 400.0,
    contact_angle_deg: float = CONTACT_ANGLE_DEG,
) -> ToolPose:
    """Where to draw everything for one sample.

    Args:
        s_mm: Path position, mm from PSTART.
        position_mm: Actual tool-z position, mm (+ = into the work).
        d_mm: Disturbance, mm (+ = the surface lies farther away).
        force_n: Measured force, N.
        reference_n: Desired force, N.
        correction_mm: Correction just sent, mm.
        exaggeration: Vertical scale factor for tool-z displacements.
        newtons_per_metre: Arrow scale: 400 N/m draws 40 N as 10 cm.
    """
    x = s_mm * MM
    z_tool = -position_mm * MM * exaggeration
    z_surface = -d_mm * MM * exaggeration
    tilt = quat_about_y(math.radians(contact_angle_deg))
    f = force_n if math.isfinite(force_n) else 0.0
    r = reference_n if math.isfinite(reference_n) else 0.0
    c = correction_mm if math.isfinite(correction_mm) else 0.0
    return ToolPose(
        contact=(x, 0.0, max(z_tool, z_surface) if f > 0 else z_tool),
        flange_wxyz=quat_mul(tilt, TOOL_DOWN),
        surface_z=z_surface,
        in_contact=f > 0.0,
        force_arrow_length=max(0.0, f) / newtons_per_metre,
        reference_arrow_length=max(0.0, r) / newtons_per_metre,
        correction_length=c * MM * exaggeration,
    )


def contour_points(s_mm: np.ndarray, d_mm: np.ndarray, exaggeration: float = 10.0, y: float = 0.0) -> np.ndarray:
    """Line segments (M-1, 2, 3) through the surface points (s, y, -d), scene units."""
    s = np.asarray(s_mm, dtype=float) * MM
    z = -np.asarray(d_mm, dtype=float) * MM * exaggeration
    pts = np.stack([s, np.full_like(s, y), z], axis=-1)
    return np.stack([pts[:-1], pts[1:]], axis=1)


def cylinder_mesh(radius: float, height: float, segments: int = 32) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and faces of a closed cylinder along local +z from 0 to height (scene units)."""
    ang = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    ring = np.stack([radius * np.cos(ang), radius * np.sin(ang)], axis=-1)
    bottom = np.column_stack([ring, np.zeros(segments)])
    top = np.column_stack([ring, np.full(segments, height)])
    verts = np.vstack([bottom, top, [[0, 0, 0], [0, 0, height]]])
    cb, ct = 2 * segments, 2 * segments + 1
    faces = []
    for i in range(segments):
        j = (i + 1) % segments
        faces += [[i, j, segments + j], [i, segments + j, segments + i], [cb, j, i], [ct, segments + i, segments + j]]
    return verts.astype(np.float32), np.asarray(faces, dtype=np.uint32)
