#!/bin/bash
# The live acceptance test as a robot would use it (docs/results/robot_tf.md):
# glamr_ros/launch/live.yaml on this host's ROS_DOMAIN_ID, glamr robot-sim publishing a bag in
# real time (wall-clock stamps, TF from its virtual camera), glamr robot-planner listening.
#   ROS_DOMAIN_ID=77 [TF_HEIGHT=H TF_PITCH=P] scripts/robot_acceptance.sh [BAG] [FPS] [LOOPS] [OUT]
# TF_HEIGHT / TF_PITCH: the bag camera's mount for its TF (robot-sim --tf-height / --tf-pitch;
# default level at 1.2 m; the demo's camera looks down from about 5.5 m, 17.8 deg, by stage I).
set -eu
BAG=${1:-bags/demo}
FPS=${2:-10}
LOOPS=${3:-4}
OUT=${4:-out/robot_acceptance}
G=${GLAMR:-glamr}
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-0} ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export FASTRTPS_DEFAULT_PROFILES_FILE=${FASTRTPS_DEFAULT_PROFILES_FILE:-$PWD/glamr_ros/config/fastdds_profile.xml}
mkdir -p "$OUT"
$G launch glamr_ros/launch/live.yaml --log-dir "$OUT/logs" --quiet > "$OUT/launch.txt" 2>&1 &
LP=$!
$G robot-planner --duration 900 --idle 30 --out "$OUT/planner.json" > /dev/null 2>&1 &
PP=$!
$G robot-sim "$BAG" --fps "$FPS" --loop "$LOOPS" --tf-from-gt --wait-for /tracker_hmr \
    --tf-height "${TF_HEIGHT:-1.2}" --tf-pitch "${TF_PITCH:-0}" \
    --out "$OUT/robot.json" > /dev/null
wait $PP
kill -INT $LP
wait $LP
cat "$OUT/robot.json" "$OUT/planner.json"
