"""A small TF buffer in pure Python (no tf2 wheels exist): what stage IV needs from /tf and
/tf_static.

:class:`TfBuffer` holds a tree of frames (each child has one parent, as in tf2). Dynamic links
keep a time-sorted history (pruned to ``cache_s`` behind their newest sample); static links hold
one transform valid at every time. :meth:`TfBuffer.lookup` composes the chain between any two
connected frames at one stamp, each dynamic link interpolated between its two neighbouring
samples (translation linearly, rotation by slerp), and raises :class:`TfLookupError` naming the
reason when the frames are unknown, not connected, or the stamp is outside a link's history
(no extrapolation, as tf2). ``stamp_ns=None`` asks for the latest time every dynamic link of
the chain covers (tf2's ``Time(0)``).

Conventions: ``T_parent_child`` (4, 4) maps points in the child frame to the parent frame
(geometry_msgs/TransformStamped: header.frame_id = parent, child_frame_id = child); quaternions
are (x, y, z, w). ``lookup(target, source, t)`` returns T_target_source (tf2's
``lookup_transform(target_frame, source_frame, time)``).
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from glamr_core.errors import InputDataError

FloatArray = npt.NDArray[np.float64]


class TfLookupError(InputDataError):
    """A transform cannot be looked up: unknown frame, frames not connected, or a stamp outside
    the buffered time range (the message says which)."""


def quat_to_matrix(q: FloatArray) -> FloatArray:
    """Unit-normalised quaternion (x, y, z, w) -> (3, 3) rotation."""
    x, y, z, w = np.asarray(q, np.float64) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])  # fmt: skip


def matrix_to_quat(R: FloatArray) -> FloatArray:
    """(3, 3) rotation -> unit quaternion (x, y, z, w), w >= 0 (Shepperd's method)."""
    m = np.asarray(R, np.float64)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4]
    elif m[0, 0] >= m[1, 1] and m[0, 0] >= m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [s / 4, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] >= m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 1] + m[1, 0]) / s, s / 4, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, s / 4, (m[1, 0] - m[0, 1]) / s]
    out = np.asarray(q, np.float64)
    out /= np.linalg.norm(out)
    return -out if out[3] < 0 else out


def slerp(q0: FloatArray, q1: FloatArray, a: float) -> FloatArray:
    """Spherical linear interpolation of unit quaternions (x, y, z, w), ``a`` in [0, 1], along
    the shorter arc."""
    q0 = np.asarray(q0, np.float64) / np.linalg.norm(q0)
    q1 = np.asarray(q1, np.float64) / np.linalg.norm(q1)
    d = float(np.dot(q0, q1))
    if d < 0:
        q1, d = -q1, -d
    if d > 0.9995:  # nearly the same: normalised lerp
        q = q0 + a * (q1 - q0)
        return np.asarray(q / np.linalg.norm(q))
    th = np.arccos(min(d, 1.0))
    s = np.sin(th)
    return np.asarray((np.sin((1 - a) * th) * q0 + np.sin(a * th) * q1) / s)


def make_T(translation: FloatArray, quaternion: FloatArray) -> FloatArray:
    """(4, 4) from a translation (3,) and a quaternion (x, y, z, w)."""
    T = np.eye(4)
    T[:3, :3] = quat_to_matrix(quaternion)
    T[:3, 3] = np.asarray(translation, np.float64)
    return T


def invert(T: FloatArray) -> FloatArray:
    """Inverse of a rigid (4, 4) transform."""
    out = np.eye(4)
    R = T[:3, :3]
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ T[:3, 3]
    return out


@dataclass
class _Link:
    """The transform parent -> child over time (static: one sample valid at every time)."""

    parent: str
    static: bool
    stamps: list[int] = field(default_factory=list)
    translations: list[FloatArray] = field(default_factory=list)
    quaternions: list[FloatArray] = field(default_factory=list)

    def insert(self, stamp_ns: int, t: FloatArray, q: FloatArray) -> None:
        if self.static:
            self.stamps, self.translations, self.quaternions = [stamp_ns], [t], [q]
            return
        k = bisect.bisect_left(self.stamps, stamp_ns)
        if k < len(self.stamps) and self.stamps[k] == stamp_ns:  # same stamp: replace
            self.translations[k], self.quaternions[k] = t, q
            return
        self.stamps.insert(k, stamp_ns)
        self.translations.insert(k, t)
        self.quaternions.insert(k, q)

    def prune(self, older_than_ns: int) -> None:
        k = bisect.bisect_left(self.stamps, older_than_ns)
        if 0 < k < len(self.stamps):
            del self.stamps[:k], self.translations[:k], self.quaternions[:k]

    def at(self, stamp_ns: int, child: str) -> FloatArray:
        if self.static:
            return make_T(self.translations[0], self.quaternions[0])
        s = self.stamps
        if not s[0] <= stamp_ns <= s[-1]:
            off = (stamp_ns - (s[0] if stamp_ns < s[0] else s[-1])) / 1e9
            raise TfLookupError(
                f"{self.parent} -> {child}: stamp {stamp_ns} ns is outside the buffered range "
                f"[{s[0]}, {s[-1]}] ns ({off:+.3f} s beyond it; no extrapolation)"
            )
        k = bisect.bisect_left(s, stamp_ns)
        if s[k] == stamp_ns:
            return make_T(self.translations[k], self.quaternions[k])
        a = (stamp_ns - s[k - 1]) / (s[k] - s[k - 1])
        t = (1 - a) * self.translations[k - 1] + a * self.translations[k]
        return make_T(t, slerp(self.quaternions[k - 1], self.quaternions[k], a))


