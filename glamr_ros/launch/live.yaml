# GLAMR on a robot: the four stage nodes on a live camera, in the caller's ROS domain.
#   glamr launch glamr_ros/launch/live.yaml [image:=/head_camera/image_raw]
#       [image_compressed:=/head_camera/image_raw/compressed] [camera_info:=/head_camera/camera_info]
#       [fixed_frame:=odom] [domain:=inherit|auto|N]
# Stage I subscribes to both the raw and the compressed image topic (whichever carries frames is
# used) and to camera_info, with sensor-data QoS (best effort, keep last; mode: live): a slow
# stage drops the oldest frames (counted on /diagnostics) instead of slowing the camera.
# Stage IV takes the camera from /tf + /tf_static when they connect fixed_frame to the images'
# frame_id (the robot's odometry and joint states), publishes /humans/global_poses, markers,
# the camera estimate (/glamr/camera_pose, /glamr/camera_path) and body_<id> TF in fixed_frame,
# and never republishes the camera's own frame (REP-105). Without TF it publishes in its own
# `world` frame. The domain is the caller's ROS_DOMAIN_ID by default, so the robot's nodes see
# the outputs; discovery stays on this host unless `glamr launch --discovery SUBNET`.
# Schema: docs/launch.md; every node parameter: glamr_ros/config/glamr.yaml.
version: 1
arguments:
  image: {default: /camera/image_raw, description: "sensor_msgs/Image topic"}
  image_compressed: {default: /camera/image_raw/compressed, description: "sensor_msgs/CompressedImage topic"}
  camera_info: {default: /camera/camera_info, description: "sensor_msgs/CameraInfo topic"}
  fixed_frame: {default: odom, description: "the robot's fixed frame (odom, or map with localisation)"}
  use_tf: {default: true, description: "take the camera from /tf when it connects fixed_frame to the images"}
  domain: {default: inherit, description: "ROS domain: inherit ($ROS_DOMAIN_ID, 0 if unset), auto, or a number"}
  queue_size: {default: 2, description: "frames each stage keeps before it drops the oldest"}
  mode: {default: live, description: "live (sensor-data QoS, drops counted) or offline"}
domain: $(arg domain)
mode: processes
executor: multi_threaded
parameters:
  mode: $(arg mode)
  queue_size: $(arg queue_size)
nodes:
  - name: tracker_hmr
    node: tracker_hmr
    remappings:
      /camera/image_raw: $(arg image)
      /camera/image_raw/compressed: $(arg image_compressed)
      /camera/camera_info: $(arg camera_info)
  - name: infiller
    node: infiller
  - name: traj_pred
    node: traj_pred
  - name: optimizer
    node: optimizer
    parameters:
      use_tf: $(arg use_tf)
      fixed_frame: $(arg fixed_frame)
