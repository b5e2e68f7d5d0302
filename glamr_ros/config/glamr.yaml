# GENERATED from the configuration dataclasses (glamr_core/config.py: GlamrConfig;
# glamr_ros/graph/params.py: CommonConfig and each node's own settings;
# glamr_ros/tools/bag_player.py: PlayerConfig; glamr_ros/tools/recorder.py:
# RecorderConfig) by
#   python -m glamr_ros.graph.params --write
# Do not edit: change a field there instead (tests/ros/test_params.py checks this file).
# Use it (or an edited copy) as `--ros-args --params-file FILE`, or override one value
# with `glamr run BAG --param NODE.NAME:=VALUE`. Numbers set to -1 and empty strings
# mean 'none' where the description says so.

tracker_hmr:
  ros__parameters:
    # --- common
    # offline (reliable QoS, lockstep acks, nothing dropped) or live (sensor-data QoS, bounded
    # queue, drops counted).
    mode: offline
    # offline: ack every input frame on /glamr/lockstep/ack once it is taken in, so the bag player
    # never outruns the graph.
    lockstep: true
    # live: input frames kept waiting for the stage; when full the oldest is dropped and counted
    # on /diagnostics.
    queue_size: 5
    # offline: history depth of the reliable subscriptions and publishers (>= the player's
    # lockstep window).
    qos_depth: 100
    # Seconds between /diagnostics messages (rate, latency, queue depth, drops, rejected inputs).
    diagnostics_period: 1.0
    # After the end of the input stream was announced: flush once nothing arrived for this many
    # seconds, even if frames are missing.
    end_idle_timeout: 3.0
    # offline: exit (status 0) once the stream has ended and the stage is flushed.
    exit_on_end: true
    # offline: seconds without input, once every publisher the input topics had is gone, after
    # which the stage ends its stream although no end was announced (an upstream that died without
    # saying so; also when no frame ever came). glamr run --respawn raises it, so that a restarted
    # upstream has time to come back.
    upstream_gone_s: 20.0
    # Folder for the node's start marker; a node that finds its marker there is a restart and
    # rejoins the lockstep run (empty: off).
    run_dir: ''
    # torch intra-op threads of this process.
    torch_threads: 1
    # A step between two frames' header stamps larger than this (s) is a discontinuity of the
    # stream: the first stage cuts tracks and per-person streams there, /diagnostics counts it.
    max_gap_s: 2.0
    # --- tracker_hmr
    # Take the intrinsics from /camera/camera_info when it has arrived (else the default f =
    # sqrt(W^2 + H^2), centred).
    use_camera_info: true
    # offline: seconds the first image waits for /camera/camera_info when that topic has a
    # publisher and none has arrived yet (CameraInfo is a side input: without the wait, whether
    # the first frame got the bag's intrinsics or the default depended on message timing, and that
    # one frame moved the whole run's world frame).
    camera_info_wait: 10.0
    # Measure the camera rotation between consecutive images from the background (corners tracked
    # outside the people's boxes, rotation-only RANSAC; glamr_core.perception.camera_motion) and
    # publish it on /glamr/camera_motion for stage IV's E_vo term.
    measure_camera_rotation: true
    # --- tracker_hmr (GlamrConfig.tracker_hmr)
    # the coarse (HOG) detector covers the frame in this many vertical strips, one per frame, so
    # that every frame costs about the same; each place is searched every
    # ``len(strip_order(coarse_every, border_visits))`` frames or, at the two border strips,
    # ``border_visits`` times as often.
    coarse_every: 6
    # the two border strips (where people enter the view) are visited this many times per cycle,
    # the others once (see ``strip_order``).
    border_visits: 2
    # strips overlap their neighbours by this many px on each side (people up to twice this wide
    # always lie inside one strip).
    strip_overlap: 56
    # a coarse box in which nobody was found is skipped for this many cycles of the strips.
    reject_memory: 2
    # a coarse box whose centre lies in a person already found, whose height matches within this
    # factor, is that person and is not checked (0: only boxes with IoU > 0.5 count as found).
    covered_height_tol: 1.3
    # for this long after a person is lost, the landmark model is also tried on an ROI built from
    # the predicted box (when the detector does not fire).
    box_roi_s: 0.5
    # two candidates are the same person when their limb landmarks lie within this fraction of the
    # person's height of each other (median).
    duplicate_distance: 0.1
    # side of the detector's square crop / coarse box height.
    crop_scale: 1.3
    # second try when the first crop finds nobody (0: none).
    crop_scale_retry: 1.8
    # a coarse box is checked with the landmark model on the box before the detector crops (False:
    # after them). With ``crop_scale_retry=0`` it halved the cost of the checks on vtest and
    # lowered the p95 by 2-4 ms, but found 1-2 fewer boxes and gave 2 more false positives
    # (docs/stage1.md, runs Fb / F); not default.
    coarse_box_first: false
    # side of the detector's crop / predicted box height (known people).
    track_crop_scale: 1.6
    # landmark pose flag needed to accept a person.
    min_pose_score: 0.5
    # which landmark model file (``landmarks.LANDMARK_MODELS``): "int8mid" (the default: the full
    # model without its segmentation output, its middle stages in int8; about 30 % less time per
    # run, landmarks a median 0.6 px of the 256-px ROI from the float ones) or "float" (that model
    # all float). On vtest, over five runs each: the same recall, a p95 cost 5-9 ms lower, a few
    # more identity switches (docs/stage1.md, round 7). ``work_costs`` were fitted with "float".
    landmark_model: int8mid
    # which file BlazePose's person detector on square crops runs
    # (``detector.POSE_DETECTOR_MODELS``): "float" (the default: the fetched file) or "int8mid"
    # (its 28x28 to 7x7 backbone stages and its feature pyramid, ops 15-84, in int8). On an
    # AVX-512 VNNI CPU an int8mid run costs 3.8 instead of 7.1 ms: stage I on the demo bag
    # 14.7-15.1 / 22.5-25.0 ms per person-frame (median / p95) against 15.8-16.7 / 25.2-30.1, and
    # live at 10 Hz 2 instead of 13-14 of 800 frames dropped, latency p95 3.14-3.18 instead of
    # 3.31-3.44 s; on an AVX2-only CPU int8 is no faster. Its detections move less than +-1 grey
    # level of input noise moves the float model's, and vtest's recall is the same (five runs
    # each), but over 26 pairs of bag runs its outputs put the farthest person farther in 19 and
    # jump more often (docs/stage1.md, round 12), so it is not the default: a robot that needs the
    # latency can choose it. ``work_costs`` (a model of the cost, not a clock) were fitted with
    # the float files, so the edge-tile gate visits the same tiles with either.
    pose_detector_model: float
    # the landmark runs on the tracked people's carried-over ROIs (the first and largest part of a
    # frame's work) run on this many interpreters in as many threads (litert releases the GIL
    # while it runs); the results are the same as one after the other (1, the default). On this
    # 2-core machine, 2 made stage I's wall time per person-frame 7 % shorter in process (median
    # 28.5 -> 26.4 ms) for 9 % more CPU (28.5 -> 31.2 ms), and did not speed up the node graph,
    # whose processes already keep both cores busy (real-time factor 0.63 with 1, 0.61 with 2, one
    # run each; docs/stage1.md, round 11); on a robot with idle cores it shortens stage I's
    # latency.
    landmark_workers: 1
    # COCO17 or OPENPOSE18.
    keypoint_format: coco17
    # at most this many people are processed per frame.
    max_people: 20
    # a lost track is searched for around its predicted box for this long (s), at most
    # ``box_roi_s`` without the detector; after that only the coarse detector can bring it back.
    search_lost_s: 0.5
    # that search starts with BlazePose's detector (False, the default: only the ROI built from
    # the predicted box, within ``box_roi_s``; the detector found the lost person in 11 of 247
    # tries on vtest frames 0-399 and cost as much as a landmark run; without it the p95 cost was
    # 7 ms lower, with the same recall, docs/stage1.md).
    search_with_detector: false
    # after the first frame of a loss, a lost track is searched on every this many frames only
    # (spreads the cost; on vtest 2 gave a 2.6 ms lower p95 and 4 fewer boxes of all people found,
    # docs/stage1.md).
    search_every: 1
    # person box = landmark extent padded by (left/right, top, bottom) x height.
    box_pad: [0.03, 0.12, 0.04]
    # a person box at least this wide (x its height) may hold two people side by side (one person
    # walking is up to about 0.45); the landmark model is then tried on its two ends.
    split_aspect: 0.5
    # that split is tried every this many frames (0: never); it costs two landmark runs per wide
    # box.
    split_every: 2
    # a new person found by checking a coarse (HOG) box with BlazePose (two independent detectors
    # agree) gets an id in the frame where it is found, instead of after
    # ``TrackerConfig.min_hits`` frames (other new tracks still wait).
    confirm_coarse: true
    # BlazePose's detector runs on one square tile along the bottom edge every this many frames
    # (0: never), the tiles in ``strip_order`` (the two corner tiles ``border_visits`` times per
    # cycle); a find counts only if its landmarks are taller than wide, and where a find was
    # rejected the tile skips the landmark run for ``reject_memory`` cycles. People walking in
    # from below the image are cut off at first, and HOG, which needs the whole body in its
    # window, does not propose them; the detector keys on the face and upper body.
    edge_tiles_every: 1
    # side of those tiles / image height (the tiles cover the bottom edge side by side,
    # overlapping evenly).
    edge_tile_side: 0.4
    # a scheduled tile visit runs only when this frame's work so far plus the visit and the
    # people's share of the rest of the frame, priced by ``work_costs``, comes to at most this
    # many ms per person found so far (with nobody found the visit runs); 0: every scheduled visit
    # runs. A tile skipped this way keeps its turn. The price is a model, not a clock, so a run
    # stays reproducible: the same input gives the same visits on any machine.
    edge_tile_budget_ms: 45.0
    work_costs:
      # per frame (colour conversion, tracker, bookkeeping).
      frame_ms: 6.0
      # one landmark-model run.
      landmark_ms: 12.0
      # one BlazePose detector run.
      detector_ms: 14.0
      # the coarse detector, per 1000 px of its padded, resized image.
      hog_ms_per_kpx: 0.13
      # per person reported (appearance feature, tracker, camera-frame SMPL).
      person_ms: 3.0
      # fraction of tile visits that also run the landmark model.
      tile_landmark_share: 0.3
    # the landmark model runs on a stable track's carried-over ROI at least every this many frames
    # (1: every frame, as before this setting). A track's period starts at 1, grows by one after
    # each run that finds it stable (pose flag at least ``landmark_stable_score``,
    # ``landmark_stable_hits`` observed frames in a row, the filter's innovation at most
    # ``landmark_max_innovation``, a box narrower than ``split_aspect``) up to this, and drops
    # back to 1 after any run that does not. Each skipped frame also needs the track's predicted
    # box, widened by ``landmark_clearance``, inside the image and clear of every other track's.
    # On a skipped frame the person is reported ``visible=False`` with the filter's box and zero-
    # confidence keypoints (no fresh evidence: stage II fills the frame), and the tracker holds
    # the track (``Track.held``) instead of losing it. 1 (off) by default: on the demo bag 4 held
    # 32 % of the person-frames and cut the median cost 22 %, but stage IV, without evidence on
    # those frames, let the camera centre drift 23 % further and the bodies reproject 14 % worse;
    # 2 held 25 %, cut the median 7 % and the p95 not at all, and moved those figures 5 % and 1 %
    # (docs/stage1.md, round 10).
    landmark_max_period: 1
    # pose flag a run must give for the track's period to grow.
    landmark_stable_score: 0.9
    # observed frames in a row (``Track.hits``; a new or recovered track starts at 1, skipped
    # frames do not count) before a track may be skipped.
    landmark_stable_hits: 3
    # the distance between the last observed box centre and the filter's prediction (box heights,
    # ``Track.innovation``) above which the motion is unusual and the period drops to 1.
    landmark_max_innovation: 0.1
    # a track is skipped only if its predicted box, widened by this x its height on every side,
    # lies inside the image and overlaps no other track's predicted box (people near each other or
    # the border run every frame; tracks lost for longer than ``search_lost_s``, whose boxes
    # drift, do not count).
    landmark_clearance: 0.1
    # which person detector proposes new people on the strips, by its name in ``seams.DETECTORS``
    # ("hog", the default: OpenCV's HOG people detector with ``hog``); a
    # :class:`~glamr_core.perception.seams.PersonDetector`.
    detector: hog
    # which keypoint model finds each person's keypoints, by its name in ``seams.KEYPOINT_MODELS``
    # ("blazepose", the default: BlazePose's detector on crops and its landmark model
    # ``landmark_model``); a :class:`~glamr_core.perception.seams.KeypointModel`. The camera-frame
    # SMPL fit needs its 3D keypoints.
    keypoint_model: blazepose
    # BlazePose model folder (None: the default cache). (empty: none)
    model_dir: ''
    hog:
      # which of OpenCV's two trained linear SVMs: ``"daimler"`` (48x96 window, trained on the
      # Daimler pedestrian set; the person is about 80 % of the window height, so people from
      # about 77 / upscale px tall are found) or ``"inria"`` (64x128 window,
      # ``getDefaultPeopleDetector``, INRIA set; person about 75 % of the window, found from about
      # 96 / upscale px). On the vtest ground truth (people >= 80 px, one full frame each) daimler
      # at 1.0x finds 0.83 of the people in about 54 ms and inria at 1.5x 0.84 in about 213 ms
      # (grey input, one thread; docs/stage1.md).
      window: daimler
      # the frame is resized by this factor first (small people need it with the larger window).
      upscale: 1.2
      # window stride in px of the upscaled image.
      win_stride: 8
      # pyramid scale step.
      scale: 1.15
      # SVM margin threshold (higher: fewer false positives).
      hit_threshold: 1.0
      # drop boxes shorter than this (original px).
      min_height: 50.0
      # a strip is searched with this many px of its neighbouring columns on each side.
      border: 24
      # where the search area meets the image border, the image is padded by this many px (edge
      # pixels repeated), so that windows centred on people at (or cut by) the border fit: a
      # Daimler window's margin is about 10 px at its smallest scale and grows with the scale (on
      # vtest, 48 px instead of 24 found the people walking in at the right edge one frame
      # earlier, at about 8 % more HOG area).
      edge_border: 48
      # run on the grey image (one gradient channel instead of the max over three: about a quarter
      # cheaper, as many people found on vtest).
      gray: true
    tracker:
      # detections at or above this take part in stages 1, 3, 4.
      high_score: 0.6
      # detections between this and ``high_score`` only in stage 2.
      low_score: 0.3
      # minimum score to start a track.
      new_track_score: 0.7
      # IoU gate for stages 1 and 2.
      min_iou: 0.2
      # weight of (1 - similarity) in the stage-1 cost.
      appearance_weight: 0.2
      # minimum appearance similarity to revive a lost track.
      reid_min_similarity: 0.45
      # allowed displacement of a lost person, in body heights per second (the reach is 0.5 +
      # reid_speed x gap body heights from the motion-extrapolated box).
      reid_speed: 1.2
      # weight of the displacement / reach in the re-id cost.
      reid_distance_weight: 0.5
      # re-id cost (1 - similarity + weighted displacement) must be below this.
      reid_max_cost: 0.8
      # a track unseen longer than this (seconds) is dropped for good.
      max_lost_s: 5.0
      # consecutive frames before a tentative track gets an id.
      min_hits: 2
      # EMA momentum of the track's appearance feature.
      feature_momentum: 0.8
    hmr:
      # SMPL-format .npz or official .pkl; None: $GLAMR_SMPL_MODEL, else the project's default
      # self-made model. (empty: none)
      body_model_path: ''
      # Gauss-Newton iterations of the 2D refinement (0: none; 2 by default: on vtest 4 gave the
      # same median limb reprojection to 0.001 px at 0.4 ms more).
      refine_iterations: 2
      # weight (px per radian) of the prior to the IK limb rotations.
      refine_prior: 40.0
      # keypoints below this are ignored by PnP and refinement.
      min_keypoint_confidence: 0.3
      # per-track EMA momentum of the bone lengths.
      shape_momentum: 0.9
      # ridge weight of the betas fit (residuals are relative bone-length errors, so this is about
      # (relative length noise / prior beta std)^2).
      shape_ridge: 0.002