class TfBuffer:
    """Frames and their transforms over time (module docstring).

    ``cache_s``: how much history each dynamic link keeps behind its newest sample.
    """

    def __init__(self, cache_s: float = 10.0) -> None:
        if cache_s <= 0:
            raise InputDataError(f"TfBuffer cache_s must be > 0, got {cache_s}")
        self.cache_ns = int(cache_s * 1e9)
        self._links: dict[str, _Link] = {}

    # ------------------------------------------------------------------ filling
    def set_transform(self, parent: str, child: str, stamp_ns: int, translation: FloatArray,
                      quaternion: FloatArray, static: bool = False) -> None:  # fmt: skip
        """Add one sample of T_parent_child (translation (3,), quaternion (x, y, z, w)).

        A child that gets a new parent forgets its old link (tf2 keeps one parent per child);
        a link that changes between static and dynamic is replaced likewise."""
        if not parent or not child or parent == child:
            raise InputDataError(f"TF needs two distinct non-empty frames, got {parent!r} -> "
                                 f"{child!r}")  # fmt: skip
        t = np.asarray(translation, np.float64).reshape(3)
        q = np.asarray(quaternion, np.float64).reshape(4)
        n = float(np.linalg.norm(q))
        if not (np.isfinite(t).all() and np.isfinite(q).all()) or n < 1e-9:
            raise InputDataError(f"TF {parent} -> {child}: non-finite translation or a zero "
                                 "quaternion")  # fmt: skip
        link = self._links.get(child)
        if link is None or link.parent != parent or link.static != static:
            link = self._links[child] = _Link(parent, static)
        link.insert(int(stamp_ns), t, q / n)
        if not static:
            link.prune(link.stamps[-1] - self.cache_ns)

    def set_matrix(self, parent: str, child: str, stamp_ns: int, T_parent_child: FloatArray,
                   static: bool = False) -> None:  # fmt: skip
        """:meth:`set_transform` from a (4, 4) matrix."""
        T = np.asarray(T_parent_child, np.float64)
        self.set_transform(parent, child, stamp_ns, T[:3, 3], matrix_to_quat(T[:3, :3]), static)

    # ------------------------------------------------------------------ queries
    @property
    def frames(self) -> set[str]:
        """Every frame the buffer knows (parents and children)."""
        return set(self._links) | {k.parent for k in self._links.values()}

    def _chain(self, frame: str) -> list[str]:
        """frame, its parent, ..., the root."""
        out = [frame]
        while out[-1] in self._links:
            out.append(self._links[out[-1]].parent)
            if len(out) > len(self._links) + 1:
                raise TfLookupError(f"TF has a loop through {frame!r}")
        return out

    def _path(self, target: str, source: str) -> tuple[list[str], list[str]]:
        known = self.frames
        for f in (target, source):
            if f not in known:
                raise TfLookupError(f"frame {f!r} does not exist in TF (known: "
                                    f"{', '.join(sorted(known)) or 'none'})")  # fmt: skip
        up_s, up_t = self._chain(source), self._chain(target)
        common = next((f for f in up_s if f in up_t), None)
        if common is None:
            raise TfLookupError(
                f"frames {target!r} and {source!r} are not connected in TF ({target!r}'s tree "
                f"root is {up_t[-1]!r}, {source!r}'s is {up_s[-1]!r})"
            )
        return up_s[: up_s.index(common)], up_t[: up_t.index(common)]

    def latest_common_stamp(self, target: str, source: str) -> int | None:
        """The newest stamp every dynamic link between the two frames covers (None: only
        static links)."""
        a, b = self._path(target, source)
        dyn = [self._links[c] for c in a + b if not self._links[c].static]
        if not dyn:
            return None
        return min(k.stamps[-1] for k in dyn)

    def lookup(self, target: str, source: str, stamp_ns: int | None) -> FloatArray:
        """T_target_source (4, 4) at ``stamp_ns`` (None: the latest common stamp)."""
        if target == source:
            return np.eye(4)
        up_s, up_t = self._path(target, source)
        if stamp_ns is None:
            stamp_ns = self.latest_common_stamp(target, source) or 0
        T_common_source = np.eye(4)
        for c in reversed(up_s):  # common -> ... -> source
            T_common_source = T_common_source @ self._links[c].at(stamp_ns, c)
        T_common_target = np.eye(4)
        for c in reversed(up_t):
            T_common_target = T_common_target @ self._links[c].at(stamp_ns, c)
        return invert(T_common_target) @ T_common_source

    def can_lookup(self, target: str, source: str, stamp_ns: int | None) -> bool:
        """Whether :meth:`lookup` would succeed."""
        try:
            self.lookup(target, source, stamp_ns)
        except TfLookupError:
            return False
        return True
