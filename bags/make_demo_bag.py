"""Rebuild the committed demo bag ``bags/demo`` from OpenCV's vtest.avi (exactly).

    .venv/bin/python bags/make_demo_bag.py            # -> bags/demo (replaced)
    .venv/bin/python bags/make_demo_bag.py --out DIR  # elsewhere (e.g. to compare)

The video is read from the shared data folder: ``<repo>/../shared/data/videos/vtest.avi``, or
``$GLAMR_DATA_DIR/videos/vtest.avi``. The bag: the first 200 frames (20 s at the video's 10 fps),
downscaled to 384x288, JPEG (quality 80) on /camera/image_raw/compressed, seen by a virtual
camera panning +-4 degrees with a 10 s period (zoom fitted so the view stays inside the video),
with CameraInfo (K_v) and the exact rotation on /gt/camera_pose (docs/make_bag.md).
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

from glamr_core.paths import data_file, repo_root
from glamr_core.virtual_camera import AxisPath, CameraPath
from glamr_ros.tools.make_bag import MakeBagConfig, make_bag

VIDEO = "videos/vtest.avi"
DEFAULT_OUT = repo_root() / "bags" / "demo"
DEMO_PATH = CameraPath(pan=AxisPath(amplitude_deg=4.0, period_s=10.0))
"""The virtual camera's path: pan +-4 degrees, 10 s period (tilt and roll still)."""
DEMO_FRAMES = 200
DEMO_FPS = 10.0


def demo_config(out: Path) -> MakeBagConfig:
    """The demo bag's settings (the test of the committed bag checks against these)."""
    return MakeBagConfig(
        video=data_file(VIDEO),
        out=out,
        fps=DEMO_FPS,
        max_frames=DEMO_FRAMES,
        scale=0.5,
        image_format="jpeg",
        jpeg_quality=80,
        path=DEMO_PATH,
        progress=False,
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output bag (replaced)")
    args = parser.parse_args(argv)
    out: Path = args.out.resolve()
    # Write next to the target, then swap, so a failed rebuild never leaves a half bag behind.
    with tempfile.TemporaryDirectory(dir=out.parent) as tmp:
        summary = make_bag(demo_config(Path(tmp) / "bag"))
        if out.exists():
            shutil.rmtree(out)
        shutil.move(str(Path(tmp) / "bag"), str(out))
    w, h = summary.size
    print(f"{summary.frames} frames, {w}x{h}, zoom {summary.zoom:.4f} -> {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
