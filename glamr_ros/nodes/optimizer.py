"""Stage IV node: /glamr/trajectories (TrajectoryArray) -> the world-frame outputs, via
glamr_core.stages.OptimizerStage (fixed-lag sliding-window smoother).

Published for every committed frame, at the source image's stamp:

| topic | type | content |
|---|---|---|
| /humans/global_poses | glamr_msgs/HumanPoseArray | every person's SMPL body in the world frame |
| /glamr/camera_pose | geometry_msgs/PoseStamped | T_world_camera |
| /glamr/camera_path | nav_msgs/Path | the last ``path_length`` camera poses |
| /glamr/markers | visualization_msgs/MarkerArray | skeletons (LINE_LIST) + id labels |
| /tf | tf2_msgs/TFMessage | world -> camera, world -> body_<id> |
| /humans/bodies/tracked | hri_msgs/IdsList | REP-155: ids in the frame (msgconv.rep155_id) |
| /humans/bodies/<id>/roi | hri_msgs/NormalizedRegionOfInterest2D | REP-155, observed people |
| /humans/bodies/<id>/skeleton2d | hri_msgs/Skeleton2D | REP-155, 18 OpenPose points |
| /humans/bodies/<id>/joint_states | sensor_msgs/JointState | REP-155, 3 angles per joint |

/humans/global_poses goes out last for each frame. Parameters: glamr_ros.graph.params
(CommonConfig, OptimizerNodeConfig, GlamrConfig.optimizer).

/glamr/camera_motion (glamr_msgs/CameraMotion, from tracker_hmr, one per image) is kept by
stamp and given to stage IV with the matching trajectory frame as its camera evidence
(glamr_core.optimizer.evidence.RelativeRotation) for the E_vo term (``lambda_vo`` > 0).
tracker_hmr publishes it before the image's observations, so it is normally there long
before the frame has passed stages II and III; offline, when the
topic has a publisher and a frame's message is missing, the worker waits up to
``camera_motion_wait`` s for it (then the frame goes without). Observation-level runs have no
publisher: no wait, no E_vo.

/tf and /tf_static (``use_tf``, default on) fill a glamr_core.tf_buffer.TfBuffer. When it
connects ``fixed_frame`` (default ``odom``) to the images' frame_id at the first frame, each
frame's T_fixed_camera at the image stamp enters stage IV as AbsolutePose evidence (E_abs, the
trust ``tf_sigma_*``), and every output (/humans/global_poses, body_<id> TF, markers, camera
pose and path) is in ``fixed_frame``; the camera's own TF is then not republished (the robot
owns that frame, REP-105). Frames whose TF is missing later go without (counted, ``tf_missing``
on /diagnostics). Without TF the outputs are in ``world_frame`` as before.
"""

from __future__ import annotations

import threading
import time
from typing import Any

from geometry_msgs.msg import PoseStamped
from glamr_msgs.msg import CameraMotion, HumanPoseArray, TrajectoryArray
from hri_msgs.msg import IdsList, NormalizedRegionOfInterest2D, Skeleton2D
from nav_msgs.msg import Path
from sensor_msgs.msg import JointState
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import MarkerArray

from glamr_core import msgconv
from glamr_core.odometry import tf_sigmas
from glamr_core.optimizer.evidence import AbsolutePose, CameraEvidence
from glamr_core.stages import OptimizerStage, measured_rotation
from glamr_core.tf_buffer import TfBuffer, TfLookupError
from glamr_core.types import (
    CameraDelta,
    CameraIntrinsics,
    FrameTrajectories,
    FrameWorldPoses,
    PersonObservation,
    split_origin,
)
from glamr_ros.graph import lockstep
from glamr_ros.graph.node_runner import node_main
from glamr_ros.nodes.stage_node import StageNode

