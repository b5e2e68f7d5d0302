"""tracker_hmr's first image waits (offline, bounded) for a CameraInfo that is on its way: the
race between the two topics' first messages used to decide the first frame's focal length
(the demo bag: 480 px default against the bag's 609.9 px, which moved the whole run's world
frame; docs/optimizer.md, session 11)."""

from __future__ import annotations

import threading
import time
from types import SimpleNamespace
from typing import Any

from glamr_core.types import CameraIntrinsics
from glamr_ros.nodes.tracker_hmr import TrackerHmrNode

K = CameraIntrinsics(609.9, 609.9, 191.5, 143.5, 384, 288)


def fake(publishers: int, wait: float = 2.0) -> Any:
    return SimpleNamespace(use_camera_info=True, camera_info_wait=wait, intrinsics=None,
                           _info_cond=threading.Condition(),
                           count_publishers=lambda topic: publishers)  # fmt: skip


def test_first_image_waits_for_a_camera_info_on_its_way() -> None:
    node = fake(publishers=1)

    def arrive() -> None:
        time.sleep(0.3)
        with node._info_cond:
            node.intrinsics = K
            node._info_cond.notify_all()

    threading.Thread(target=arrive).start()
    t0 = time.monotonic()
    TrackerHmrNode._wait_for_camera_info(node)
    assert node.intrinsics == K
    assert 0.2 < time.monotonic() - t0 < 1.9


def test_no_wait_without_a_publisher_and_the_wait_is_bounded() -> None:
    node = fake(publishers=0)
    t0 = time.monotonic()
    TrackerHmrNode._wait_for_camera_info(node)
    assert node.intrinsics is None and time.monotonic() - t0 < 0.2
    node = fake(publishers=1, wait=0.4)
    t0 = time.monotonic()
    TrackerHmrNode._wait_for_camera_info(node)
    assert node.intrinsics is None and 0.35 < time.monotonic() - t0 < 2.0
