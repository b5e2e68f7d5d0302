"""glamr_core.bagio: typestore hashes, write/read round trip (rosbags and mcap), bad bags."""

from __future__ import annotations

import json
import struct
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from glamr_core import bagio
from glamr_core.errors import BagError
from tests.bag_helpers import IMAGE_TOPIC, T0_NS, frame_pixels, write_image_bag


def _generated_hashes() -> dict[str, str]:
    """type name -> RIHS01 hash from the rosidl-generated .json files rclpy was built from."""
    out: dict[str, str] = {}
    for package in (*bagio.CUSTOM_PACKAGES, "sensor_msgs"):
        # the build the typestore reads (an AMENT_PREFIX_PATH overlay first, as rclpy)
        dirs = [d for d in bagio._msg_dirs(package) if any(d.glob("*.json"))]
        where = dirs[0] if dirs else Path(sys.prefix) / "share" / package / "msg"
        for path in where.glob("*.json"):
            for entry in json.loads(path.read_text())["type_hashes"]:
                out[entry["type_name"]] = entry["hash_string"]
    return out


def test_typestore_hashes_equal_the_generated_interface_hashes() -> None:
    store = bagio.typestore()
    generated = _generated_hashes()
    custom = [t for t in generated if t.split("/")[0] in bagio.CUSTOM_PACKAGES]
    assert len(custom) >= 10  # glamr_msgs (8) + hri_msgs (4) + tf2_msgs (1)
    for typename, expected in generated.items():
        assert store.hash_rihs01(typename) == expected, typename


def _ids_list(stamp_ns: int, ids: list[str]) -> object:
    """A rosbags hri_msgs/msg/IdsList (a custom type built from msg_schemas/)."""
    types = bagio.typestore().types
    header = types["std_msgs/msg/Header"](
        stamp=types["builtin_interfaces/msg/Time"](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9),
        frame_id="camera_optical",
    )
    return types["hri_msgs/msg/IdsList"](header=header, ids=ids)


def test_write_then_read_back_with_rosbags_and_mcap(tmp_path: Path) -> None:
    out = tmp_path / "bag"
    stamps = write_image_bag(out, 5, height=48, width=64)
    with bagio.BagWriter(tmp_path / "bag2") as bag:
        bag.add_topic("/humans/bodies/tracked", "hri_msgs/msg/IdsList")
        bag.write_msg("/humans/bodies/tracked", T0_NS, _ids_list(T0_NS, ["a1", "b2"]))
    meta = (out / "metadata.yaml").read_text()
    assert "version: 9" in meta and "storage_identifier: mcap" in meta

    with bagio.BagReader(out) as reader:
        assert reader.topics == {
            IMAGE_TOPIC: bagio.TopicInfo(IMAGE_TOPIC, "sensor_msgs/msg/Image", 5)
        }
        msgs = list(reader.messages())
        assert [m.stamp_ns for m in msgs] == stamps
        img = reader.deserialize(msgs[3])
        assert img.encoding == "rgb8"
        assert np.array_equal(img.data.reshape(48, 64, 3), frame_pixels(3, 48, 64))
        assert bagio.header_stamp_ns(msgs[3].data) == stamps[3]

    # The mcap library with the ROS 2 decoder reads both bags, custom type included.
    for bagdir, topic in ((out, IMAGE_TOPIC), (tmp_path / "bag2", "/humans/bodies/tracked")):
        (mcap_file,) = bagdir.glob("*.mcap")
        with mcap_file.open("rb") as f:
            reader2 = make_reader(f, decoder_factories=[DecoderFactory()])
            decoded = list(reader2.iter_decoded_messages())
        assert decoded and all(ch.topic == topic for _s, ch, _m, _d in decoded)
        if topic == IMAGE_TOPIC:
            assert bytes(decoded[3][3].data) == frame_pixels(3, 48, 64).tobytes()
        else:
            assert list(decoded[0][3].ids) == ["a1", "b2"]
            assert decoded[0][3].header.stamp.sec == T0_NS // 10**9
            assert decoded[0][0].name == "hri_msgs/msg/IdsList"


def test_bare_mcap_file_and_selection(tmp_path: Path) -> None:
    stamps = write_image_bag(tmp_path / "bag", 30, fps=10.0, height=8, width=8)
    (mcap_file,) = (tmp_path / "bag").glob("*.mcap")
    with bagio.BagReader(mcap_file) as reader:
        assert reader.message_count == 30
        sel = list(reader.messages([IMAGE_TOPIC], start_offset_s=1.0, duration_s=1.0))
        # [1.0 s, 2.0 s): frames 10..19
        assert [m.stamp_ns for m in sel] == stamps[10:20]
        assert reader.check_stamps([IMAGE_TOPIC]) == 30


def test_missing_path_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(BagError, match="does not exist"):
        bagio.BagReader(tmp_path / "nope")
    (tmp_path / "dir").mkdir()
    with pytest.raises(BagError, match=r"no metadata\.yaml"):
        bagio.BagReader(tmp_path / "dir")