INPUT_TOPIC = "/glamr/trajectories"
HUMANS_TOPIC = "/humans/global_poses"
CAMERA_TOPIC = "/glamr/camera_pose"
PATH_TOPIC = "/glamr/camera_path"
MARKERS_TOPIC = "/glamr/markers"
TRACKED_TOPIC = "/humans/bodies/tracked"
CAMERA_MOTION_TOPIC = "/glamr/camera_motion"
PERSON_TOPIC_DEPTH = 100
"""Transient-local history of /humans/bodies/<id>/roi and /skeleton2d (messages a subscriber
that matches late still gets; the recorder discovers a new topic within about a second)."""
TF_TOPIC = "/tf"
TF_STATIC_TOPIC = "/tf_static"


class OptimizerNode(StageNode):
    """Stage IV (global optimisation) as a node, publishing every output (module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("optimizer", "optimizer", [(INPUT_TOPIC, TrajectoryArray, True)],
                         **kwargs)  # fmt: skip
        v = self.params.extras
        self.stage = OptimizerStage(self.params.section)
        self.world_frame = v.world_frame
        self.camera_frame = v.camera_frame
        self.publish_tf = v.publish_tf
        self.body_tf_parent = v.body_tf_parent
        self.publish_markers = v.publish_markers
        self.publish_rep155 = v.publish_rep155
        n = v.path_length
        self._path = msgconv.PathCdr(n if n > 0 else None)  # serialised once per pose
        self._make = msgconv.rclpy_factory()
        q = self.out_qos
        self._humans = self.create_publisher(HumanPoseArray, HUMANS_TOPIC, q)
        self._camera = self.create_publisher(PoseStamped, CAMERA_TOPIC, q)
        self._path_pub = self.create_publisher(Path, PATH_TOPIC, q)
        self._markers = self.create_publisher(MarkerArray, MARKERS_TOPIC, q)
        self._tf = self.create_publisher(TFMessage, "/tf", q)
        self._tracked = self.create_publisher(IdsList, TRACKED_TOPIC, q)
        self._body_pubs: dict[str, tuple[Any, Any]] = {}
        self._joint_pubs: dict[str, Any] = {}
        # per person: (stamp ns, monotonic s) of the last message on its topics, for retiring
        self._person_seen: dict[str, tuple[int, float]] = {}
        self._retire_ns = int(v.person_topic_retire_s * 1e9)
        self.retired_people = 0
        # observations of frames in flight, for REP-155 (stage IV keeps them in its payloads)
        self._obs: dict[int, tuple[str, CameraIntrinsics, list[PersonObservation]]] = {}
        # measured camera rotations by image stamp (E_vo), filled in the executor thread
        self.use_camera_motion = self.stage.config.weights.lambda_vo > 0
        self.camera_motion_wait = v.camera_motion_wait if self.common.offline else 0.0
        self._cm: dict[int, CameraDelta | None] = {}
        self._cm_cond = threading.Condition()
        self._cm_rejected = 0
        self._cm_missing = 0
        if self.use_camera_motion:
            self.create_subscription(CameraMotion, CAMERA_MOTION_TOPIC, self._on_camera_motion,
                                     lockstep.data_qos(self.common.qos_depth))  # fmt: skip
            if self._ready is not None:
                self._ready.declare()  # the start-up handshake covers the new subscription
        self._init_tf(v)
        self.get_logger().info(
            f"stage IV: window {self.stage.config.causal.window}, stride "
            f"{self.stage.config.causal.stride}, lag {self.stage.config.causal.lag}"
        )
        self.start()

    # ------------------------------------------------------------------ TF as camera evidence
    def _init_tf(self, v: Any) -> None:
        self.use_tf = bool(v.use_tf)
        self.fixed_frame = v.fixed_frame
        self._tf_sigmas = tf_sigmas(v.tf_sigma_translation, v.tf_sigma_roll_pitch_deg,
                                    v.tf_sigma_yaw_deg)  # fmt: skip
        self._tf_wait = v.tf_wait if self.common.offline else min(v.tf_wait, 0.1)
        self._tf_buf = TfBuffer(cache_s=60.0)
        self._tf_cond = threading.Condition()
        self.tf_mode: bool | None = None  # decided at the first frame
        self._tf_frames = self._tf_missing = self._tf_rejected = 0
        self._own: set[tuple[str, str]] = {(self.world_frame, self.camera_frame)}  # our outputs
        if not self.use_tf:
            self.tf_mode = False
            return
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

        if self.common.offline:  # the bag player: reliable, volatile
            dyn = stat = lockstep.data_qos(max(self.common.qos_depth, 100))
        else:  # a robot: best effort matches any /tf publisher
            dyn = stat = lockstep.data_qos(100, "best_effort")
            latched = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                                 durability=DurabilityPolicy.TRANSIENT_LOCAL)  # fmt: skip
            self.create_subscription(TFMessage, TF_STATIC_TOPIC,
                                     lambda m: self._on_tf(m, True), latched)  # fmt: skip
        self.create_subscription(TFMessage, TF_TOPIC, lambda m: self._on_tf(m, False), dyn)
        self.create_subscription(TFMessage, TF_STATIC_TOPIC, lambda m: self._on_tf(m, True), stat)
        if self._ready is not None:
            self._ready.declare()

    def _on_tf(self, msg: Any, static: bool) -> None:
        with self._tf_cond:
            try:
                msgconv.feed_tf(self._tf_buf, msg, static, self._own)
            except msgconv.MessageConversionError as err:
                self._tf_rejected += 1
                self.get_logger().error(f"rejected a transform on {TF_TOPIC}: {err}")
            self._tf_cond.notify_all()

    def _others_publish_tf(self) -> bool:
        me = self.get_name()
        return any(i.node_name != me for t in (TF_TOPIC, TF_STATIC_TOPIC)
                   for i in self.get_publishers_info_by_topic(t))  # fmt: skip

    def _tf_camera(self, stamp_ns: int, camera_frame: str) -> AbsolutePose | None:
        """The frame's camera pose from TF as evidence (waiting for it up to ``tf_wait``), and
        at the first frame, the decision whether the outputs are in the fixed frame."""
        if self.tf_mode is False:
            return None
        with self._tf_cond:
            end = time.monotonic() + self._tf_wait
            while (not self._tf_buf.can_lookup(self.fixed_frame, camera_frame, stamp_ns)
                   and (left := end - time.monotonic()) > 0 and self._others_publish_tf()):
                self._tf_cond.wait(min(left, 0.05))  # fmt: skip
            try:
                T = self._tf_buf.lookup(self.fixed_frame, camera_frame, stamp_ns)
            except TfLookupError as err:
                if self.tf_mode is None:
                    self.tf_mode = False
                    self.get_logger().info(
                        f"no TF camera ({err}): outputs in {self.world_frame!r}, stage IV's world"
                    )
                else:
                    self._tf_missing += 1
                    self.get_logger().warning(f"frame at {stamp_ns} ns without TF: {err}",
                                              throttle_duration_sec=5.0)  # fmt: skip
                return None
        if self.tf_mode is None:
            self.tf_mode = True
            self.world_frame = self.fixed_frame
            self.get_logger().info(
                f"TF connects {self.fixed_frame!r} to {camera_frame!r}: the camera from TF is "
                f"evidence, outputs in {self.fixed_frame!r}"
            )
        self._tf_frames += 1
        return AbsolutePose.from_sigmas(T, *self._tf_sigmas)

    def convert(self, topic: str, msg: Any) -> FrameTrajectories:
        f = msgconv.msg_to_trajectories(msg)
        self._obs[f.frame_index] = (
            msg.header.frame_id or "camera", f.intrinsics,
            [p.motion.observation for p in f.people],
        )  # fmt: skip
        return f

    def _on_camera_motion(self, msg: Any) -> None:
        try:
            delta = msgconv.msg_to_camera_delta(msg)
        except msgconv.MessageConversionError as err:
            self._cm_rejected += 1
            self.get_logger().error(f"rejected {CAMERA_MOTION_TOPIC}: {err}")
            delta = None
        with self._cm_cond:
            self._cm[msgconv.stamp_ns_of(msg)] = delta
            self._cm_cond.notify_all()

    def _camera_delta(self, stamp_ns: int) -> CameraDelta | None:
        """The measured rotation of the frame with this stamp (waiting for it offline)."""
        with self._cm_cond:
            if stamp_ns not in self._cm and self.count_publishers(CAMERA_MOTION_TOPIC) > 0:
                end = time.monotonic() + self.camera_motion_wait
                while stamp_ns not in self._cm and (left := end - time.monotonic()) > 0:
                    self._cm_cond.wait(min(left, 0.1))
            if stamp_ns not in self._cm:
                self._cm_missing += int(self.count_publishers(CAMERA_MOTION_TOPIC) > 0)
                return None
            for k in [k for k in self._cm if k < stamp_ns]:
                del self._cm[k]  # frames are processed in order: older entries are done
            return self._cm.pop(stamp_ns)

    def process(self, frame: FrameTrajectories) -> list[FrameWorldPoses]:
        delta = self._camera_delta(frame.stamp_ns) if self.use_camera_motion else None
        hold = self.stage.config.camera_dof != "free"
        evidence: list[CameraEvidence] = list(measured_rotation(delta, hold))
        cam_frame = self._obs.get(frame.frame_index, ("camera",))[0]
        tf = self._tf_camera(frame.stamp_ns, cam_frame)
        if tf is not None:
            evidence.append(tf)
        return self.stage.step(frame, evidence)

    def flush(self) -> list[FrameWorldPoses]:
        return self.stage.flush()

    def _body(self, pid: str) -> tuple[Any, Any]:
        if pid not in self._body_pubs:
            # A per-person topic appears mid-run: a subscriber (the recorder) can only match it
            # after discovery, so the first messages go to a transient-local history of
            # PERSON_TOPIC_DEPTH that a late subscriber still receives.
            base = f"/humans/bodies/{msgconv.rep155_id(pid)}"
            q = lockstep.data_qos(PERSON_TOPIC_DEPTH, latched=True)
            self._body_pubs[pid] = (
                self.create_publisher(NormalizedRegionOfInterest2D, f"{base}/roi", q),
                self.create_publisher(Skeleton2D, f"{base}/skeleton2d", q),
            )
        return self._body_pubs[pid]

    def _joints(self, pid: str) -> Any:
        """The /humans/bodies/<id>/joint_states publisher (latched as _body's)."""
        if pid not in self._joint_pubs:
            q = lockstep.data_qos(PERSON_TOPIC_DEPTH, latched=True)
            self._joint_pubs[pid] = self.create_publisher(
                JointState, f"/humans/bodies/{msgconv.rep155_id(pid)}/joint_states", q)
        return self._joint_pubs[pid]

    def publish(self, outputs: list[FrameWorldPoses]) -> None:
        mk, wf = self._make, self.world_frame
        for f in outputs:
            s = f.stamp_ns
            pose = msgconv.pose_stamped_msg(f.T_world_cam, s, wf, mk)
            self.send(self._camera, pose)
            self._path.append(pose)
            self.send(self._path_pub, self._path.cdr(wf))
            if self.publish_tf:
                cam = None if self.tf_mode else self.camera_frame  # REP-105: not a 2nd parent
                sensor = (self._obs.get(f.frame_index, ("camera",))[0]
                          if self.body_tf_parent == "sensor" else None)  # fmt: skip
                parent = sensor or wf
                self.send(self._tf, msgconv.tf_message(f, wf, cam, mk, sensor))
                self._own.update((parent, msgconv.body_frame_id(h.track_id)) for h in f.humans)
            if self.publish_markers:
                self.send(self._markers, msgconv.skeleton_markers_msg(f, wf, make=mk))
            cam_frame, intr, obs = self._obs.pop(f.frame_index, ("camera", None, []))
            # stage IV's id of each stage I id (they differ after a re-entry split)
            ids = {sid: h.track_id for h in f.humans
                   if (sid := split_origin(h.track_id)) != h.track_id}  # fmt: skip
            if self.publish_rep155 and intr is not None:
                self.send(self._tracked, msgconv.ids_list_msg(
                    [ids.get(o.track_id, o.track_id) for o in obs], s, cam_frame, mk))  # fmt: skip
                for o in obs:
                    if not o.visible:
                        continue
                    roi, skel = self._body(ids.get(o.track_id, o.track_id))
                    self.send(roi, msgconv.roi_msg(o, intr, s, cam_frame, mk))
                    self.send(skel, msgconv.skeleton2d_msg(o, intr, s, cam_frame, mk))
                for h in f.humans:
                    self.send(self._joints(h.track_id), msgconv.joint_state_msg(
                        h, s, msgconv.body_frame_id(h.track_id), mk))  # fmt: skip
            self.send(self._humans, msgconv.humans_to_msg(f, wf, mk))
            now = time.monotonic()
            for pid in ({ids.get(o.track_id, o.track_id) for o in obs if o.visible}
                        | {h.track_id for h in f.humans}):  # fmt: skip
                self._person_seen[pid] = (s, now)
        for k in [k for k in self._obs if outputs and k < outputs[-1].frame_index]:
            del self._obs[k]  # frames that never came out (a gap): do not keep them
        if outputs:
            self._retire_people(outputs[-1].stamp_ns)

    def _retire_people(self, stamp_ns: int) -> None:
        """Destroy the /humans/bodies/<id>/ publishers of people gone for
        ``person_topic_retire_s`` of image time (and 2 s of wall time: the recorder has long
        matched them), and forget their body_<id> TF frames; a returning id gets new ones. A
        stamp jump backwards (a looped or restarted stream) counts as gone for nobody."""
        if self._retire_ns <= 0:
            return
        now = time.monotonic()
        gone = [pid for pid, (s, t) in self._person_seen.items()
                if stamp_ns - s > self._retire_ns and now - t > 2.0]  # fmt: skip
        for pid in gone:
            del self._person_seen[pid]
            for pub in (*self._body_pubs.pop(pid, ()), self._joint_pubs.pop(pid, None)):
                if pub is not None:
                    self.destroy_publisher(pub)
            body = msgconv.body_frame_id(pid)
            self._own = {o for o in self._own if o[1] != body}
            self.retired_people += 1

    def status_values(self) -> dict[str, str]:
        return {"lag": str(self.stage.lag), "window_frames": str(self.stage.state_size()),
                "gaps": str(len(self.stage.gaps)),
                "person_topics_open": str(len(self._person_seen)),
                "person_topics_retired": str(self.retired_people),
                "camera_motion_frames": str(self.stage.camera_deltas),
                "camera_motion_bridged": str(self.stage.bridged),
                "camera_centre_held_frames": str(self.stage.centre_holds),
                "reentry_reanchors": str(self.stage.reentry_reanchors),
                "reentry_splits": str(self.stage.reentry_splits),
                "camera_motion_missing": str(self._cm_missing),
                "camera_motion_rejected": str(self._cm_rejected),
                "tf": (f"camera from TF in {self.fixed_frame}" if self.tf_mode else
                       "off" if self.tf_mode is False else "waiting for the first frame"),
                "tf_frames": str(self._tf_frames), "tf_missing": str(self._tf_missing),
                "tf_rejected": str(self._tf_rejected)}  # fmt: skip


main = node_main(OptimizerNode)

if __name__ == "__main__":
    raise SystemExit(main())
