"""Observation-level bags of synthetic sequences: writing them and reading them back.

A sequence bag (rosbag2, storage MCAP, written with glamr_core.bagio) holds, per frame, at the
frame's stamp (``STAMP_BASE_NS + i / fps``):

| topic | type | content |
|---|---|---|
| /glamr/observations | glamr_msgs/PersonObservationArray | simulated stage I output, camera frame |
| /camera/camera_info | sensor_msgs/CameraInfo | the pinhole intrinsics |
| /gt/humans | glamr_msgs/HumanPoseArray | ground truth, world frame; ``observed`` = detected |
| /gt/camera_pose | geometry_msgs/PoseStamped | ground truth T_world_cam (frame ``world``) |

and once, at the first stamp, ``/gt/info`` (std_msgs/String): JSON with the suite version, the
sequence spec and per-person statistics (clips played, visible / detected fractions).
No images: the sequences test stages II-IV (and the metrics), not stage I.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from glamr_core import msgconv
from glamr_core.bagio import BagReader, BagWriter, opened
from glamr_core.errors import BagError
from glamr_core.odometry import OdometryDrift, RobotTfWriter
from glamr_core.synth.scene import STAMP_BASE_NS, SynthSequence
from glamr_core.types import CameraIntrinsics, FrameObservations, FrameWorldPoses

TOPIC_OBSERVATIONS = "/glamr/observations"
TOPIC_CAMERA_INFO = "/camera/camera_info"
TOPIC_GT_HUMANS = "/gt/humans"
TOPIC_GT_CAMERA = "/gt/camera_pose"
TOPIC_GT_INFO = "/gt/info"
CAMERA_FRAME = "camera"
WORLD_FRAME = "world"


def sequence_info(seq: SynthSequence) -> dict[str, Any]:
    """The JSON-able summary stored on /gt/info."""
    return {
        "suite_version": seq.suite_version,
        "spec": seq.spec.to_dict(),
        "num_frames": seq.num_frames,
        "fps": seq.spec.fps,
        "people": [
            {
                "id": p.track_id,
                "clips": p.clips,
                "betas": [float(b) for b in p.betas],
                "visible_frac": float(p.visible.mean()),
                "detected_frac": float(p.detected.mean()),
                "in_view_frac": float(p.in_view.mean()),
                "occluded_frac": float(p.occluded.mean()),
                "flipped_frames": int(p.flipped.sum()),
            }
            for p in seq.people
        ],
    }


def write_sequence_bag(seq: SynthSequence, path: str | Path, tf: OdometryDrift | None = None
                       ) -> Path:  # fmt: skip
    """Write ``seq`` as a bag directory at ``path`` (must not exist). Returns the path.

    ``tf``: also a robot's TF of the true camera (glamr_core.odometry.RobotTfWriter: /tf odom
    -> base_link with this drift, /tf_static base_link -> ``camera``)."""
    path = Path(path)
    gt = seq.ground_truth_frames()
    cam_msgs = msgconv.pose_stamped_msgs(seq.T_world_cam, [int(s) for s in seq.stamps_ns],
                                         WORLD_FRAME)  # fmt: skip
    with BagWriter(path) as bag:
        bag.add_topic(TOPIC_GT_INFO, "std_msgs/msg/String")
        bag.add_topic(TOPIC_CAMERA_INFO, msgconv.T_CAMERA_INFO)
        bag.add_topic(TOPIC_OBSERVATIONS, msgconv.T_OBSERVATIONS)
        bag.add_topic(TOPIC_GT_HUMANS, msgconv.T_HUMANS)
        bag.add_topic(TOPIC_GT_CAMERA, msgconv.T_POSE_STAMPED)
        robot = None if tf is None else RobotTfWriter(
            bag, seq.T_world_cam, seq.stamps_ns, tf, CAMERA_FRAME)  # fmt: skip
        meta = sequence_info(seq)
        if tf is not None:
            meta["robot_tf"] = {"scale_error": tf.scale_error,
                                "yaw_drift_deg_per_min": tf.yaw_drift_deg_per_min}  # fmt: skip
        info = json.dumps(meta, sort_keys=True)
        bag.write_msg(
            TOPIC_GT_INFO, STAMP_BASE_NS, msgconv.ROSBAGS("std_msgs/msg/String", data=info)
        )
        for t in range(seq.num_frames):
            obs = seq.observations[t]
            stamp = int(obs.stamp_ns)
            if robot is not None:
                robot.write(t)
            bag.write_msg(TOPIC_CAMERA_INFO, stamp,
                          msgconv.camera_info_msg(seq.intrinsics, stamp, CAMERA_FRAME))  # fmt: skip
            bag.write_msg(TOPIC_OBSERVATIONS, stamp,
                          msgconv.observations_to_msg(obs, CAMERA_FRAME))  # fmt: skip
            g = gt[t]
            bag.write_msg(TOPIC_GT_HUMANS, stamp, msgconv.humans_to_msg(g, WORLD_FRAME))
            bag.write_msg(TOPIC_GT_CAMERA, stamp, cam_msgs[t])
    return path


@dataclass
class SequenceBag:
    """What a sequence bag holds, decoded (stamps as in the bag)."""

    info: dict[str, Any]
    """The /gt/info JSON (empty when the bag has no /gt/info)."""
    intrinsics: CameraIntrinsics | None
    """From the first /camera/camera_info (None when absent)."""
    observations: list[FrameObservations]
    """/glamr/observations per frame (empty when absent)."""
    ground_truth: list[FrameWorldPoses]
    """/gt/humans with /gt/camera_pose per frame (T_world_cam matched by stamp)."""


def read_poses(bag: BagReader, humans_topic: str, camera_topic: str | None
               ) -> list[FrameWorldPoses]:  # fmt: skip
    """HumanPoseArray messages of ``humans_topic`` with the PoseStamped of ``camera_topic`` of
    the same header stamp -> FrameWorldPoses in bag order. Frames without a camera pose get an
    all-NaN ``T_world_cam`` (the camera metrics then skip them)."""
    topics = [humans_topic] + ([camera_topic] if camera_topic else [])
    bag.require_topics(topics)
    cam_msgs: list[Any] = []
    humans: list[Any] = []
    for m in bag.messages(topics):
        msg = bag.deserialize(m)
        if m.topic == camera_topic:
            cam_msgs.append(msg)
        else:
            humans.append(msg)
    return world_poses_from_msgs(humans, cam_msgs)


def world_poses_from_msgs(humans: Sequence[Any], cam_msgs: Sequence[Any]) -> list[FrameWorldPoses]:
    """HumanPoseArray messages with the PoseStamped messages of the same header stamps ->
    FrameWorldPoses in the order of ``humans`` (all-NaN ``T_world_cam`` without a pose)."""
    mats = msgconv.pose_stamped_to_matrices(list(cam_msgs))
    cams = {msgconv.stamp_ns_of(c): mats[i] for i, c in enumerate(cam_msgs)}
    out = []
    for h in humans:
        f = msgconv.msgs_to_world_poses(h, None)
        f.T_world_cam = cams[f.stamp_ns] if f.stamp_ns in cams else np.full((4, 4), np.nan)
        out.append(f)
    return out


def read_sequence_bag(path: str | Path) -> SequenceBag:
    """Read a sequence bag written by :func:`write_sequence_bag` (or any bag with /gt/humans
    and /gt/camera_pose). Raises BagError when the ground-truth topics are missing."""
    with BagReader(path) as bag:
        topics = bag.topics
        if TOPIC_GT_HUMANS not in topics or TOPIC_GT_CAMERA not in topics:
            raise BagError(
                f"{path} has no ground truth ({TOPIC_GT_HUMANS}, {TOPIC_GT_CAMERA}); give a "
                "sequence bag made by `glamr make-synth`"
            )
        info: dict[str, Any] = {}
        if TOPIC_GT_INFO in topics:
            for m in bag.messages([TOPIC_GT_INFO]):
                info = json.loads(bag.deserialize(m).data)
                break
        intr = None
        if TOPIC_CAMERA_INFO in topics:
            for m in bag.messages([TOPIC_CAMERA_INFO]):
                intr = msgconv.camera_info_to_intrinsics(bag.deserialize(m))
                break
        obs = []
        if TOPIC_OBSERVATIONS in topics:
            obs = [
                msgconv.msg_to_observations(bag.deserialize(m))
                for m in bag.messages([TOPIC_OBSERVATIONS])
            ]
        gt = read_poses(bag, TOPIC_GT_HUMANS, TOPIC_GT_CAMERA)
    return SequenceBag(info, intr, obs, gt)


# -- result bags (what the pipeline / a baseline outputs) ----------------------------------

TOPIC_RESULT_HUMANS = "/humans/global_poses"
TOPIC_RESULT_CAMERA = "/glamr/camera_pose"


def write_result_bag(frames: list[FrameWorldPoses], path: str | Path) -> Path:
    """Write world-frame results as the pipeline does: /humans/global_poses
    (glamr_msgs/HumanPoseArray) and /glamr/camera_pose (geometry_msgs/PoseStamped), one pair per
    frame at the frame's stamp. ``path`` must not exist."""
    path = Path(path)
    with BagWriter(path) as bag:
        bag.add_topic(TOPIC_RESULT_HUMANS, msgconv.T_HUMANS)
        bag.add_topic(TOPIC_RESULT_CAMERA, msgconv.T_POSE_STAMPED)
        cams = msgconv.pose_stamped_msgs(
            np.stack([f.T_world_cam for f in frames]) if frames else np.zeros((0, 4, 4)),
            [int(f.stamp_ns) for f in frames],
            WORLD_FRAME,
        )
        for f, cam in zip(frames, cams, strict=True):
            bag.write_msg(TOPIC_RESULT_HUMANS, f.stamp_ns, msgconv.humans_to_msg(f, WORLD_FRAME))
            bag.write_msg(TOPIC_RESULT_CAMERA, f.stamp_ns, cam)
    return path


def read_result_bag(
    path: str | Path | BagReader,
    humans_topic: str = TOPIC_RESULT_HUMANS,
    camera_topic: str | None = TOPIC_RESULT_CAMERA,
) -> list[FrameWorldPoses]:
    """Read a result bag's world poses (camera pose matched by stamp; all-NaN where the bag
    has none). Raises BagError when ``humans_topic`` is missing."""
    with opened(path) as bag:
        cam = camera_topic if camera_topic and camera_topic in bag.topics else None
        return read_poses(bag, humans_topic, cam)
