# The demo graph (scripts/demo.sh): the bag player plays every topic of the demo bag (JPEG
# frames, camera_info, ground-truth camera pose, /gt/info) in offline lockstep (every frame
# acknowledged before more are sent, nothing lost) into the recorder, which records every topic
# to an MCAP bag and ends the launch once the player's done message and all messages are in.
# The start-up handshake (docs/bags.md) makes the player wait until the recorder's subscription
# on each topic is matched, so no topic loses its first messages.
# Later stages (tracker_hmr, infiller, traj_pred, optimizer) go between player and recorder.
#   glamr launch glamr_ros/launch/demo.yaml [bag:=BAG] [out:=OUT_BAG] [--composed]
# Schema: docs/launch.md
version: 1
arguments:
  bag: {default: $(repo)/bags/demo, description: input bag (made by bags/make_demo_bag.py)}
  out: {default: $(repo)/out/demo/recorded, description: output bag directory (must not exist)}
  frame_topic: {default: /camera/image_raw/compressed, description: the frames' topic}
  rate: {default: 0.0, description: "playback rate, a float (1.0, not 1): 0.0 = as fast as the recorder acks"}
nodes:
  - name: recorder
    node: recorder
    parameters:
      out: $(arg out)
      frame_topic: $(arg frame_topic)
      lockstep: true
      log_time: header
      # no topics: every topic the player plays (its plan) or the graph shows
    on_exit: shutdown
    stop_last: true
  - name: bag_player
    node: bag_player
    parameters:
      bag: $(arg bag)
      rate: $(arg rate)
      lockstep: true
      lockstep_consumers: 1  # the recorder; it also declares ready (ready_consumers: -1 = 1)
      frame_topic: $(arg frame_topic)
      # no topics: all of them
