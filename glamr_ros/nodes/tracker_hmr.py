"""Stage I node: images (/camera/image_raw sensor_msgs/Image or /camera/image_raw/compressed
sensor_msgs/CompressedImage) + /camera/camera_info -> /glamr/observations
(PersonObservationArray), via glamr_core.perception.stage1.Stage1 (detection, tracking with
re-identification, 2D keypoints, camera-frame SMPL); with ``measure_camera_rotation`` (default
on) also
/glamr/camera_motion (glamr_msgs/CameraMotion, one per image, published before the image's
observations): the camera rotation since the previous image from the background
(glamr_core.perception.camera_motion), for stage IV's E_vo term.

Both image topics are subscribed; whichever carries frames is used. The intrinsics are the
latest CameraInfo (``use_camera_info``), else the documented default (f = sqrt(W^2 + H^2),
principal point at the centre). Offline, the first image waits up to ``camera_info_wait`` s for
a CameraInfo when /camera/camera_info has a publisher, so that a replay does not depend on
which of the two topics' first messages was delivered first. ``frame_index`` counts the images
this process received.
Parameters: ``common`` + ``tracker_hmr`` of glamr_ros/config/glamr.yaml.
"""

from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np
from glamr_msgs.msg import CameraMotion, PersonObservationArray
from sensor_msgs.msg import CameraInfo, CompressedImage, Image

from glamr_core import imageconv, msgconv
from glamr_core.types import CameraIntrinsics, FrameObservations
from glamr_ros.graph.node_runner import node_main
from glamr_ros.nodes.stage_node import StageNode

IMAGE_TOPIC = "/camera/image_raw"
COMPRESSED_TOPIC = "/camera/image_raw/compressed"
INFO_TOPIC = "/camera/camera_info"
OUTPUT_TOPIC = "/glamr/observations"
CAMERA_MOTION_TOPIC = "/glamr/camera_motion"


class TrackerHmrNode(StageNode):
    """Stage I (tracking + human mesh recovery) as a node."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(
            "tracker_hmr", "tracker_hmr",
            [(INFO_TOPIC, CameraInfo, False), (IMAGE_TOPIC, Image, True),
             (COMPRESSED_TOPIC, CompressedImage, True)],
            **kwargs,
        )  # fmt: skip
        from glamr_core.perception.stage1 import Stage1

        self.stage = Stage1(self.params.section)
        self.use_camera_info = bool(self.params.extras.use_camera_info)
        self.intrinsics: CameraIntrinsics | None = None
        self._info_cond = threading.Condition()
        self.camera_info_wait = (
            float(self.params.extras.camera_info_wait) if self.common.offline else 0.0
        )
        self._make = msgconv.rclpy_factory()
        self._pub = self.create_publisher(PersonObservationArray, OUTPUT_TOPIC, self.out_qos)
        self.camera_motion = None
        self._cm_pub = None
        if self.params.extras.measure_camera_rotation:
            from glamr_core.perception.camera_motion import CameraMotionEstimator

            self.camera_motion = CameraMotionEstimator()
            self._cm_pub = self.create_publisher(CameraMotion, CAMERA_MOTION_TOPIC, self.out_qos)
        self._index = 0
        self._frame_id = "camera"
        self.start()

    def on_side_input(self, msg: Any) -> None:
        if not self.use_camera_info:
            return
        try:
            k = msgconv.camera_info_to_intrinsics(msg)
        except (ValueError, IndexError) as err:
            self.get_logger().error(f"rejected CameraInfo: {err}")
            return
        if k.fx > 0 and k.fy > 0 and k.width > 0 and k.height > 0:
            with self._info_cond:
                self.intrinsics = k
                self._info_cond.notify_all()

    def _wait_for_camera_info(self) -> None:
        """Offline, before the first image: wait (bounded) for a CameraInfo that is on its way."""
        if not self.use_camera_info or self.camera_info_wait <= 0:
            return
        end = time.monotonic() + self.camera_info_wait
        with self._info_cond:
            while (self.intrinsics is None and self.count_publishers(INFO_TOPIC) > 0
                   and (left := end - time.monotonic()) > 0):  # fmt: skip
                self._info_cond.wait(min(left, 0.1))

    def convert(self, topic: str, msg: Any) -> tuple[np.ndarray, int, str]:
        rgb = imageconv.colour_image(msg, topic == COMPRESSED_TOPIC, "rgb8")  # or rejected
        stamp = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
        return np.ascontiguousarray(rgb), stamp, msg.header.frame_id or "camera"

    def process(self, frame: tuple[np.ndarray, int, str]) -> list[FrameObservations]:
        rgb, stamp, frame_id = frame
        self._frame_id = frame_id
        if self._index == 0 and self.intrinsics is None:
            self._wait_for_camera_info()
        k = self.intrinsics
        if k is not None and (k.width, k.height) != (rgb.shape[1], rgb.shape[0]):
            k = None  # CameraInfo of another resolution: use the default
        out = self.stage.step(rgb, stamp, self._index, k)
        if self.camera_motion is not None:
            out.camera_delta = self.camera_motion.step_frame(rgb, out)
        self._index += 1
        return [out]

    def on_discontinuity(self) -> None:
        """A stamp jump: nobody is tracked across it, and the frame index skips one (the
        later stages cut their per-person streams at the gap)."""
        self.stage.tracker.cut()
        self._index += 1

    def flush(self) -> list[FrameObservations]:
        return []

    def publish(self, outputs: list[FrameObservations]) -> None:
        for f in outputs:
            if self._cm_pub is not None:  # before the observations: stage IV looks it up
                self.send(self._cm_pub, msgconv.camera_motion_to_msg(f, self._frame_id, self._make))
            self.send(self._pub, msgconv.observations_to_msg(f, self._frame_id, self._make))

    def status_values(self) -> dict[str, str]:
        source = "camera_info" if self.intrinsics is not None else "default"
        out = {"people_tracked": str(len(self.stage.tracker.tracks)), "intrinsics": source}
        cm = self.camera_motion
        if cm is not None:  # images without a camera rotation measurement, gaps bridged
            out.update({"camera_motion_missing": str(cm.missing),
                        "camera_motion_bridged": str(cm.bridged)})  # fmt: skip
        return out


main = node_main(TrackerHmrNode)

if __name__ == "__main__":
    raise SystemExit(main())