infiller:
  ros__parameters:
    # --- common
    # offline (reliable QoS, lockstep acks, nothing dropped) or live (sensor-data QoS, bounded
    # queue, drops counted).
    mode: offline
    # offline: ack every input frame on /glamr/lockstep/ack once it is taken in, so the bag player
    # never outruns the graph.
    lockstep: true
    # live: input frames kept waiting for the stage; when full the oldest is dropped and counted
    # on /diagnostics.
    queue_size: 5
    # offline: history depth of the reliable subscriptions and publishers (>= the player's
    # lockstep window).
    qos_depth: 100
    # Seconds between /diagnostics messages (rate, latency, queue depth, drops, rejected inputs).
    diagnostics_period: 1.0
    # After the end of the input stream was announced: flush once nothing arrived for this many
    # seconds, even if frames are missing.
    end_idle_timeout: 3.0
    # offline: exit (status 0) once the stream has ended and the stage is flushed.
    exit_on_end: true
    # offline: seconds without input, once every publisher the input topics had is gone, after
    # which the stage ends its stream although no end was announced (an upstream that died without
    # saying so; also when no frame ever came). glamr run --respawn raises it, so that a restarted
    # upstream has time to come back.
    upstream_gone_s: 20.0
    # Folder for the node's start marker; a node that finds its marker there is a restart and
    # rejoins the lockstep run (empty: off).
    run_dir: ''
    # torch intra-op threads of this process.
    torch_threads: 1
    # A step between two frames' header stamps larger than this (s) is a discontinuity of the
    # stream: the first stage cuts tracks and per-person streams there, /diagnostics counts it.
    max_gap_s: 2.0
    # --- infiller (GlamrConfig.infiller)
    # 'cvae' (trained CVAE Transformer), 'linear' (linear interpolation baseline), 'last_pose'
    # (hold baseline), or 'auto': 'cvae' if ``weights`` exists, else 'linear'.
    method: auto
    # Infiller checkpoint; empty = glamr_core/weights/infiller.pt.
    weights: ''
    # Fixed lag L in frames: frame t is committed once frame t + L has been seen.
    lag: 10
    # None = decode from the prior mean (deterministic); an int = seeded samples. (-1: none)
    seed: -1
    # Std (seconds) of a Gaussian smoothing of stage I's body pose over each person's observed
    # frames, within the lag (glamr_core.infiller.smooth_observed_poses; 0 = stage I's pose as it
    # is). Stage I fits every image on its own, so its pose jitters frame to frame; one frame at
    # 30 fps weighs the frames beside it 0.61 and 0.14; below 12 fps (the demo bag's 10) the
    # neighbours are beyond its reach (2.5 std) and nothing changes. Measured (session 22;
    # docs/results/world_frame_session22.md): on the synthetic suites' stage I noise PA-MPJPE of
    # visible frames 47.9 -> 37.2 mm (v2), 48.7 -> 37.6 (held-out kinds), 46.3 -> 36.0 (v1); its
    # cost on clean corpus motion (test split) 2.6 mm mean, 6.7 p90; 2 and 3 frames cost 7.9 / 12
    # mm there and were worse on the suites' G-MPJPE.
    pose_smoothing_s: 0.03333333333333333

