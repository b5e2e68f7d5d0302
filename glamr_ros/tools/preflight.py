"""``glamr run``'s pre-flight check of the input bag, before any node starts.

One pass over the frame topic (about a second for the demo bag): which frames stage I (or, for
observation bags, stage II) can take, and how the header stamps run. Found here instead of
after 15-20 s of graph start-up: a bag in which no frame is usable (refused: nothing would run),
header stamps going backwards (refused, as the player would; the flag that plays them anyway
is named), and, reported and counted in ``summary.json``: unusable frames (stage I rejects
them), duplicate stamps (one frame sent twice: the stage nodes drop the repeat), and stamp
gaps longer than ``max_gap_s`` (a discontinuity of the stream).

Raw images are all checked (encoding, size against the data, colour); compressed ones by
format, and the pixels of the first :data:`DECODE_FIRST` and then every :data:`DECODE_EVERY`-th
frame are decoded (decoding every JPEG of a long bag would take minutes).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import Any

from glamr_core import bagio, imageconv
from glamr_core.errors import GlamrError

DECODE_FIRST = 5
DECODE_EVERY = 25
MAX_GAP_S = 2.0
"""Default largest stamp step between two frames that is not a discontinuity."""


@dataclass
class Preflight:
    """What the check found (see the module docstring)."""

    topic: str
    frames: int = 0
    stamps: list[int] = field(default_factory=list)
    """Header stamps of the frames, in bag order."""
    checked: int = 0
    """Frames whose pixels were checked."""
    unusable: Counter[str] = field(default_factory=Counter)
    """Reason -> frames (of the checked ones)."""
    duplicates: int = 0
    """Frames whose stamp equals the previous frame's."""
    backwards: int = 0
    """Frames whose stamp is before the previous frame's."""
    gaps: list[tuple[int, float]] = field(default_factory=list)
    """(frame index, seconds) of each stamp step larger than ``max_gap_s``."""
    max_gap_s: float = MAX_GAP_S

    @property
    def unique_stamps(self) -> int:
        return len(set(self.stamps))

    def as_dict(self) -> dict[str, Any]:
        """For summary.json."""
        return {
            "topic": self.topic, "frames": self.frames, "frames_checked": self.checked,
            "unusable": dict(self.unusable), "duplicate_stamps": self.duplicates,
            "backwards_stamps": self.backwards, "all_stamps_equal": self.all_equal,
            "stamp_gaps": [{"frame": i, "seconds": s} for i, s in self.gaps],
            "max_gap_s": self.max_gap_s,
        }  # fmt: skip

    @property
    def all_equal(self) -> bool:
        return self.frames > 1 and self.unique_stamps == 1

    def fatal(self) -> str | None:
        """Why the bag cannot run at all (None: it can)."""
        if self.backwards:
            return (
                f"header stamps on {self.topic} go backwards at {self.backwards} frame(s): the "
                "causal pipeline needs time-ordered frames; re-stamp the bag, or pass --param "
                "bag_player.allow_non_monotonic:=true to play it (those frames are then dropped)"
            )
        bad = sum(self.unusable.values())
        if self.checked and bad == self.checked:
            reasons = "; ".join(f"{n} x {r}" for r, n in self.unusable.most_common(3))
            return f"none of the {self.checked} frames checked on {self.topic} is usable: {reasons}"
        return None

    def lines(self) -> list[str]:
        """The report, one screen at most."""
        out = [f"pre-flight: {self.frames} frames on {self.topic}, {self.checked} checked"]
        for reason, n in self.unusable.most_common(5):
            out.append(f"  {n} unusable: {reason} (stage I rejects them; --max-loss sets how "
                       "many lost frames fail the run)")  # fmt: skip
        if self.all_equal:
            out.append("  every frame has the same stamp: only the first is processed")
        elif self.duplicates:
            out.append(f"  {self.duplicates} duplicate stamp(s): each repeat is dropped")
        if self.backwards:
            out.append(f"  {self.backwards} stamp(s) go backwards")
        for i, s in self.gaps[:5]:
            out.append(
                f"  stamp gap of {s:.1f} s before frame {i}: a discontinuity (tracks are "
                f"cut there; --max-gap sets the limit, now {self.max_gap_s:g} s)"
            )
        if len(self.gaps) > 5:
            out.append(f"  ... {len(self.gaps) - 5} more gaps")
        return out

    @property
    def clean(self) -> bool:
        return not (self.unusable or self.duplicates or self.backwards or self.gaps)


def check_bag(reader: bagio.BagReader, topic: str, max_gap_s: float = MAX_GAP_S) -> Preflight:
    """Check ``topic``'s frames in ``reader`` (module docstring)."""
    report = Preflight(topic=topic, max_gap_s=max_gap_s)
    msgtype = reader.topics[topic].msgtype
    image = msgtype in ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
    compressed = msgtype == "sensor_msgs/msg/CompressedImage"
    prev: int | None = None
    for i, m in enumerate(reader.messages([topic])):
        stamp = bagio.header_stamp_ns(m.data)
        report.stamps.append(stamp)
        if prev is not None:
            if stamp == prev:
                report.duplicates += 1
            elif stamp < prev:
                report.backwards += 1
            elif (stamp - prev) / 1e9 > max_gap_s:
                report.gaps.append((i, (stamp - prev) / 1e9))
        prev = stamp if prev is None else max(prev, stamp)
        if image and (not compressed or i < DECODE_FIRST or i % DECODE_EVERY == 0):
            report.checked += 1
            try:
                imageconv.colour_image(reader.deserialize(m), compressed)
            except GlamrError as err:
                report.unusable[_reason(str(err))] += 1
    report.frames = len(report.stamps)
    return report


def _reason(text: str) -> str:
    """An error text without the numbers that differ from frame to frame."""
    return text.split(": the message is malformed")[0][:160]
