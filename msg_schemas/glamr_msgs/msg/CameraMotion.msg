# Camera rotation between two consecutive images, measured from the static background
# (stage I, glamr_core.perception.camera_motion; stage IV's optional E_vo term). One message per
# input image, published by tracker_hmr on /glamr/camera_motion before that image's
# /glamr/observations.
# header.stamp = this image's stamp; header.frame_id = the camera's optical frame.
std_msgs/Header header
# Index of this image in the stream (as in PersonObservationArray.frame_index).
uint32 frame_index
# False: no estimate for this image (first image, too few background features); the fields
# below are then not meaningful.
bool valid
# Stamp (ns since the epoch) of the image the rotation is relative to: the previous image, or,
# after images without an estimate, the last image that had one (a bridged gap).
int64 prev_stamp_ns
# R_{cam t-1 <- cam t} = R_world_cam(t-1)^T R_world_cam(t) as a unit quaternion (x, y, z, w):
# a direction d in this image's optical frame is R d in the previous image's, so for a purely
# rotating camera pixels map as x_{t-1} ~ K R K^-1 x_t.
float64[4] rotation
# Background correspondences consistent with the rotation, and their reprojection rms (px).
uint32 inliers
float32 rms_px
# Whether the camera centre moved between the two images, decided from the background
# (rotation-only vs general two-view model): not decided, still (stage IV holds the centre),
# moved.
uint8 CENTRE_UNKNOWN=0
uint8 CENTRE_STILL=1
uint8 CENTRE_MOVED=2
uint8 centre
# Share of the rigid background correspondences the rotation leaves unexplained (the verdict's
# evidence; -1 when not decided).
float32 parallax_fraction