traj_pred:
  ros__parameters:
    # --- common
    # offline (reliable QoS, lockstep acks, nothing dropped) or live (sensor-data QoS, bounded
    # queue, drops counted).
    mode: offline
    # offline: ack every input frame on /glamr/lockstep/ack once it is taken in, so the bag player
    # never outruns the graph.
    lockstep: true
    # live: input frames kept waiting for the stage; when full the oldest is dropped and counted
    # on /diagnostics.
    queue_size: 5
    # offline: history depth of the reliable subscriptions and publishers (>= the player's
    # lockstep window).
    qos_depth: 100
    # Seconds between /diagnostics messages (rate, latency, queue depth, drops, rejected inputs).
    diagnostics_period: 1.0
    # After the end of the input stream was announced: flush once nothing arrived for this many
    # seconds, even if frames are missing.
    end_idle_timeout: 3.0
    # offline: exit (status 0) once the stream has ended and the stage is flushed.
    exit_on_end: true
    # offline: seconds without input, once every publisher the input topics had is gone, after
    # which the stage ends its stream although no end was announced (an upstream that died without
    # saying so; also when no frame ever came). glamr run --respawn raises it, so that a restarted
    # upstream has time to come back.
    upstream_gone_s: 20.0
    # Folder for the node's start marker; a node that finds its marker there is a restart and
    # rejoins the lockstep run (empty: off).
    run_dir: ''
    # torch intra-op threads of this process.
    torch_threads: 1
    # A step between two frames' header stamps larger than this (s) is a discontinuity of the
    # stream: the first stage cuts tracks and per-person streams there, /diagnostics counts it.
    max_gap_s: 2.0
    # --- traj_pred (GlamrConfig.traj_pred)
    # 'cvae' (trained CVAE LSTM: the causal net streaming, the bidirectional one in batch),
    # 'static' (the no-predictor baseline: every person stands upright where they are, the
    # optimiser moves them), 'camera_frame' (the "without trajectory predictor" ablation: stage
    # I's camera-frame root under a static, level camera), or 'auto': 'cvae' if ``weights``
    # exists, else 'static'.
    method: auto
    # Causal trajectory checkpoint (streaming); empty = glamr_core/weights/traj_causal.pt.
    weights: ''
    # Trajectory checkpoint of the batch reference (non-causal: whole tracks at once); empty =
    # glamr_core/weights/trajectory.pt (the paper's bidirectional net) if it exists, else the
    # causal net of ``weights``.
    batch_weights: ''
    # None = the prior mean (deterministic); an int = a seeded sample. (-1: none)
    seed: -1
    # Upsample slower input to the network's 30 fps by an integer factor (glamr_core.stages).
    resample: true

