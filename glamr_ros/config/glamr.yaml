# Parameters of the GLAMR stage nodes: the one place for their defaults and descriptions.
# glamr_ros/graph/params.py declares them on each node from this file and maps them into the core
# config dataclasses (glamr_core.stages, glamr_core.optimizer.config, glamr_core.perception).
# Override per node in a launch file (`parameters:`) or on the command line (-p NAME:=VALUE).
# An integer seed of -1 means "no seed" (decode from the prior mean, deterministic).

common:  # declared by every stage node
  mode: {default: offline, description: "offline (reliable QoS, lockstep acks, nothing dropped) or live (sensor-data QoS, bounded queue, drops counted)"}
  lockstep: {default: true, description: "offline: ack every input frame on /glamr/lockstep/ack once it is taken in, so the bag player never outruns the graph"}
  queue_size: {default: 5, description: "live: input frames kept waiting for the stage; when full the oldest is dropped and counted on /diagnostics"}
  qos_depth: {default: 100, description: "offline: history depth of the reliable subscriptions and publishers (>= the player's lockstep window)"}
  diagnostics_period: {default: 1.0, description: "seconds between /diagnostics messages (rate, latency, queue depth, drops, rejected inputs)"}
  end_idle_timeout: {default: 3.0, description: "after the end of the input stream was announced: flush once nothing arrived for this many seconds, even if frames are missing"}
  exit_on_end: {default: true, description: "offline: exit (status 0) once the stream has ended and the stage is flushed"}
  run_dir: {default: "", description: "folder for the node's start marker; a node that finds its marker there is a restart and rejoins the lockstep run (empty: off)"}
  max_gap_s: {default: 2.0, description: "a step between two frames' header stamps larger than this (s) is a discontinuity of the stream: the first stage cuts tracks and per-person streams there, /diagnostics counts it"}
  torch_threads: {default: 1, description: "torch intra-op threads of this process"}

tracker_hmr:  # stage I: images -> /glamr/observations
  keypoint_format: {default: coco17, description: "2D keypoint set of the observations: coco17 or openpose18"}
  coarse_every: {default: 6, description: "the coarse (HOG) people detector searches one of N vertical strips per frame, the two border strips (where people walk in) twice per cycle: with N = 6 the borders every 4 frames, the others every 8 (new people; docs/stage1.md)"}
  edge_tiles_every: {default: 1, description: "BlazePose's detector on one bottom-edge tile every N frames, for people walking in from below whom HOG does not propose (0: never; docs/stage1.md)"}
  edge_tile_budget_ms: {default: 45.0, description: "a tile visit runs only while the frame's nominal cost stays within this many ms per person found (0: always)"}
  max_people: {default: 20, description: "at most this many people processed per frame"}
  min_pose_score: {default: 0.5, description: "landmark model's pose score needed to accept a person"}
  landmark_model: {default: int8mid, description: "BlazePose landmark model file: int8mid (its middle stages in int8: about 30 % less time per run, landmarks a median 0.6 px of the 256-px ROI from the float ones) or float (all float: a few fewer identity switches on vtest, a 5-9 ms higher p95 cost; docs/stage1.md round 7)"}
  model_dir: {default: "", description: "BlazePose model folder (empty: the default cache)"}
  use_camera_info: {default: true, description: "take the intrinsics from /camera/camera_info when it has arrived (else the default f = sqrt(W^2 + H^2), centred)"}
  camera_motion: {default: true, description: "measure the camera rotation between consecutive images from the background (corners tracked outside the people's boxes, rotation-only RANSAC; glamr_core.perception.camera_motion) and publish it on /glamr/camera_motion for stage IV's E_vo term"}

infiller:  # stage II: /glamr/observations -> /glamr/body_motion
  method: {default: auto, description: "cvae (trained CVAE Transformer), linear, last_pose, or auto (cvae if the weights exist, else linear)"}
  weights: {default: "", description: "infiller checkpoint (empty: glamr_core/weights/infiller.pt)"}
  lag: {default: 10, description: "fixed lag L in frames: frame t is committed once frame t + L has been seen"}
  seed: {default: -1, description: "seed of the CVAE's samples (-1: the prior mean)"}

traj_pred:  # stage III: /glamr/body_motion -> /glamr/trajectories
  method: {default: auto, description: "cvae (trained causal CVAE LSTM), static (no-predictor baseline: people stand still, stage IV moves them), or auto (cvae if the weights exist, else static)"}
  weights: {default: "", description: "causal trajectory checkpoint (empty: glamr_core/weights/traj_causal.pt)"}
  seed: {default: -1, description: "seed of the CVAE's sample (-1: the prior mean)"}
  resample: {default: true, description: "upsample slower streams to the network's 30 fps by an integer factor"}

optimizer:  # stage IV: /glamr/trajectories -> /humans/global_poses, camera, TF, markers, REP-155
  lag: {default: 10, description: "L: a frame is committed once frames up to t + L have been seen"}
  stride: {default: 5, description: "S: the window is re-optimised every S frames"}
  window: {default: 45, description: "W: frames re-optimised per solve"}
  anchor_weight: {default: 0.0, description: "prior weight pulling committed frames inside the window to their committed values"}
  solver: {default: lm, description: "lm (Levenberg-Marquardt) or adam (the paper's first-order solver)"}
  max_iters: {default: 10, description: "LM iterations per window solve (at most)"}
  lambda_2d: {default: 1.0, description: "weight of the 2D reprojection term"}
  lambda_traj: {default: 100000.0, description: "weight of E_traj (world root seen through the camera vs stage I)"}
  lambda_reg: {default: 100.0, description: "weight of E_reg (egocentric trajectory vs stage III)"}
  lambda_cam: {default: 10000.0, description: "weight of E_cam (uprightness + smoothness)"}
  lambda_pen: {default: 100000.0, description: "weight of E_pen (inter-person penetration); 0 disables it"}
  lambda_vo: {default: 10000000000.0, description: "weight of E_vo (extension): relative camera rotation vs the measured one on /glamr/camera_motion; 0 ignores the measurements"}
  vo_hold_weight: {default: 10000000000.0, description: "with measurements: committed cameras still inside the window keep their rotation (weight)"}
  camera_motion: {default: free, description: "free (6-DoF camera, the paper) or rotation_only (camera centre held still: a tripod / pan-tilt head)"}
  camera_motion_wait: {default: 10.0, description: "offline: seconds to wait for a frame's /glamr/camera_motion message when that topic has a publisher (it is published before the frame's observations, so it is normally there)"}
  world_frame: {default: world, description: "frame id of the world (z up) in the outputs and TF"}
  camera_frame: {default: camera, description: "TF child frame of the camera (T_world_camera)"}
  path_length: {default: 1000, description: "most recent poses kept in /glamr/camera_path (0: all, grows without bound)"}
  publish_tf: {default: true, description: "publish /tf: world -> camera and world -> body_<id>"}
  publish_markers: {default: true, description: "publish /glamr/markers (skeleton MarkerArray)"}
  publish_rep155: {default: true, description: "publish /humans/bodies/tracked, /humans/bodies/<id>/roi and /skeleton2d (REP-155)"}
