"""Stage II node: /glamr/observations (PersonObservationArray) -> /glamr/body_motion
(BodyMotionArray), via glamr_core.stages.InfillerStage (fixed lag ``lag``).

Parameters: ``common`` + ``infiller`` of glamr_ros/config/glamr.yaml. Transport, lockstep,
end of stream and /diagnostics: glamr_ros.nodes.stage_node.
"""

from __future__ import annotations

from typing import Any

from glamr_msgs.msg import BodyMotionArray, PersonObservationArray

from glamr_core import msgconv
from glamr_core.stages import InfillerStage
from glamr_core.types import FrameBodyMotion, FrameObservations
from glamr_ros.graph.node_runner import node_main
from glamr_ros.nodes.stage_node import StageNode

INPUT_TOPIC = "/glamr/observations"
OUTPUT_TOPIC = "/glamr/body_motion"


class InfillerNode(StageNode):
    """Stage II (motion infiller) as a node."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("infiller", "infiller", [(INPUT_TOPIC, PersonObservationArray, True)],
                         **kwargs)  # fmt: skip
        self.stage = InfillerStage(self.params.section)
        self._make = msgconv.rclpy_factory()
        self._pub = self.create_publisher(BodyMotionArray, OUTPUT_TOPIC, self.out_qos)
        self._frame_id = "camera"
        self.get_logger().info(f"stage II: method {self.stage.method}, lag {self.stage.lag}")
        self.start()

    def convert(self, topic: str, msg: Any) -> FrameObservations:
        self._frame_id = msg.header.frame_id or "camera"
        return msgconv.msg_to_observations(msg)

    def process(self, frame: FrameObservations) -> list[FrameBodyMotion]:
        return self.stage.step(frame)

    def flush(self) -> list[FrameBodyMotion]:
        return self.stage.flush()

    def publish(self, outputs: list[FrameBodyMotion]) -> None:
        for f in outputs:
            self.send(self._pub, msgconv.body_motion_to_msg(f, self._frame_id, self._make))

    def status_values(self) -> dict[str, str]:
        return {"method": self.stage.method, "lag": str(self.stage.lag),
                "pending_frames": str(self.stage.state_size()),
                "gaps": str(len(self.stage.gaps))}  # fmt: skip


main = node_main(InfillerNode)

if __name__ == "__main__":
    raise SystemExit(main())