optimizer:
  ros__parameters:
    # --- common
    # offline (reliable QoS, lockstep acks, nothing dropped) or live (sensor-data QoS, bounded
    # queue, drops counted).
    mode: offline
    # offline: ack every input frame on /glamr/lockstep/ack once it is taken in, so the bag player
    # never outruns the graph.
    lockstep: true
    # live: input frames kept waiting for the stage; when full the oldest is dropped and counted
    # on /diagnostics.
    queue_size: 5
    # offline: history depth of the reliable subscriptions and publishers (>= the player's
    # lockstep window).
    qos_depth: 100
    # Seconds between /diagnostics messages (rate, latency, queue depth, drops, rejected inputs).
    diagnostics_period: 1.0
    # After the end of the input stream was announced: flush once nothing arrived for this many
    # seconds, even if frames are missing.
    end_idle_timeout: 3.0
    # offline: exit (status 0) once the stream has ended and the stage is flushed.
    exit_on_end: true
    # offline: seconds without input, once every publisher the input topics had is gone, after
    # which the stage ends its stream although no end was announced (an upstream that died without
    # saying so; also when no frame ever came). glamr run --respawn raises it, so that a restarted
    # upstream has time to come back.
    upstream_gone_s: 20.0
    # Folder for the node's start marker; a node that finds its marker there is a restart and
    # rejoins the lockstep run (empty: off).
    run_dir: ''
    # torch intra-op threads of this process.
    torch_threads: 1
    # A step between two frames' header stamps larger than this (s) is a discontinuity of the
    # stream: the first stage cuts tracks and per-person streams there, /diagnostics counts it.
    max_gap_s: 2.0
    # --- optimizer
    # offline: seconds to wait for a frame's /glamr/camera_motion message when that topic has a
    # publisher (it is published before the frame's observations, so it is normally there).
    camera_motion_wait: 10.0
    # Frame id of the world (z up) in the outputs and TF.
    world_frame: world
    # TF child frame of the camera (T_world_camera).
    camera_frame: camera
    # Most recent poses kept in /glamr/camera_path (0: all, grows without bound).
    path_length: 1000
    # Publish /tf: world -> camera and world -> body_<id>.
    publish_tf: true
    # Publish /glamr/markers (skeleton MarkerArray).
    publish_markers: true
    # Publish /humans/bodies/tracked, /humans/bodies/<id>/roi and /skeleton2d (REP-155).
    publish_rep155: true
    # A person's /humans/bodies/<id>/ publishers (roi, skeleton2d, joint_states, each holding a
    # transient-local history) are destroyed once the person has been absent from the outputs for
    # this many seconds of image time (and 2 s of wall time since their last message); they come
    # back if the id does. Without it a long run keeps every person ever seen (0: never).
    person_topic_retire_s: 10.0
    # Use the robot's /tf and /tf_static as camera evidence (AbsolutePose, E_abs): when they
    # connect ``fixed_frame`` to the images' frame_id at the first frame, every output is in
    # ``fixed_frame`` and the camera's own TF is not republished (REP-105); otherwise the outputs
    # are in ``world_frame`` as without TF.
    use_tf: true
    # The robot's fixed frame (REP-105: odom, or map with localisation; z up, the floor at z = 0)
    # that TF connects to the camera.
    fixed_frame: odom
    # Trust in the TF camera position: standard deviation per axis, metres.
    tf_sigma_translation: 0.1
    # Trust in the TF camera tilt (an IMU-backed roll / pitch): standard deviation, degrees.
    tf_sigma_roll_pitch_deg: 1.0
    # Trust in the TF camera heading (odometry yaw drifts): standard deviation, degrees.
    tf_sigma_yaw_deg: 2.0
    # Parent of the body_<id> TF frames: 'world' (the output frame: fixed_frame with TF, else
    # world_frame) or 'sensor' (the images' frame, as REP-155 asks).
    body_tf_parent: world
    # Seconds stage IV waits for TF covering a frame's stamp when another node publishes /tf
    # (offline; live waits at most 0.1 s).
    tf_wait: 2.0
    # --- optimizer (GlamrConfig.optimizer)
    causal:
      # L: a frame is committed once frames up to t + L have been seen.
      lag: 10
      # S: the window is re-optimised every S new frames.
      stride: 5
      # W: frames re-optimised per solve (committed ones included, anchored); the two frames
      # before the window are frozen and couple to it.
      window: 45
      # Weight of the prior pulling a committed frame that is still inside the window towards its
      # committed camera / root (6D rotation and metres, squared). 0 by default: any stiffness re-
      # introduces the drift of freezing, and it does not reduce the frame-to-frame jumps of the
      # committed stream (docs/optimizer.md, "Why the defaults").
      anchor_weight: 0.0
      # Replaces EnergyWeights.reg_hidden_factor in the causal windows. 1 (the paper's uniform
      # E_reg): the window commits frames of a gap before the gap's end is observed, so a cheap
      # path there only lets the last ``lag`` frames of the gap kink when the person reappears
      # (docs/optimizer.md, "Why the defaults").
      reg_hidden_factor: 1.0
      # Replaces EnergyWeights.lambda_2d_centre in the causal windows: E_2D's per-person offset
      # (each body on its image rays). With ``lambda_2d_size`` it brings the committed output near
      # stage I's 2D keypoints (the demo bag: 16.0 / 34.4 px median / p90 without, 6.2 / 14.4 with
      # at session 13). The strongest tie the committed roots' smoothness allows: a stronger one
      # passes the keypoints' noise to the roots at commit boundaries
      # (test_world_frame_continuous_across_window_boundaries: 10 mm above the truth's largest
      # second difference allowed; 8.3 mm at 100, 9.6 at 150, 10.4 at 200, 14.0 at 1000). 100
      # before session 19; 150 moved the demo from 5.55 / 12.6 to 4.8 / 10.6 px and a tilt + pan
      # vtest bag from 7.5 / 21.9 to 7.2 / 21.8 px (docs/optimizer.md, session 19).
      lambda_2d_centre: 150.0
      # Replaces EnergyWeights.lambda_2d_size in the causal windows: E_2D's size cue (the depth at
      # which stage I's body looks as large as it does). Without it the offset term alone lets the
      # scene shrink (the demo's people at 0.57x stage I's depth).
      lambda_2d_size: 100000.0
      # Replaces ``lambda_2d_centre`` in a window whose every frame has an absolute camera pose (a
      # robot's TF). The offset term keeps the bodies on their image rays while the camera's pitch
      # is solved from the people; with the camera known, E_2D does that already, and the offset's
      # pull on each person's mean keypoint residual moves the root with stage I's pose and size
      # errors (suite v2 with TF, exact camera: committed roots of visible people 0.21 -> 0.12 m
      # median; docs/optimizer.md, session 17). None = ``lambda_2d_centre`` everywhere. (-1: none)
      lambda_2d_centre_with_pose: 0.0
      # A committed frame whose camera rotation was measured (E_vo's RelativeRotation, relative to
      # the frame before, itself committed) is committed with exactly that rotation after the
      # previous committed camera, where the solve kept it within ``vo_sigma`` (6D) of the
      # measurement (a measurement the robust kernel rejected keeps the solved rotation). Without
      # it, the people's pull leaves each new frame a small bias off the measurement (E_vo is
      # soft), the hold of committed cameras (vo_hold_weight) integrates it, and the committed
      # rotation drifts: 0.65 deg median on the demo bag (0.003 deg per frame, the measurement
      # itself is good to 0.0025). The people and the camera centre stay the solve's; the rotation
      # changes by the bias since the last commit (hundredths of a degree). Frames with an
      # absolute pose (TF) keep the solve's camera.
      commit_measured_rotation: true
      # A person seen again after frames without an observation (stage II invented the motion in
      # between) whose extrapolated root lies more than this angle (degrees, seen from the camera
      # centre) off the ray of stage I's root is moved onto stage I's camera-frame root (xy and
      # heading) for the warm start; the uncommitted frames of the hidden stretch move with it,
      # ramped from the last committed or visible frame, and E_reg's steps through them weigh
      # ``reentry_gap_reg_factor``, so the window bends the invented path into the observation.
      # Without it the robust 2D kernels (``centre_sigma`` 30 px, ``kp_sigma`` 100 px) treat the
      # new observations as outliers and the person stays where the invented path put them: on a
      # fast-panning vtest bag people coming back into view were committed 200-570 px from their
      # keypoints (reprojection median / p90 15.4 / 283 px; 7.8 / 23.7 with it). 3 deg is about 30
      # px at a 600 px focal, the offset kernel's scale; 6 and 10 deg kept less of the gain. Only
      # on frames whose camera is known without the people (a TF pose, or a measured rotation
      # about a held centre): where the camera is fitted to the people themselves, moving a person
      # onto it made the synthetic suite's one-person sequences worse. With TF on suite v2: causal
      # G-MPJPE 921.5 -> 924.3 mm, W-MPJPE-100 541.9 -> 538.2. docs/optimizer.md, session 16. A
      # person seen again on a frame without such a camera (one frame whose image could not decide
      # that the centre held) is checked on the next frame with one while they stay visible
      # (session 20: on the fast-pan bag one such re-entry left a person 9 m off their keypoints,
      # 664 px, for the rest of the run). 0 disables it.
      reentry_reanchor_deg: 3.0
      # Walking reach of a person seen again (``reentry_reanchor_deg``): this speed times the time
      # since they were last seen (a frame of the window), plus ``reentry_reach_m``. Out of reach,
      # they are taken for someone else: from that frame on their inputs are a new person with the
      # id ``<id>#<k>`` (glamr_core.types.split_origin), placed at stage I's root, and the old
      # id's hidden stretch keeps its own path and ends. Out of reach means: no point of stage I's
      # ray (the bearing of the return) is within reach of where they were last seen, or both
      # stage I's root and the point of that ray at the distance their image size gives (the RMS
      # spread of the keypoints shared with their last sight) are out of reach. Either distance
      # alone jumps by 25-45 % between frames for a small person (the demo: stage I 15.1 m, then
      # 8.6 m on a return half a second later at the same box height; another track's keypoint
      # spread 24 % smaller at the same stage I depth), and judged on one alone the same person
      # was split off. Stage I's re-identification gates in the image; on the fast-pan vtest bag a
      # wrong one made one id cover 23 m in 3.5 s (track 6: 11.8 m deep, then 32.4 m, its keypoint
      # spread half as large), its committed hidden frames stepping by up to 25 m. 0 = never split
      # (before session 24).
      reentry_reach_mps: 2.5
      # See ``reentry_reach_mps``.
      reentry_reach_m: 2.0
      # Multiplier of E_reg's steps into the re-anchored frames of ``reentry_reanchor_deg`` (the
      # invented stretch and the first frame seen again): their planar step (dx, dy, heading
      # change; height and tilt keep their weight). At 1 the invented path's shape pulls the
      # person back off the observation (fast pan 11.9 / 71.0 px); 0.1: 8.0 / 23.3; 0.01: 7.8 /
      # 23.7.
      reentry_gap_reg_factor: 0.01
      # How the window moves a person through frames without an observation after they were seen.
      # "constant_velocity": E_reg's planar step (dx, dy, heading change) of each such frame is
      # the person's world velocity at their last visible frame (a line fit over
      # ``hidden_velocity_span_s``), heading held; height, tilt and body pose stay stage II /
      # III's. "stage3": stage III's psi, as the paper (its batch method interpolates between the
      # observations around a gap; the causal window has only the past, and stage II / III's
      # invented walk went 4.7 m wrong after 120 hidden frames, farther than holding the person
      # still). Suite v2 with the exact camera, root xy median / p90 after 31-60 hidden frames:
      # 1.01 / 1.79 m with stage3, 0.31 / 0.71 with a constant velocity; after 61-120: 1.97 / 4.28
      # and 0.62 / 1.37 (docs/optimizer.md, session 18).
      hidden_motion: constant_velocity
      # ``hidden_motion`` "constant_velocity" only on frames with an absolute camera pose (a
      # robot's TF); stage III's psi on the others. Measured (causal G-MPJPE, 600 frames, session
      # 18): with TF, v2 +0.3 %, held-out kinds -3 %, v1 -14 %; where the camera is fitted to the
      # people, v2 -20 % but held-out kinds +10 % and v1 +37 %, so it is not used there. Likely
      # cause (one sequence traced): without camera evidence there is no re-entry re-anchoring,
      # and a person extrapolated far off stays there after being seen again (v1 pan_2p: 15-18 m).
      hidden_motion_needs_pose: true
      # Seconds of the person's track before they were last seen over which the velocity of
      # ``hidden_motion`` is fitted (within the current segment).
      hidden_velocity_span_s: 0.5
      # m/s cap of that velocity (a brisk walk is 1.5-2 m/s), against a fit over a few frames of
      # depth noise.
      hidden_max_speed: 2.5
      solver:
        # "lm" = Levenberg-Marquardt / IRLS on the banded normal equations (default); "adam" = the
        # paper's first-order Adam (for comparison).
        method: lm
        # LM: maximum accepted + rejected iterations.
        max_iters: 10
        # LM: stop when an accepted step lowers the energy by less than this fraction.
        rel_tol: 0.0001
        # LM: initial damping mu (relative to the diagonal of J^T J).
        damping_init: 0.0001
        # Adam: iterations (paper: 500).
        adam_iters: 500
        # Adam: learning rate on the tangent-space increments (paper: 1e-3).
        adam_lr: 0.001
        # E_pen is only evaluated for pairs of people whose pelvises are closer than this (m) at
        # the start of a solve.
        pen_gate_m: 1.5
        # Threads the BLAS library (OpenBLAS under numpy / scipy) may use during a solve; None
        # leaves the library's setting. 1 by default: threaded BLAS on these small banded systems
        # is orders of magnitude slower under load (docs/optimizer.md, "Why the defaults"). (-1:
        # none)
        blas_threads: 1
    weights:
      # Weight of the robust 2D reprojection term E_2D (pixels^2 after the kernel).
      lambda_2d: 1.0
      # Weight of E_traj: the world root, seen through the camera, vs stage I's camera-frame root.
      lambda_traj: 100000.0
      # Weight of E_reg: the optimised egocentric trajectory vs stage III's prediction.
      lambda_reg: 100.0
      # Weight of E_cam (uprightness + rotation / translation smoothness).
      lambda_cam: 10000.0
      # Weight of E_pen (sphere overlap between different people, metres^2). 0 disables it.
      lambda_pen: 100000.0
      # Weight of E_2D's per-person offset (an extension beyond the paper; 0 here, the batch
      # reference keeps the paper's energy; the causal windows use CausalConfig.lambda_2d_centre):
      # the confidence-weighted mean over a person's keypoints of the reprojection residual
      # (pixels), squared, under a Geman-McClure kernel of scale ``centre_sigma``
      # (energy.res_2d_centre). It puts each body on its image rays without making the body's size
      # decide its depth.
      lambda_2d_centre: 0.0
      # Geman-McClure scale of the offset term, pixels (None = least squares). (-1: none)
      centre_sigma: 30.0
      # Weight of E_2D's size cue (an extension beyond the paper; 0 here, the causal windows use
      # CausalConfig.lambda_2d_size): the log of a body's projected image size over its observed
      # size (keypoints' weighted RMS spread about their centroid), squared, under a Geman-McClure
      # kernel of scale ``size_sigma`` (energy.res_2d_size): the depth at which stage I's body
      # looks as large as it does, without the body's orientation or pose errors pulling on the
      # root as the full E_2D would.
      lambda_2d_size: 0.0
      # Geman-McClure scale of the size term (log size ratio; None = least squares). (-1: none)
      size_sigma: 1.0
      # E_traj rotation weight w_r on the 6D difference of camera-frame root orientations. 0.3 (1
      # before session 16): stage I's orientations of small, distant people lean towards the
      # camera as a group, and at 1 that lean set the camera's pitch (the demo bag: 12.3 deg
      # against the 17.8 deg of stage I's own feet; people reprojected 7.8 / 18.5 px median / p90
      # off their keypoints, 6.1 / 13.0 at 0.3; 5.6 / 12.6 with the re-entry re-anchoring of
      # CausalConfig.reentry_reanchor_deg too); at 0.3: 14.5 deg. The synthetic suites (600
      # frames, causal G-MPJPE): v2 -4.0 %, held-out kinds -3.1 %, v1 +1.6 %; 0.1 was better on
      # the demo, v2 and held-out, but v1 +16 % (docs/optimizer.md, session 16).
      traj_w_rot: 0.3
      # E_traj translation weight w_t (paper: 0, camera-frame depth from HMR is too noisy).
      traj_w_trans: 0.0
      # E_traj depth weight (an extension beyond the paper): the relative error ``(z_cam - z_hmr)
      # / z_hmr`` of the root's depth seen through the camera against stage I's camera-frame root,
      # squared, under a Geman-McClure kernel of scale ``depth_sigma``. The along-ray tie the
      # paper's w_t = 0 leaves out (energy.res_depth).
      traj_w_depth: 0.0
      # Geman-McClure scale of the depth term (relative depth error; None = least squares). (-1:
      # none)
      depth_sigma: 0.3
      # Geman-McClure scale on each E_traj residual component (6D units); None = plain least
      # squares (the paper). 0.5 (about 30 deg) downweights stage I's front/back orientation flips
      # (docs/optimizer.md, "Why the defaults"). (-1: none)
      traj_sigma: 0.5
      # E_reg weights for (dx, dy, z, dphi, eta); the residuals are scaled by ``fps_scale``.
      w_psi: [3.0, 10.0, 10000.0, 5.0, 10000.0]
      # Multiplier of the E_reg weights at frames where the person is not visible: stage II
      # invented the body motion there, so stage III's path through a gap is a weak guess, and a
      # low weight lets the observations at both ends of the gap bend it (1 = the paper). The
      # causal smoother uses its own value (CausalConfig.reg_hidden_factor): it commits a gap's
      # frames before the gap's end is seen. Chosen on validation draws of suite v2
      # (docs/optimizer.md, "Why the defaults").
      reg_hidden_factor: 0.03
      # Frames over which the hidden-frame E_reg weight falls from 1 to ``reg_hidden_factor`` with
      # the distance d to the person's nearest visible frame in the window: ``f + (1 - f) exp(-d /
      # ramp)`` (the invented motion is surer near the observations). 0 = a step: every hidden
      # frame weighs ``reg_hidden_factor`` (the default; ramps were worse on the validation draws:
      # docs/optimizer.md, "Why the defaults").
      reg_hidden_ramp: 0.0
      # Egocentric residuals are multiplied by this (per-frame steps -> per-second), as in the
      # reference code.
      fps_scale: 30.0
      # Uprightness: energy cam_w_up * (1 + <C_y, Z>) per frame (C_y = camera y axis = image down,
      # so an upright camera has <C_y, Z> = -1 and costs 0).
      cam_w_up: 1.0
      # Camera rotation smoothness: squared second difference of the 6D of R_world_cam, times
      # fps^2, per frame.
      cam_w_rot_acc: 0.01
      # Camera translation smoothness: squared second difference of the camera centre (m), times
      # fps^2, per frame.
      cam_w_trans_acc: 0.01
      # Optional first-order (velocity) rotation smoothness, times fps (the reference code's
      # form); 0 by default because it biases towards a static camera.
      cam_w_rot_vel: 0.0
      # Optional first-order camera-centre smoothness, times fps; 0 by default (see above).
      cam_w_trans_vel: 0.0
      # Multiplier of the camera acceleration weights at frames where nobody is visible (< 1 lets
      # the camera re-lock with a bend inside an unobserved stretch instead of dragging the
      # people). 1: with the learned stage III, whose path through a long gap reads invented
      # motion, a camera that stays smooth through the gap is the better guess (docs/optimizer.md,
      # "Why the defaults").
      cam_gap_factor: 1.0
      # First-difference penalty (times fps) on the camera at frames where nobody is visible: the
      # paper's "hold the last value when nobody is visible" as a prior, so that a gap without
      # observations does not extrapolate the camera at constant velocity. 0 by default: a real
      # camera keeps moving while nobody is visible (docs/optimizer.md, "Why the defaults").
      cam_w_hold: 0.0
      # Geman-McClure scale in pixels for E_2D (reference code: 100).
      kp_sigma: 100.0
      # Keypoints with confidence below this are ignored (reference code: 0.3).
      kp_min_conf: 0.3
      # Weight holding the first person's start xy (m^2) and heading (rad^2) at their initial
      # values: the energy is invariant to moving the whole scene in xy / yaw, this fixes it.
      gauge_weight: 1000000.0
      # "egocentric" = the paper's E_reg on psi; "global" = the Table-5 ablation that regularises
      # the global 6-DoF root (velocity and absolute rotation) instead.
      trajectory_space: egocentric
      # Weight of E_vo (an extension beyond the paper, as SLAHMR / TRAM use image-based camera
      # motion): ``|6D(R_world_cam(t-1)^T R_world_cam(t)) - 6D(D_t)|^2`` per frame with a measured
      # background rotation D_t (glamr_core.types.CameraDelta, stage I's
      # glamr_core.perception.camera_motion). On whenever frames carry measurements (image input);
      # observation-level input has none, so the term is absent there. 0 disables it. Stiff,
      # because the people's 2D / trajectory terms pull the camera with forces that only a stiff
      # term resists, and the measurement is far better than they are (docs/optimizer.md, "Why the
      # defaults").
      lambda_vo: 10000000000.0
      # Geman-McClure scale on each E_vo residual component (6D units, about 2 deg): a wrong
      # measurement (a cut, a moving background) is downweighted; None = plain least squares. (-1:
      # none)
      vo_sigma: 0.05
      # Causal smoother with measurements in the window: a committed frame that is still inside
      # the window keeps its committed camera rotation (6D, squared, this weight). Without it each
      # solve may turn the whole (rigidly measured) camera chain against the people, and the
      # committed stream, a concatenation of solves, jumps by that turn. 0 disables it.
      vo_hold_weight: 10000000000.0
      # Weight of the held-centre camera evidence (glamr_core.optimizer.evidence.CentreHold; the
      # optimizer's ``camera_dof: rotation_only`` adds it to every frame): energy lambda_cam *
      # cam_w_fixed_centre * fps^2 |c_t - c_{t-1}|^2 per frame (camera centre steps, metres). 100
      # (1 before session 13): with E_2D's offset and size terms in the causal windows, 1 let the
      # people's rays move a held camera 0.35 m in a 30-frame test scene; 100 holds it to 4 mm.
      cam_w_fixed_centre: 100.0
      # Weight of E_abs, the camera pose from a robot's TF (glamr_core.optimizer.evidence.
      # AbsolutePose): ``lambda_abs * e^T Sigma^-1 e`` per frame with that evidence (e: the pose
      # error, whitened by the evidence's covariance, so a one-sigma error costs lambda_abs). Only
      # frames with TF have the term. 0 ignores the poses' energy (they still place the world).
      lambda_abs: 1000000.0
    # Per-frame factor of an infilled person's confidence since their last observation.
    confidence_decay: 0.95
    # Scale each 2D keypoint's confidence by the reliability weight of its SMPL-derived point
    # (glamr_core.keypoints.keypoint_weights: points approximated from joints count less).
    keypoint_weights: true
    # 'auto' = a 6-DoF camera whose centre holds still at the frames where stage I's image
    # measurement says it did not move (CameraDelta.centre 'still': rotation-only vs general two-
    # view model selection on the background, glamr_core.perception.camera_motion); 'free' = the
    # paper's 6-DoF camera, the image verdict ignored; 'rotation_only' = the camera centre holds
    # still at every frame (a tripod, a pan-tilt head, a robot standing), whatever the image says.
    # A held frame gets a CentreHold camera evidence item (glamr_core.optimizer.evidence; its
    # weight EnergyWeights.cam_w_fixed_centre).
    camera_dof: auto
    batch_solver:
      # "lm" = Levenberg-Marquardt / IRLS on the banded normal equations (default); "adam" = the
      # paper's first-order Adam (for comparison).
      method: lm
      # LM: maximum accepted + rejected iterations.
      max_iters: 200
      # LM: stop when an accepted step lowers the energy by less than this fraction.
      rel_tol: 1.0e-05
      # LM: initial damping mu (relative to the diagonal of J^T J).
      damping_init: 0.0001
      # Adam: iterations (paper: 500).
      adam_iters: 500
      # Adam: learning rate on the tangent-space increments (paper: 1e-3).
      adam_lr: 0.001
      # E_pen is only evaluated for pairs of people whose pelvises are closer than this (m) at the
      # start of a solve.
      pen_gate_m: 1.5
      # Threads the BLAS library (OpenBLAS under numpy / scipy) may use during a solve; None
      # leaves the library's setting. 1 by default: threaded BLAS on these small banded systems is
      # orders of magnitude slower under load (docs/optimizer.md, "Why the defaults"). (-1: none)
      blas_threads: 1
    # Calibration factor of the published root-position covariance (HumanPose position_covariance
    # = this x the residual variance x the root block of stage IV's inverse normal matrix,
    # glamr_core.optimizer.uncertainty, + ``covariance_floor_m``^2 I, + the hidden growth
    # ``covariance_hidden_growth_mps``); fitted with the floor on pan_1p, orbit_1p, walk_2p of the
    # synthetic suite v2 with TF by ``glamr bench-uncertainty``
    # (docs/results/uncertainty_calibration.md; refitted in session 13 for the causal windows'
    # E_2D offset / size terms: 0.141 / 0.17 m before).
    covariance_scale: 0.126
    # Standard deviation (m) added in quadrature on each axis of the published root-position
    # covariance (+ this^2 I): the error the normal equations cannot see (monocular depth, stage
    # III's bias, conditioning on frozen frames); fitted with ``covariance_scale``.
    covariance_floor_m: 0.18
    # Growth (m/s) of the published root-position standard deviation on each horizontal axis
    # (world x, y) while a person is not seen: + (this x time_since_seen)^2 on the x and y
    # diagonal of a hidden person-frame (a person extrapolated at a velocity known to about this
    # much). Without it (before session 19) the causal ellipses of people hidden for over 2 s held
    # 4-18 % of their errors within 2 sigma (suite v2 with TF, held-out sequences): the causal
    # windows condition on their frozen frames, so their normal equations do not see how far a
    # hidden person drifted. 0.2 is the growth of ``glamr bench-uncertainty``'s scale + floor +
    # growth fit on the fit sequences; the scale and the floor were kept, so the term only adds
    # variance to hidden frames and no ellipse got smaller
    # (docs/results/uncertainty_calibration.md). 0 = off.
    covariance_hidden_growth_mps: 0.2
    # An observed person-frame's published confidence is stage I's times a factor falling linearly
    # from 1 to 0 as its committed body's distance from its own 2D keypoints (median keypoint,
    # glamr_core.figures.off_evidence_share) grows from the first to the second share of its box
    # height; a hidden person-frame's carries the factor of their last observed one. A planner
    # then sees which placements the image contradicts (on a zoomed vtest bag, tracks seen once at
    # the image border, their depth misjudged, sat 230-740 px off their keypoints with stage I's
    # confidence 0.86-0.99). The demo bag's bodies: 0.09 median, 0.18 p90, 1.9 % over 0.25.
    confidence_fit: [0.25, 0.5]
    # Where the batch reference's LM starts (glamr_core.optimizer.config.BatchInit): 'paper' (the
    # paper's initialisation), 'causal' (the fixed-lag smoother's result), 'best' (LM from both,
    # the lower final energy kept; docs/optimizer.md) or 'auto' ('causal' where the camera has a
    # pose from TF, else 'best': with TF, 'best' picked a hidden person's heading winding by a
    # margin of 1e-4 of the energy; suite v2 with TF 644.2 -> 461.3 mm).
    batch_init: auto