def test_truncated_mcap_is_a_clear_error(tmp_path: Path) -> None:
    write_image_bag(tmp_path / "bag", 10, height=48, width=64)
    (mcap_file,) = (tmp_path / "bag").glob("*.mcap")
    raw = mcap_file.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(BagError, match="truncated"), bagio.BagReader(cut) as reader:
        reader.check_stamps()


def _records(raw: bytes) -> list[tuple[int, int]]:
    """(opcode, offset) of each top-level MCAP record after the magic."""
    pos, out = 8, []
    while pos < len(raw) - 8:
        out.append((raw[pos], pos))
        pos += 9 + struct.unpack_from("<Q", raw, pos + 1)[0]
    return out


def test_corrupt_mcap_is_a_clear_error(tmp_path: Path) -> None:
    write_image_bag(tmp_path / "bag", 10, height=48, width=64)
    (mcap_file,) = (tmp_path / "bag").glob("*.mcap")
    raw = bytearray(mcap_file.read_bytes())
    chunk = next(pos for op, pos in _records(bytes(raw)) if op == 0x06)
    # Clobber the chunk's header (times, sizes, compression): the index still lists 10 messages.
    raw[chunk + 9 + 28 : chunk + 9 + 56] = b"\xff" * 28
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(raw))
    with pytest.raises(BagError, match="corrupt"), bagio.BagReader(bad) as reader:
        reader.check_stamps()
    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(b"this is not an mcap file at all" * 10)
    with pytest.raises(BagError, match="cannot read bag"):
        bagio.BagReader(garbage)


def test_empty_bag_is_a_clear_error(tmp_path: Path) -> None:
    with bagio.BagWriter(tmp_path / "empty") as bag:
        bag.add_topic(IMAGE_TOPIC, "sensor_msgs/msg/Image")
    with pytest.raises(BagError, match="holds no messages"):
        bagio.BagReader(tmp_path / "empty")


def test_missing_topic_lists_the_topics_there_are(tmp_path: Path) -> None:
    write_image_bag(tmp_path / "bag", 3, height=8, width=8)
    with (
        bagio.BagReader(tmp_path / "bag") as reader,
        pytest.raises(BagError, match=r"not in bag .*it has: /camera/image_raw"),
    ):
        list(reader.messages(["/camera/nope"]))


def test_header_stamps_going_backwards_are_refused(tmp_path: Path) -> None:
    heads = [T0_NS + i * 33_000_000 for i in range(6)]
    heads[4] = heads[2]  # frame 4 is stamped before frame 3
    write_image_bag(tmp_path / "bag", 6, height=8, width=8, header_stamps_ns=heads)
    with (
        bagio.BagReader(tmp_path / "bag") as reader,
        pytest.raises(BagError, match="stamps go backwards on /camera/image_raw"),
    ):
        reader.check_stamps()


def test_writer_refuses_existing_path_and_unknown_type(tmp_path: Path) -> None:
    (tmp_path / "x").mkdir()
    with pytest.raises(BagError, match="exists already"):
        bagio.BagWriter(tmp_path / "x")
    with bagio.BagWriter(tmp_path / "y") as bag, pytest.raises(BagError, match="unknown message"):
        bag.add_topic("/a", "no_msgs/msg/Nope")


def test_flipped_pixel_bytes_fail_the_chunk_crc(tmp_path: Path) -> None:
    write_image_bag(tmp_path / "bag", 10, height=48, width=64)
    (mcap_file,) = (tmp_path / "bag").glob("*.mcap")
    raw = bytearray(mcap_file.read_bytes())
    chunk = next(pos for op, pos in _records(bytes(raw)) if op == 0x06)
    assert struct.unpack_from("<I", raw, chunk + 9 + 24)[0] != 0  # the CRC is stored
    raw[chunk + 5000] ^= 0xFF  # one pixel byte inside the chunk
    bad = tmp_path / "flipped.mcap"
    bad.write_bytes(bytes(raw))
    with pytest.raises(BagError, match="corrupt"), bagio.BagReader(bad) as reader:
        reader.check_stamps()
    # the mcap library validates the same CRC
    with mcap_file.open("rb") as f:
        assert len(list(make_reader(f, validate_crcs=True).iter_messages())) == 10


def test_opened_opens_a_path_once_and_leaves_an_open_reader_open(tmp_path: Path) -> None:
    """bagio.opened: a path is opened and closed after the block; an open BagReader is used as
    it is and stays open (the summary of a long run opens its outputs bag once)."""
    path = tmp_path / "bag"
    write_image_bag(path, 3, height=8, width=8)
    with bagio.opened(path) as r:
        assert r._reader.is_open and r.topics[IMAGE_TOPIC].msgcount == 3
    assert not r._reader.is_open
    with bagio.BagReader(path) as mine:
        with bagio.opened(mine) as same:
            assert same is mine
        assert mine._reader.is_open
        assert sum(1 for _ in mine.messages([IMAGE_TOPIC])) == 3
