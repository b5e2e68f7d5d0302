# The whole GLAMR graph: bag player -> tracker_hmr (I) -> infiller (II) -> traj_pred (III) ->
# optimizer (IV) -> outputs, recorded to an MCAP bag. Offline by default: the first stage acks
# each input frame (lockstep), so the player never outruns it; later stages queue what they
# have not processed yet (reliable QoS, unbounded queue), so nothing is lost. Later stages
# cannot be lockstep consumers: a fixed-lag stage holds L frames that the next stage cannot
# ack until the stream ends, which the player would wait for.
#   glamr launch glamr_ros/launch/glamr_graph.yaml bag:=bags/demo out:=out/run/outputs [--composed]
# `glamr run BAG --out DIR` runs this file (without tracker_hmr for observation-level bags, the
# infiller then acking), starts the player once every stage is subscribed, and stops the
# recorder when the optimizer has finished.
# For a live camera leave out bag_player and recorder and set mode: live on the stage nodes.
# Node parameters and their defaults: glamr_ros/config/glamr.yaml. Schema: docs/launch.md
version: 1
arguments:
  bag: {default: $(repo)/bags/demo, description: input bag (images, or observation-level)}
  out: {default: $(repo)/out/run/outputs, description: output bag directory (must not exist)}
  run_dir: {default: "", description: folder for the stage nodes' start markers (restart rejoin)}
  window: {default: 8, description: lockstep frames in flight between the player and stage I}
  infiller_acks: {default: false, description: the infiller acks frames (when it is the first stage)}
  ready: {default: 5, description: "nodes whose ready declarations the player waits for (recorder + stages)"}
  frame_topic: {default: /camera/image_raw/compressed, description: the frames' topic in the bag}
  mode: {default: offline, description: offline or live}
  respawn: {default: false, description: restart a stage node that dies}
mode: processes
executor: multi_threaded
parameters:
  mode: $(arg mode)
  run_dir: $(arg run_dir)
nodes:
  - name: recorder
    node: recorder
    parameters: {out: $(arg out), log_time: header, stop_on_done: false, lockstep: false, max_idle: 5.0}
    stop_last: true  # on Ctrl-C it keeps what the stages publish while they stop
  - name: tracker_hmr
    node: tracker_hmr
    respawn: $(arg respawn)
  - name: infiller
    node: infiller
    parameters: {lockstep: $(arg infiller_acks)}
    respawn: $(arg respawn)
  - name: traj_pred
    node: traj_pred
    parameters: {lockstep: false}
    respawn: $(arg respawn)
  - name: optimizer
    node: optimizer
    parameters: {lockstep: false}
    respawn: $(arg respawn)
  - name: bag_player
    node: bag_player
    parameters:
      bag: $(arg bag)
      rate: 0.0
      lockstep: true
      lockstep_consumers: 1
      lockstep_window: $(arg window)
      frame_topic: $(arg frame_topic)
      ready_consumers: $(arg ready)  # start-up handshake: every stage + the recorder matched
      ack_timeout: 120.0