bag_player:
  ros__parameters:
    # --- bag_player
    # Bag directory (with metadata.yaml) or .mcap file (required).
    bag: ''
    # Playback speed factor: 1.0 real time, 2.0 twice as fast, 0 as fast as possible.
    rate: 1.0
    # Seconds to skip from the bag's first message.
    start_offset: 0.0
    # Seconds to play from the start offset; 0 plays to the end.
    duration: 0.0
    # Play the bag again and again until stopped.
    loop: false
    # With loop: each pass's header stamps (and log times, /clock) continue after the last pass's:
    # offset by the pass's duration plus one frame period, so a graph takes the looped bag as one
    # long stream; false repeats the recorded stamps in every pass.
    loop_restamp: true
    # Topics to play (bag names, before remapping); empty plays all.
    topics: []
    # Topic renames as '/from:=/to'.
    remap: []
    # Topic (bag name) whose messages are the frames counted and flow-controlled; if the bag lacks
    # it, the first Image or CompressedImage topic is used.
    frame_topic: /camera/image_raw
    # Offline lockstep: wait for consumers' acks on /glamr/lockstep/ack.
    lockstep: false
    # Lockstep: most frames in flight (<= consumers' queue depth, 100).
    lockstep_window: 4
    # Lockstep: how many distinct consumers must ack each frame.
    lockstep_consumers: 1
    # Lockstep: seconds without room in the window before giving up (exit 1).
    ack_timeout: 60.0
    # Before playing, wait until the frame topic has this many matched subscriptions (0: lockstep
    # waits for lockstep_consumers; set it when the consumers are a chain of stages of which only
    # the first subscribes to the frame topic).
    wait_subscribers: 0
    # Before playing, wait for the ready declarations (/glamr/lockstep/ready) of this many
    # consumers, then until every topic they declared has one matched subscription per declaring
    # consumer; -1: lockstep_consumers with lockstep, else 0 (no handshake).
    ready_consumers: -1
    # QoS reliability of the played topics: 'reliable' (offline, nothing lost) or 'best_effort'
    # (live mode: slow subscribers drop messages; not with lockstep).
    qos: reliable
    # Seconds to wait for subscribers before giving up (exit 1).
    wait_timeout: 30.0
    # Seconds the start-up handshake waits for the consumers (0: ``wait_timeout``); larger when
    # the player starts beside a graph that is still loading its models (``glamr run``).
    start_timeout: 0.0
    # Play a bag whose header stamps go backwards (warn instead of refusing).
    allow_non_monotonic: false
    # Publish /clock.
    clock: true
    # Play images in encodings glamr_core.imageconv cannot decode (refused by default).
    any_encoding: false
    # History depth of the reliable publishers.
    qos_depth: 100
    # Offline pacing (empty: off): a topic whose messages' header stamps are the frames the graph
    # has finished (glamr run: /humans/global_poses); at most pace_window frames are sent beyond
    # the newest stamp seen there, so a later stage slower than the first (which alone acks,
    # lockstep) cannot pile up an unbounded input queue (memory grew without bound).
    pace_topic: ''
    # Pacing: the message type of pace_topic (its first field is a std_msgs/Header).
    pace_type: glamr_msgs/msg/HumanPoseArray
    # Pacing: most frames sent beyond the newest finished one; more than the graph's total lag in
    # input frames plus lockstep_window, or the stream cannot finish.
    pace_window: 150
    # Pacing: seconds without progress on pace_topic after which the next frame is sent anyway (a
    # graph that finishes nothing, every frame rejected, must not stall the run).
    pace_timeout: 10.0

