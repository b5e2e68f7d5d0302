"""Reading and writing rosbag2 bags (storage MCAP), without ROS: the project's one bag module.

Public API (everything else is private):

- :func:`typestore` -> the ROS 2 Jazzy rosbags typestore with this project's interface packages
  (glamr_msgs, hri_msgs, tf2_msgs) registered from their ``.msg`` text. The message definitions
  and RIHS01 type hashes it produces equal the ones rclpy's generated code uses, so bags written
  here and messages from rclpy nodes interoperate.
- :class:`BagReader` opens a rosbag2 bag directory (with ``metadata.yaml``) or a bare ``.mcap``
  file; :attr:`BagReader.topics` lists topics (:class:`TopicInfo`: name, type, count);
  :meth:`BagReader.messages` yields :class:`BagMessage` (topic, msgtype, log time in ns, raw CDR
  bytes) in time order, optionally for selected topics, a start offset and a duration;
  :meth:`BagReader.check_stamps` makes one validating pass over the selected topics (refuses
  header stamps that go backwards, and chunks that yield fewer messages than indexed);
  :meth:`BagReader.deserialize` turns raw bytes into a rosbags message object, with the
  definition the bag recorded for the topic where it differs from the installed one (a bag
  made before an interface package changed still decodes: its messages lack the newer fields).
- :class:`BagWriter` writes a rosbag2 bag, storage MCAP (with chunk CRC-32s), metadata
  version 9 (what Jazzy's rosbag2 writes), with the full message definition of every type
  (custom ones included) in the MCAP schema records, so rosbags, the ``mcap`` library with
  mcap-ros2-support read it back (both tested). ``write`` takes raw CDR bytes;
  ``write_msg`` serialises a rosbags message object first.
- :func:`header_stamp_ns` reads ``header.stamp`` straight from the CDR bytes of a message whose
  first field is a ``std_msgs/Header`` (Image, CompressedImage, CameraInfo, the glamr_msgs arrays).

Times: ``stamp_ns`` of a :class:`BagMessage` is the bag's log time (when the message was
recorded), in integer nanoseconds; the message's own ``header.stamp`` lies inside its bytes.

Every failure a user can cause (missing path, truncated or corrupt MCAP, empty bag, a topic that
is not in the bag, header stamps going backwards) raises :class:`glamr_core.errors.BagError`
with a message that says what to do.
"""

from __future__ import annotations

import contextlib
import os
import struct
import sys
import zlib
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from functools import lru_cache
from pathlib import Path
from types import TracebackType
from typing import Any, NamedTuple, Self

from rosbags.interfaces import Connection
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.rosbag2.errors import ReaderError, WriterError
from rosbags.rosbag2.storage_mcap import McapWriter
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from glamr_core.errors import BagError

# Interface packages this project builds from msg_schemas/ (registered into the typestore).
CUSTOM_PACKAGES: tuple[str, ...] = ("glamr_msgs", "hri_msgs", "tf2_msgs")

_REPO_SCHEMAS = Path(__file__).resolve().parents[1] / "msg_schemas"
_HEADER_TYPE = "std_msgs/msg/Header"


class TopicInfo(NamedTuple):
    """One topic of a bag."""

    name: str
    """Topic name, e.g. ``/camera/image_raw``."""
    msgtype: str
    """ROS type name, e.g. ``sensor_msgs/msg/Image``."""
    msgcount: int
    """Number of messages on the topic."""


class BagMessage(NamedTuple):
    """One recorded message, still serialised."""

    topic: str
    msgtype: str
    stamp_ns: int
    """Log time (when it was recorded), nanoseconds since the epoch (or since the bag's clock)."""
    data: bytes | memoryview
    """The message as CDR bytes (4-byte encapsulation header first), as it went over the wire."""


