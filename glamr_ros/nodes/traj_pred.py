"""Stage III node: /glamr/body_motion (BodyMotionArray) -> /glamr/trajectories
(TrajectoryArray), via glamr_core.stages.TrajectoryStage.

Parameters: ``common`` + ``traj_pred`` of glamr_ros/config/glamr.yaml. Transport, lockstep,
end of stream and /diagnostics: glamr_ros.nodes.stage_node.
"""

from __future__ import annotations

from typing import Any

from glamr_msgs.msg import BodyMotionArray, TrajectoryArray

from glamr_core import msgconv
from glamr_core.stages import TrajectoryStage
from glamr_core.types import FrameBodyMotion, FrameTrajectories
from glamr_ros.graph.node_runner import node_main
from glamr_ros.nodes.stage_node import StageNode

INPUT_TOPIC = "/glamr/body_motion"
OUTPUT_TOPIC = "/glamr/trajectories"


class TrajPredNode(StageNode):
    """Stage III (global trajectory predictor) as a node."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("traj_pred", "traj_pred", [(INPUT_TOPIC, BodyMotionArray, True)],
                         **kwargs)  # fmt: skip
        self.stage = TrajectoryStage(self.params.section)
        self._make = msgconv.rclpy_factory()
        self._pub = self.create_publisher(TrajectoryArray, OUTPUT_TOPIC, self.out_qos)
        self._frame_id = "camera"
        self.get_logger().info(f"stage III: method {self.stage.method}, lag {self.stage.lag}")
        self.start()

    def convert(self, topic: str, msg: Any) -> FrameBodyMotion:
        self._frame_id = msg.header.frame_id or "camera"
        return msgconv.msg_to_body_motion(msg)

    def process(self, frame: FrameBodyMotion) -> list[FrameTrajectories]:
        return self.stage.step(frame)

    def flush(self) -> list[FrameTrajectories]:
        return self.stage.flush()

    def publish(self, outputs: list[FrameTrajectories]) -> None:
        for f in outputs:
            self.send(self._pub, msgconv.trajectories_to_msg(f, self._frame_id, self._make))

    def status_values(self) -> dict[str, str]:
        return {"method": self.stage.method, "lag": str(self.stage.lag),
                "resample_ratio": str(self.stage.ratio),
                "pending_frames": str(self.stage.state_size()),
                "gaps": str(len(self.stage.gaps))}  # fmt: skip


main = node_main(TrajPredNode)

if __name__ == "__main__":
    raise SystemExit(main())
