"""The BVH reader and its forward kinematics, on files written here with known answers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from glamr_core.bvh import (
    bvh_forward_kinematics,
    end_site_positions,
    euler_to_matrix,
    parse_bvh,
    read_bvh,
)
from glamr_core.errors import InputDataError

# A 3-joint chain: root (6 channels, ZXY), a child with ZYX rotation 10 units up, a grandchild
# with XYZ rotation 5 units along +x of the child, and an End Site 2 units further along +x.
SMALL = """HIERARCHY
ROOT root
{
  OFFSET 1 2 3
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT mid
  {
    OFFSET 0 10 0
    CHANNELS 3 Zrotation Yrotation Xrotation
    JOINT tip
    {
      OFFSET 5 0 0
      CHANNELS 3 Xrotation Yrotation Zrotation
      End Site
      {
        OFFSET 2 0 0
      }
    }
  }
}
MOTION
Frames: 3
Frame Time: 0.0333333
0 0 0 0 0 0 0 0 0 0 0 0
10 20 30 90 0 0 0 0 0 0 0 0
0 0 0 0 0 0 90 0 0 0 90 0
"""


def test_hierarchy_parsed() -> None:
    bvh = parse_bvh(SMALL)
    sk = bvh.skeleton
    assert sk.names == ("root", "mid", "tip")
    assert sk.parents == (-1, 0, 1)
    np.testing.assert_allclose(sk.offsets, [[1, 2, 3], [0, 10, 0], [5, 0, 0]])
    assert sk.rotation_orders == ("ZXY", "ZYX", "XYZ")
    assert sk.channel_start == (0, 6, 9)
    np.testing.assert_allclose(sk.end_sites[2], [2, 0, 0])
    assert bvh.num_frames == 3
    assert bvh.fps == pytest.approx(30.0, rel=1e-5)


def test_forward_kinematics_known_positions() -> None:
    bvh = parse_bvh(SMALL)
    rot, pos = bvh_forward_kinematics(bvh)
    ends = end_site_positions(bvh.skeleton, rot, pos)[2]
    # Frame 0: zero rotation, the root's position channels (0, 0, 0) replace its offset.
    np.testing.assert_allclose(pos[0], [[0, 0, 0], [0, 10, 0], [5, 10, 0]], atol=1e-12)
    np.testing.assert_allclose(ends[0], [7, 10, 0], atol=1e-12)
    # Frame 1: root at (10, 20, 30) turned 90 deg about z: the child's +y goes to -x.
    np.testing.assert_allclose(pos[1], [[10, 20, 30], [0, 20, 30], [0, 25, 30]], atol=1e-9)
    np.testing.assert_allclose(ends[1], [0, 27, 30], atol=1e-9)
    # Frame 2: mid turned 90 deg about z (its first channel): tip's +x offset goes to +y;
    # tip's own 90 deg about y turns the end site's +x into -z.
    np.testing.assert_allclose(pos[2], [[0, 0, 0], [0, 10, 0], [0, 15, 0]], atol=1e-9)
    np.testing.assert_allclose(ends[2], [0, 15, -2], atol=1e-9)
    # Global rotations are orthonormal.
    np.testing.assert_allclose(
        rot @ np.swapaxes(rot, -1, -2), np.broadcast_to(np.eye(3), rot.shape), atol=1e-12
    )


def test_euler_order_is_intrinsic_product() -> None:
    rng = np.random.default_rng(0)
    ang = rng.uniform(-np.pi, np.pi, (5, 3))
    r = euler_to_matrix(ang, "ZXY")
    for k in range(5):
        rz = euler_to_matrix(np.array([ang[k, 0]]), "Z")
        rx = euler_to_matrix(np.array([ang[k, 1]]), "X")
        ry = euler_to_matrix(np.array([ang[k, 2]]), "Y")
        np.testing.assert_allclose(r[k], rz @ rx @ ry, atol=1e-12)
    # Right-handed: +90 deg about z takes x to y.
    np.testing.assert_allclose(
        euler_to_matrix(np.array([np.pi / 2]), "Z") @ [1, 0, 0], [0, 1, 0], atol=1e-12
    )


def test_read_file_and_errors(tmp_path: Path) -> None:
    path = tmp_path / "small.bvh"
    path.write_text(SMALL)
    assert read_bvh(path).num_frames == 3
    with pytest.raises(InputDataError, match="cannot read"):
        read_bvh(tmp_path / "missing.bvh")
    with pytest.raises(InputDataError, match="truncated"):
        parse_bvh(SMALL.replace("Frames: 3", "Frames: 4"))
    with pytest.raises(InputDataError, match="MOTION"):
        parse_bvh(SMALL.split("MOTION")[0])
    with pytest.raises(InputDataError, match="unknown channels"):
        parse_bvh(SMALL.replace("Xrotation Yrotation Zrotation", "Xrotation Yrotation Wrotation"))
    with pytest.raises(InputDataError, match="missing 'Frame Time:' line"):
        parse_bvh(SMALL.replace("Frame Time:", "Frame Rate:"))
    with pytest.raises(InputDataError, match="missing 'Frames:' line"):
        parse_bvh(SMALL.replace("Frames: 3", "Count: 3"))
    with pytest.raises(InputDataError, match="invalid literal"):
        parse_bvh(SMALL.replace("Frames: 3", "Frames: three"))


def test_position_channels_replace_offset() -> None:
    # A non-root joint with position channels takes them as its local translation.
    text = SMALL.replace(
        "CHANNELS 3 Zrotation Yrotation Xrotation",
        "CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation",
    )
    lines = text.splitlines()
    start = lines.index("MOTION") + 3
    for k in range(3):
        vals = lines[start + k].split()
        lines[start + k] = " ".join([*vals[:6], "0", "20", "0", *vals[6:]])
    bvh = parse_bvh("\n".join(lines))
    _rot, pos = bvh_forward_kinematics(bvh)
    np.testing.assert_allclose(pos[0, 1], [0, 20, 0], atol=1e-12)
