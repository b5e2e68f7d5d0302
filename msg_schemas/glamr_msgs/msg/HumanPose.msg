# Stage IV output: one person's SMPL body in the world frame (z up, REP-103).
# See PersonObservation.msg for the SMPL joint order.

# Stable per-person id (same as the track id; the TF frame is body_<id>).
string id
# True when the person was visible in this frame; false when the pose was infilled.
bool observed
# Confidence in [0, 1] (decays through long occlusions).
float32 confidence
# SMPL body pose: 23 joints x axis-angle (radians).
float32[69] body_pose
# Root (pelvis) orientation in the world frame, axis-angle (radians).
float32[3] root_orient
# Pelvis joint position in the world frame, metres (not SMPL's transl parameter).
float32[3] root_position
# SMPL shape coefficients.
float32[10] betas
# 24 SMPL joint positions in the world frame, metres, 24 x 3 row-major.
float32[72] joints

# --- Added in glamr_msgs 0.2.0, for planners (appended: a bag recorded with 0.1.0 decodes with
# the definition it recorded, glamr_core.bagio). Frames and units as above (the message's
# header.frame_id: `odom` with the robot's TF, else stage IV's `world`).
# Pelvis velocity (m/s): finite difference of root_position over the stamps, +-3 frames about
# this one within the person's track, from frames that were committed or inside stage IV's
# window when this frame was committed (causal: never a later frame than the commit saw).
float32[3] velocity
# Covariance of root_position (m^2), 3 x 3 row-major: the root-position block of the inverse of
# stage IV's Gauss-Newton normal matrix J^T J at the commit, times the residual variance and one
# calibration scale (glamr_core.optimizer.uncertainty; docs/results/uncertainty_calibration.md).
# position_covariance[0] = -1: unknown (then ignore the rest).
float64[9] position_covariance
# Seconds from the last frame in which the person was observed (at or before this one) to this
# frame's stamp: 0 when observed now; -1 when not observed yet.
float32 time_since_seen