def _msg_dirs(package: str) -> list[Path]:
    """Where the ``.msg`` files of ``package`` lie: the prefixes of ``AMENT_PREFIX_PATH`` in
    order (an overlay with a newer build comes first, as for rclpy), the installed prefix, then
    the repo."""
    prefixes = [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    dirs = [p / "share" / package / "msg" for p in prefixes]
    return [*dirs, Path(sys.prefix) / "share" / package / "msg", _REPO_SCHEMAS / package / "msg"]


@lru_cache(maxsize=1)
def typestore() -> Typestore:
    """The ROS 2 Jazzy typestore plus this project's interface packages.

    Types come from the installed prefix (``sys.prefix/share/<pkg>/msg/*.msg``, what rclpy was
    built from) and fall back to the repo's ``msg_schemas/``. A definition that already exists in
    the Jazzy store (tf2_msgs/TFMessage) is kept when identical.
    """
    store = get_typestore(Stores.ROS2_JAZZY)
    for package in CUSTOM_PACKAGES:
        found = [d for d in _msg_dirs(package) if d.is_dir() and any(d.glob("*.msg"))]
        if not found:
            raise BagError(
                f"no .msg files for {package} in {[str(d) for d in _msg_dirs(package)]}; "
                "run scripts/bootstrap.sh (it builds msg_schemas/) or check the checkout"
            )
        types: dict[str, Any] = {}
        for path in sorted(found[0].glob("*.msg")):
            types.update(get_types_from_msg(path.read_text(), f"{package}/msg/{path.stem}"))
        store.register(types)
    return store


@lru_cache(maxsize=64)
def recorded_typestore(msgtype: str, definition: str) -> Typestore | None:
    """A typestore for a bag's own ``definition`` of ``msgtype`` (ros2msg text with its
    dependencies, as MCAP schema records hold it), or None when it has the same fields as the
    installed one (:func:`typestore`) or cannot be parsed (then the installed one is used).

    Only the field layout is compared, so a recorder that kept the .msg comments (rosbag2)
    still uses the installed types. BagError when the bag's definition clashes with a ROS 2
    Jazzy type it depends on."""
    if not definition.strip():
        return None
    try:
        types = get_types_from_msg(definition, msgtype)
    except Exception:
        return None
    main = typestore()
    if all(main.fielddefs.get(name) == fields for name, fields in types.items()):
        return None
    store = get_typestore(Stores.ROS2_JAZZY)
    try:
        store.register(types)
    except Exception as err:
        raise BagError(
            f"the bag's definition of {msgtype} clashes with a ROS 2 Jazzy type ({err}); "
            "it was recorded with another ROS distribution's messages"
        ) from err
    return store


def header_stamp_ns(data: bytes | memoryview) -> int:
    """``header.stamp`` in ns from the CDR bytes of a message whose first field is a Header.

    Reads the encapsulation header (byte 1: 0 big-, 1 little-endian) then int32 sec and uint32
    nanosec at offset 4. Raises BagError when the bytes are too short.
    """
    if len(data) < 12:
        raise BagError(
            f"message of {len(data)} bytes is too short to hold a header stamp; "
            "the bag is corrupt: re-record it"
        )
    fmt = "<iI" if data[1] == 1 else ">iI"
    sec, nanosec = struct.unpack_from(fmt, data, 4)
    return int(sec) * 1_000_000_000 + int(nanosec)


def has_header(msgtype: str) -> bool:
    """True when ``msgtype``'s first field is a ``std_msgs/msg/Header``."""
    try:
        fields = typestore().get_msgdef(msgtype).fields
    except Exception:
        return False
    if not fields:
        return False
    _name, desc = fields[0]
    return isinstance(desc, tuple) and len(desc) == 2 and desc[1] == _HEADER_TYPE


def _wrap(err: Exception, path: Path) -> BagError:
    text = str(err)
    if "metadata" in text.lower():
        hint = "the bag's metadata.yaml is damaged; restore it, or read the .mcap file directly"
    elif "Truncated" in text or "footer" in text or "end magic" in text:
        hint = (
            "the MCAP file is truncated (the recorder was killed before it finalised the bag?); "
            "re-record it, or recover what is there with `mcap recover`"
        )
    elif "checksum" in text or "magic" in text or "Invalid" in text or "record" in text:
        hint = "the MCAP file is corrupt; re-record or re-copy it"
    else:
        hint = "check that it is a rosbag2 bag directory with metadata.yaml or a .mcap file"
    return BagError(f"cannot read bag {str(path)!r}: {text} ({hint})")


def _check_metadata(path: Path) -> None:
    """BagError naming metadata.yaml (not the MCAP file) when it is not rosbag2 metadata."""
    import yaml

    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8", errors="replace"))
    except (yaml.YAMLError, OSError) as err:
        first = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise BagError(
            f"{str(path)!r} is not valid YAML ({first}): the bag's metadata is damaged; "
            "restore it, or read the .mcap file inside the folder directly"
        ) from err
    info = data.get("rosbag2_bagfile_information") if isinstance(data, dict) else None
    if not isinstance(info, dict):
        raise BagError(
            f"{str(path)!r} holds no 'rosbag2_bagfile_information' mapping: the bag's metadata "
            "is damaged; restore it, or read the .mcap file inside the folder directly"
        )


class BagReader:
    """Read a rosbag2 bag directory or a bare ``.mcap`` file.

    Use as a context manager::

        with BagReader(path) as bag:
            for msg in bag.messages(["/camera/image_raw"], start_offset_s=2.0):
                ...

    Raises BagError when the path is missing, the file is truncated or corrupt, or the bag holds
    no messages.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise BagError(
                f"bag {str(self.path)!r} does not exist; give a rosbag2 bag directory "
                "(with metadata.yaml) or a .mcap file"
            )
        if self.path.is_file() and self.path.suffix != ".mcap":
            raise BagError(
                f"{str(self.path)!r} is not a .mcap file; give a rosbag2 bag directory "
                "(with metadata.yaml) or a .mcap file"
            )
        if self.path.is_dir() and not (self.path / "metadata.yaml").is_file():
            raise BagError(
                f"{str(self.path)!r} has no metadata.yaml, so it is not a rosbag2 bag; "
                "give the bag directory, or the .mcap file inside it"
            )
        if self.path.is_dir():
            _check_metadata(self.path / "metadata.yaml")
        try:
            self._reader = Reader(self.path)
            self._reader.open()
        except (ReaderError, OSError, ValueError, KeyError, struct.error) as err:
            raise _wrap(err, self.path) from err
        except Exception as err:  # rosbags raises a few other types on garbage input
            raise _wrap(err, self.path) from err
        self._stores: dict[str, Typestore] = {}
        """Topic -> the store of the bag's own definition, where it differs (see deserialize)."""
        for conn in self._reader.connections:
            if getattr(conn.msgdef, "encoding", "ros2msg") != "ros2msg":
                continue
            own = recorded_typestore(str(conn.msgtype), str(conn.msgdef.data or ""))
            if own is not None:
                self._stores[conn.topic] = own
        if self._reader.message_count == 0:
            self._reader.close()
            raise BagError(
                f"bag {str(self.path)!r} holds no messages; record or make it again "
                "(glamr record / glamr make-bag)"
            )

    # -- context manager ----------------------------------------------------------------------
    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        """Close the underlying file."""
        if self._reader.is_open:
            self._reader.close()

    # -- metadata -----------------------------------------------------------------------------
    @property
    def topics(self) -> dict[str, TopicInfo]:
        """Topic name -> :class:`TopicInfo`, sorted by name."""
        out: dict[str, TopicInfo] = {}
        for name, info in sorted(self._reader.topics.items()):
            out[name] = TopicInfo(name, str(info.msgtype), int(info.msgcount))
        return out

    @property
    def start_ns(self) -> int:
        """Log time of the first message (ns)."""
        return int(self._reader.start_time)

    @property
    def end_ns(self) -> int:
        """Log time just after the last message (ns)."""
        return int(self._reader.end_time)

    @property
    def message_count(self) -> int:
        """Total number of messages."""
        return int(self._reader.message_count)

    def msgdef(self, topic: str) -> str:
        """The ros2msg definition text recorded for ``topic`` (empty when the bag has none)."""
        self.require_topics([topic])
        for conn in self._reader.connections:
            if conn.topic == topic:
                return str(conn.msgdef.data)
        return ""  # pragma: no cover - require_topics guarantees a connection

    def require_topics(self, topics: Iterable[str]) -> list[str]:
        """Return ``topics`` as a list; BagError naming the bag's topics if one is missing."""
        wanted = list(topics)
        have = self.topics
        missing = [t for t in wanted if t not in have]
        if missing:
            listing = ", ".join(f"{t} ({i.msgtype}, {i.msgcount})" for t, i in have.items())
            raise BagError(
                f"topic(s) {missing} not in bag {str(self.path)!r}; it has: {listing}. "
                "Pick topics from that list (or remap them)"
            )
        return wanted

    # -- reading ------------------------------------------------------------------------------
    def messages(
        self,
        topics: Sequence[str] | None = None,
        start_offset_s: float = 0.0,
        duration_s: float | None = None,
    ) -> Iterator[BagMessage]:
        """Yield messages in log-time order.

        Args:
            topics: only these topics (all when None); BagError if one is not in the bag.
            start_offset_s: skip the first seconds of the bag (relative to its first message).
            duration_s: stop after this many seconds from the start offset (None: to the end).
        """
        conns = self._connections(topics)
        start = self.start_ns + round(start_offset_s * 1e9)
        stop = None if duration_s is None else start + round(duration_s * 1e9)
        try:
            for conn, stamp, data in self._reader.messages(conns, start=start, stop=stop):
                yield BagMessage(conn.topic, conn.msgtype, int(stamp), data)
        except BagError:
            raise
        except Exception as err:
            raise _wrap(err, self.path) from err

    def check_stamps(
        self,
        topics: Sequence[str] | None = None,
        start_offset_s: float = 0.0,
        duration_s: float | None = None,
        inspect: Callable[[BagMessage], None] | None = None,
    ) -> int:
        """Validate the selected topics in one full pass; return the count inside the range.

        ``inspect`` (optional) is called with every message of the pass and may raise (e.g.
        an EncodingError for an image encoding the consumers cannot read).

        Reads every message of ``topics`` (all when None) and raises BagError when
        - fewer messages come back than the bag's index promises (a corrupt chunk),
        - header stamps on a topic go backwards (topics whose type starts with a
          std_msgs/Header; equal stamps are allowed),
        - the range [start_offset_s, start_offset_s + duration_s) holds no message.
        Truncation and other corruption surface here too, before anything is played.
        """
        selected = {
            name: info
            for name, info in self.topics.items()
            if topics is None or name in self.require_topics(topics)
        }
        checked = {name: has_header(info.msgtype) for name, info in selected.items()}
        start = self.start_ns + round(start_offset_s * 1e9)
        stop = None if duration_s is None else start + round(duration_s * 1e9)
        last: dict[str, int] = {}
        seen = dict.fromkeys(selected, 0)
        in_range = 0
        for msg in self.messages(list(selected)):
            seen[msg.topic] += 1
            if msg.stamp_ns >= start and (stop is None or msg.stamp_ns < stop):
                in_range += 1
            if inspect is not None:
                inspect(msg)
            if not checked[msg.topic]:
                continue
            stamp = header_stamp_ns(msg.data)
            prev = last.get(msg.topic)
            if prev is not None and stamp < prev:
                raise BagError(
                    f"header stamps go backwards on {msg.topic} in {str(self.path)!r}: "
                    f"{stamp / 1e9:.9f} s after {prev / 1e9:.9f} s (message "
                    f"{seen[msg.topic]}); the causal pipeline needs time-ordered frames: "
                    "re-stamp or re-record the bag, or pass --allow-non-monotonic to play it"
                )
            last[msg.topic] = stamp
        short = {t: (seen[t], i.msgcount) for t, i in selected.items() if seen[t] != i.msgcount}
        if short:
            raise BagError(
                f"bag {str(self.path)!r} is corrupt: read/indexed message counts differ "
                f"{short}; re-record or re-copy it"
            )
        if in_range == 0:
            raise BagError(
                f"no messages in bag {str(self.path)!r} on {sorted(selected)} from "
                f"{start_offset_s} s for {duration_s} s after its start; "
                "check --start-offset/--duration"
            )
        return in_range

    def recorded_definition_differs(self, topic: str) -> bool:
        """True when ``topic``'s recorded definition differs from the installed interface (its
        messages decode with the recorded one and lack fields added since)."""
        return topic in self._stores

    def deserialize(self, msg: BagMessage) -> Any:
        """The rosbags message object of ``msg`` (fields as in the .msg, arrays as numpy), made
        with the definition the bag recorded for its topic where that differs from the
        installed one (an older glamr_msgs: the object then lacks the fields added since; read
        them with ``getattr(obj, name, default)``)."""
        store = self._stores.get(msg.topic) or typestore()
        try:
            return store.deserialize_cdr(msg.data, msg.msgtype)
        except Exception as err:
            raise BagError(
                f"cannot decode a {msg.msgtype} on {msg.topic} in {str(self.path)!r}: {err}; "
                "the bag's type differs from the installed interface package, or it is corrupt"
            ) from err

    def _connections(self, topics: Sequence[str] | None) -> list[Connection]:
        conns = list(self._reader.connections)
        if topics is None:
            return conns
        wanted = set(self.require_topics(topics))
        return [c for c in conns if c.topic in wanted]


class _CrcMcapWriter(McapWriter):  # type: ignore[misc]
    """rosbags' MCAP writer, plus the chunk CRC-32 it leaves at 0 (so corruption is detected).

    MCAP Chunk record layout: opcode u8, length u64, message_start_time u64, message_end_time
    u64, uncompressed_size u64, uncompressed_crc u32, ... The CRC is patched in place after the
    chunk has been written.
    """

    def close_chunk(self) -> None:
        raw = self.chunk.bio.getvalue()
        start = self.bio.tell()
        super().close_chunk()
        end = self.bio.tell()
        if end <= start:
            return
        # close_chunk writes the Chunk record first (then its message indexes).
        self.bio.seek(start + 1 + 8 + 24)
        self.bio.write(struct.pack("<I", zlib.crc32(raw)))
        self.bio.seek(end)


class _Writer(Writer):  # type: ignore[misc]
    STORAGE_PLUGINS: Mapping[StoragePlugin, type[Any]] = {
        **Writer.STORAGE_PLUGINS,
        StoragePlugin.MCAP: _CrcMcapWriter,
    }


@contextlib.contextmanager
def opened(bag: str | Path | BagReader) -> Iterator[BagReader]:
    """``bag`` as an open :class:`BagReader`: a path is opened (and closed after the block), an
    open reader is used as it is (and left open). Opening parses every topic's metadata (about
    4 ms per topic with rosbags), so code that reads one bag several times can open it once."""
    if isinstance(bag, BagReader):
        yield bag
        return
    with BagReader(bag) as r:
        yield r


class BagWriter:
    """Write a rosbag2 bag directory (storage MCAP, metadata.yaml version 9).

    ::

        with BagWriter(out_dir) as bag:
            bag.add_topic("/camera/image_raw", "sensor_msgs/msg/Image")
            bag.write("/camera/image_raw", stamp_ns, cdr_bytes)

    The bag is finalised (MCAP summary, metadata.yaml) by :meth:`close`; a bag whose writer was
    never closed is truncated. Raises BagError if ``path`` exists or the type is unknown.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if self.path.exists():
            raise BagError(
                f"output bag {str(self.path)!r} exists already; choose another path or delete it"
            )
        if not self.path.parent.is_dir():
            raise BagError(f"folder {str(self.path.parent)!r} does not exist; create it first")
        self._writer = _Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        self._conns: dict[str, Connection] = {}
        self.counts: dict[str, int] = {}
        """Messages written per topic."""

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def add_topic(self, topic: str, msgtype: str) -> None:
        """Declare ``topic`` of ``msgtype`` (e.g. ``sensor_msgs/msg/Image``); idempotent."""
        if topic in self._conns:
            if self._conns[topic].msgtype != msgtype:
                raise BagError(
                    f"topic {topic} was added as {self._conns[topic].msgtype}, now as {msgtype}; "
                    "one topic carries one type"
                )
            return
        store = typestore()
        if msgtype not in store.fielddefs:
            raise BagError(
                f"unknown message type {msgtype!r}; it is neither a ROS 2 Jazzy type nor one of "
                f"{CUSTOM_PACKAGES}: add its .msg to msg_schemas/ and rebuild"
            )
        try:
            conn = self._writer.add_connection(topic, msgtype, typestore=store)
        except WriterError as err:
            raise BagError(f"cannot add {topic} to {str(self.path)!r}: {err}") from err
        self._conns[topic] = conn
        self.counts[topic] = 0

    @property
    def topics(self) -> dict[str, str]:
        """Topic -> type of every topic added so far."""
        return {t: c.msgtype for t, c in self._conns.items()}

    def write(self, topic: str, stamp_ns: int, data: bytes | memoryview) -> None:
        """Append raw CDR bytes ``data`` on ``topic`` (added before) at log time ``stamp_ns``."""
        conn = self._conns.get(topic)
        if conn is None:
            raise BagError(f"topic {topic} was not added to the writer; call add_topic first")
        self._writer.write(conn, int(stamp_ns), data)
        self.counts[topic] += 1

    def write_msg(self, topic: str, stamp_ns: int, msg: object) -> None:
        """Serialise a rosbags message object (of the topic's type) and append it."""
        conn = self._conns.get(topic)
        if conn is None:
            raise BagError(f"topic {topic} was not added to the writer; call add_topic first")
        self.write(topic, stamp_ns, typestore().serialize_cdr(msg, conn.msgtype))

    def close(self) -> None:
        """Finalise the bag (MCAP summary and metadata.yaml). Safe to call twice."""
        if self._writer.storage is not None:
            self._writer.close()
