#!/usr/bin/env bash
# The README's demo command: set-up (scripts/bootstrap.sh), then the main job on the shipped demo
# bag, in two steps:
#  1. transport check: the bag player -> recorder in offline lockstep (every topic of the bag),
#     each a real process started by `glamr launch` from glamr_ros/launch/demo.yaml; prints
#     `N frames in, N frames out` and the message count over all topics (a few seconds);
#  2. GLAMR: `glamr run` replays the bag through the real four-stage graph (tracker_hmr ->
#     infiller -> traj_pred -> optimizer, one process each, lockstep) and writes the outputs
#     bag, summary.json, top_down.png and overlay.mp4 (about 2 minutes on 2 cores).
# Outputs go under out/demo/run-*/ (out/demo/latest links the newest).
# Environment: GLAMR_VENV (see bootstrap.sh); DEMO_SKIP_SETUP=1 skips bootstrap.sh (a venv
#              managed by hand); DEMO_BAG=path to play another bag;
#              DEMO_LAUNCH=another launch file; DEMO_OUT=output folder (default out/demo).
#              DEMO_GRAPH=0 skips step 2 (the GLAMR graph).
#              Extra arguments go to `glamr launch` (e.g. --composed).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
[ "${DEMO_SKIP_SETUP:-0}" = 1 ] || bash "$ROOT/scripts/bootstrap.sh"
VENV="${GLAMR_VENV:-$ROOT/.venv}"
BAG="${DEMO_BAG:-$ROOT/bags/demo}"
LAUNCH="${DEMO_LAUNCH:-$ROOT/glamr_ros/launch/demo.yaml}"
OUT="${DEMO_OUT:-$ROOT/out/demo}"
RUN="$OUT/run-$(date +%Y%m%d-%H%M%S)"
mkdir -p "$RUN"
echo "demo: playing $BAG through $LAUNCH; outputs in $RUN"
status=0
"$VENV/bin/glamr" launch "$LAUNCH" "bag:=$BAG" "out:=$RUN/recorded" --log-dir "$RUN/logs" "$@" \
  > "$RUN/launch.log" 2>&1 || status=$?
if [ "$status" -ne 0 ]; then
  tail -n 40 "$RUN/launch.log" >&2
  echo "demo: FAILED (glamr launch exit status $status); full log: $RUN/launch.log" >&2
  exit "$status"
fi
ln -sfn "$(basename "$RUN")" "$OUT/latest"
# Count from the bags themselves: frames in the input, frames in the output, whether every
# frame arrived in order with the same stamp and the same pixel payload, and whether every
# other topic (camera_info, ground truth) arrived whole too.
"$VENV/bin/python" - "$BAG" "$RUN/recorded" <<'PY'
import sys

from glamr_core import bagio

IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")


def frames(path, topic=None):
    with bagio.BagReader(path) as bag:
        if topic is None:
            topic = next(t for t, i in sorted(bag.topics.items()) if i.msgtype in IMAGE_TYPES)
        if topic not in bag.topics:
            return topic, []
        out = []
        for m in bag.messages([topic]):
            msg = bag.deserialize(m)
            out.append((msg.header.stamp.sec, msg.header.stamp.nanosec, bytes(msg.data)))
        return topic, out


def counts(path):
    with bagio.BagReader(path) as bag:
        return {t: i.msgcount for t, i in bag.topics.items()}


topic, frames_in = frames(sys.argv[1])
_, frames_out = frames(sys.argv[2], topic)
same = frames_in == frames_out
print(f"{len(frames_in)} frames in, {len(frames_out)} frames out ({topic}; "
      f"{'every frame in order, same stamp and bytes' if same else 'FRAMES DIFFER'})")
n_in, n_out = counts(sys.argv[1]), counts(sys.argv[2])
whole = all(n_out.get(t) == n for t, n in n_in.items())
extra = {t: n for t, n in n_out.items() if t not in n_in}  # the graph's own (e.g. /diagnostics)
print(f"all topics: {sum(n_in.values())} messages in, "
      f"{sum(n_out.get(t, 0) for t in n_in)} out "
      f"({'every topic complete' if whole else f'TOPICS DIFFER: in {n_in}, out {n_out}'})"
      + (f"; also recorded: {extra}" if extra else ""))
sys.exit(0 if same and whole else 1)
PY
echo "demo: recorded bag $RUN/recorded (also $OUT/latest)"
if [ "${DEMO_GRAPH:-1}" != 0 ]; then
  echo "demo: running the GLAMR graph on $BAG (glamr run; about 2 minutes on 2 cores)"
  "$VENV/bin/glamr" run "$BAG" --out "$RUN/glamr" 2>&1 | tee "$RUN/glamr_run.log" \
    || { echo "demo: glamr run FAILED; log: $RUN/glamr_run.log" >&2; exit 1; }
  echo "demo: GLAMR outputs in $RUN/glamr (outputs/ bag, summary.json, top_down.png, overlay.mp4)"
fi