recorder:
  ros__parameters:
    # --- recorder
    # Output bag directory (must not exist; required).
    out: ''
    # Topics to record; empty records every topic discovered (less ROS internals).
    topics: []
    # Topic whose messages are the frames (counted, acked in lockstep).
    frame_topic: /camera/image_raw
    # Ack each frame on /glamr/lockstep/ack after writing it.
    lockstep: false
    # Log time of a message: 'receive' (node clock on arrival) or 'header' (its header stamp).
    log_time: receive
    # Stop when the player's done message is in and its counts are met.
    stop_on_done: true
    # After the done message: stop when nothing arrived for this many seconds.
    idle_timeout: 3.0
    # Stop after this many seconds without any message (0: never).
    max_idle: 0.0
    # Stop once this many frames are recorded (0: off).
    expected_frames: 0
    # Seconds between looks at the ROS graph for new topics.
    discovery_period: 0.2
    # Subscription history depth.
    qos_depth: 100
    # A per-person topic (/humans/bodies/<id>/...) without any publisher for this many seconds is
    # unsubscribed (stage IV retires a person's publishers after the person left; its messages are
    # in the bag; it is subscribed again if it comes back). 0: never.
    person_topic_idle_s: 10.0
    # 'reliable' (offline: a shortfall against the player's counts is an error) or 'best_effort'
    # (live: every topic subscribed best-effort, shortfalls counted as drops on /diagnostics).
    qos: reliable
