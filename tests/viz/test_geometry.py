import math

import numpy as np
from numpy.testing import assert_allclose

from grindforce.viz.geometry import MM, contour_points, cylinder_mesh, quat_mul, tool_pose


def rotate(q, v):
    w, x, y, z = q
    qv = (0.0, *v)
    conj = (w, -x, -y, -z)
    return np.array(quat_mul(quat_mul(q, qv), conj)[1:])


def test_tool_axis_points_into_work_at_contact_angle():
    p = tool_pose(10.0, 0.0, 0.0, 5.0, 5.0, 0.0)
    assert_allclose(np.linalg.norm(p.flange_wxyz), 1.0)
    axis = rotate(p.flange_wxyz, (0.0, 0.0, 1.0))
    angle = math.degrees(math.acos(np.dot(axis, (0.0, 0.0, -1.0))))
    assert_allclose(angle, 21.5, atol=1e-9)


def test_pose_follows_path_position_and_exaggerated_correction():
    p = tool_pose(152.4, 2.0, 0.5, 20.0, 25.0, 3.0, exaggeration=10.0, newtons_per_metre=400.0)
    assert_allclose(p.contact[0], 152.4 * MM)
    assert_allclose(p.surface_z, -0.5 * MM * 10)
    # in contact the disk edge is drawn on the actual surface
    assert_allclose(p.contact[2], max(-2.0 * MM * 10, -0.5 * MM * 10))
    assert p.in_contact
    assert_allclose(p.force_arrow_length, 20.0 / 400.0)
    assert_allclose(p.reference_arrow_length, 25.0 / 400.0)
    assert_allclose(p.correction_length, 3.0 * MM * 10)


def test_no_contact_and_non_finite_values_draw_nothing():
    p = tool_pose(0.0, -5.0, 0.0, 0.0, float("nan"), float("nan"))
    assert not p.in_contact
    assert p.force_arrow_length == 0.0 and p.reference_arrow_length == 0.0 and p.correction_length == 0.0


def test_contour_segments_and_cylinder_mesh():
    seg = contour_points(np.array([0.0, 1.0, 2.0]), np.array([0.0, 1.0, 0.0]), exaggeration=1.0)
    assert seg.shape == (2, 2, 3)
    assert_allclose(seg[0, 1], [1.0 * MM, 0.0, -1.0 * MM])
    v, f = cylinder_mesh(0.05, 0.01, segments=16)
    assert v.shape == (34, 3) and f.shape == (64, 3) and f.max() == 33
    assert_allclose(np.hypot(v[:32, 0], v[:32, 1]), 0.05, rtol=1e-6)
