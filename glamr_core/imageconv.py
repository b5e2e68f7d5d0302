"""sensor_msgs Image / CompressedImage <-> numpy, without ROS (this project's cv_bridge).

Public API:

- :func:`image_to_array` (``msg`` -> array): a raw image as ``(H, W, C)`` or ``(H, W)`` numpy
  array, row padding (``step > width * channels * bytes``) removed, byte order fixed.
- :func:`array_to_image` (array -> :class:`ImageFields`) and :func:`fill_image` (array -> sets the
  fields of a message object in place, rclpy or rosbags).
- :func:`compressed_to_array` / :func:`array_to_compressed`: CompressedImage (``jpeg``, ``png``;
  also image_transport's ``"rgb8; jpeg compressed bgr8"`` format strings) <-> array.
- :func:`convert_color`: between the supported encodings of equal depth.

Messages are duck-typed: anything with the fields ``encoding, height, width, step, data`` (and
optionally ``is_bigendian``), such as an rclpy ``sensor_msgs.msg.Image``, a rosbags message
object, or an :class:`ImageFields` tuple. Compressed messages need ``format`` and ``data``.

Encodings (channel order as named; arrays are ``uint8`` unless noted):

=========  ==============  =====================
encoding   array shape     dtype
=========  ==============  =====================
rgb8       (H, W, 3)       uint8
bgr8       (H, W, 3)       uint8
rgba8      (H, W, 4)       uint8
bgra8      (H, W, 4)       uint8
mono8      (H, W)          uint8
mono16     (H, W)          uint16
=========  ==============  =====================

Anything else raises :class:`glamr_core.errors.EncodingError` naming the supported set.
"""

from __future__ import annotations

import array
from typing import Any, Literal, NamedTuple

import cv2
import numpy as np
import numpy.typing as npt

from glamr_core.errors import EncodingError, InputDataError

# encoding -> (channels, dtype)
ENCODINGS: dict[str, tuple[int, type[np.generic]]] = {
    "rgb8": (3, np.uint8),
    "bgr8": (3, np.uint8),
    "rgba8": (4, np.uint8),
    "bgra8": (4, np.uint8),
    "mono8": (1, np.uint8),
    "mono16": (1, np.uint16),
}
COMPRESSED_FORMATS = ("jpeg", "png")

# (from, to) -> cv2 conversion code, for 8-bit encodings
_CV_CODES: dict[tuple[str, str], int] = {
    ("rgb8", "bgr8"): cv2.COLOR_RGB2BGR,
    ("bgr8", "rgb8"): cv2.COLOR_BGR2RGB,
    ("rgb8", "mono8"): cv2.COLOR_RGB2GRAY,
    ("bgr8", "mono8"): cv2.COLOR_BGR2GRAY,
    ("mono8", "rgb8"): cv2.COLOR_GRAY2RGB,
    ("mono8", "bgr8"): cv2.COLOR_GRAY2BGR,
    ("rgba8", "rgb8"): cv2.COLOR_RGBA2RGB,
    ("bgra8", "bgr8"): cv2.COLOR_BGRA2BGR,
    ("rgba8", "bgr8"): cv2.COLOR_RGBA2BGR,
    ("bgra8", "rgb8"): cv2.COLOR_BGRA2RGB,
    ("rgb8", "rgba8"): cv2.COLOR_RGB2RGBA,
    ("bgr8", "bgra8"): cv2.COLOR_BGR2BGRA,
    ("rgb8", "bgra8"): cv2.COLOR_RGB2BGRA,
    ("bgr8", "rgba8"): cv2.COLOR_BGR2RGBA,
    ("rgba8", "bgra8"): cv2.COLOR_RGBA2BGRA,
    ("bgra8", "rgba8"): cv2.COLOR_BGRA2RGBA,
    ("rgba8", "mono8"): cv2.COLOR_RGBA2GRAY,
    ("bgra8", "mono8"): cv2.COLOR_BGRA2GRAY,
    ("mono8", "rgba8"): cv2.COLOR_GRAY2RGBA,
    ("mono8", "bgra8"): cv2.COLOR_GRAY2BGRA,
}


class ImageFields(NamedTuple):
    """The fields of a sensor_msgs/Image that carry pixels."""

    encoding: str
    height: int
    width: int
    step: int
    """Bytes per row (>= width * channels * bytes per channel)."""
    data: bytes
    is_bigendian: int = 0


def _spec(encoding: str) -> tuple[int, type[np.generic]]:
    spec = ENCODINGS.get(encoding)
    if spec is None:
        raise EncodingError(
            f"unsupported image encoding {encoding!r}; supported: {sorted(ENCODINGS)}. "
            "Re-encode the source (e.g. glamr make-bag writes rgb8) or add it to imageconv"
        )
    return spec


def _as_bytes_view(data: Any) -> memoryview:
    """A flat byte view of a message's ``data`` (bytes, array.array, numpy, list)."""
    if isinstance(data, np.ndarray):
        return memoryview(np.ascontiguousarray(data, dtype=np.uint8).reshape(-1).data)
    if isinstance(data, bytes | bytearray | memoryview | array.array):
        return memoryview(data).cast("B")
    return memoryview(bytes(data))


def image_to_array(msg: Any) -> npt.NDArray[Any]:
    """Pixels of a raw Image message as ``(H, W, C)`` (or ``(H, W)`` for mono) numpy array.

    The result is a read-only view on the message's bytes when no copy is needed (no padding,
    native byte order); ``.copy()`` it to modify. Raises EncodingError for unknown encodings or
    a ``data`` size that does not match ``step * height``.
    """
    encoding = str(msg.encoding)
    channels, dtype = _spec(encoding)
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    itemsize = np.dtype(dtype).itemsize
    row = width * channels * itemsize
    buf = _as_bytes_view(msg.data)
    if step < row or len(buf) < step * height:
        raise EncodingError(
            f"{encoding} image {width}x{height} with step {step} needs {step * height} bytes "
            f"(step >= {row}), got {len(buf)}: the message is malformed"
        )
    rows = np.frombuffer(buf, dtype=np.uint8, count=step * height).reshape(height, step)
    if step != row:
        rows = rows[:, :row]
    shape = (height, width) if channels == 1 else (height, width, channels)
    if itemsize == 1:
        return rows.reshape(shape)
    order: Literal[">", "<"] = ">" if getattr(msg, "is_bigendian", 0) else "<"
    wire = np.ascontiguousarray(rows).view(np.dtype(dtype).newbyteorder(order))
    pixels = wire.astype(dtype, copy=False)
    return pixels.reshape(shape)


def array_to_image(pixels: npt.NDArray[Any], encoding: str) -> ImageFields:
    """Pack ``pixels`` ``(H, W, C)`` / ``(H, W)`` as Image fields (no padding, little-endian).

    Raises EncodingError if the array's shape or dtype does not fit ``encoding``.
    """
    channels, dtype = _spec(encoding)
    if pixels.dtype != dtype:
        raise EncodingError(f"{encoding} needs dtype {np.dtype(dtype).name}, got {pixels.dtype}")
    if channels == 1 and pixels.ndim == 3 and pixels.shape[2] == 1:
        pixels = pixels[:, :, 0]
    ok = pixels.ndim == 2 if channels == 1 else pixels.ndim == 3 and pixels.shape[2] == channels
    if not ok:
        want = "(H, W)" if channels == 1 else f"(H, W, {channels})"
        raise EncodingError(f"{encoding} needs an array of shape {want}, got {pixels.shape}")
    height, width = int(pixels.shape[0]), int(pixels.shape[1])
    data = np.ascontiguousarray(pixels, dtype=np.dtype(dtype).newbyteorder("<")).tobytes()
    return ImageFields(encoding, height, width, width * channels * pixels.itemsize, data, 0)


def fill_image(msg: Any, pixels: npt.NDArray[Any], encoding: str) -> Any:
    """Set the pixel fields of an Image message object (rclpy or rosbags) from ``pixels``.

    rclpy messages get ``data`` as ``array.array('B')`` (its fast path), rosbags messages (whose
    ``data`` is a numpy array) a ``uint8`` array. Returns ``msg``.
    """
    fields = array_to_image(pixels, encoding)
    msg.encoding = fields.encoding
    msg.height = fields.height
    msg.width = fields.width
    msg.step = fields.step
    msg.is_bigendian = 0
    if isinstance(getattr(msg, "data", None), np.ndarray):
        msg.data = np.frombuffer(fields.data, dtype=np.uint8)
    else:
        msg.data = array.array("B", fields.data)
    return msg


def _compressed_kind(fmt: str) -> str:
    """``jpeg`` or ``png`` from a CompressedImage.format string."""
    text = fmt.lower()
    if "jpeg" in text or "jpg" in text:
        return "jpeg"
    if "png" in text:
        return "png"
    raise EncodingError(
        f"unsupported CompressedImage format {fmt!r}; supported: {list(COMPRESSED_FORMATS)} "
        "(image_transport strings like 'rgb8; jpeg compressed bgr8' are fine)"
    )


def check_message(msgtype: str, msg: Any) -> None:
    """EncodingError unless an Image / CompressedImage ``msg`` is in a supported encoding.

    Other message types pass. ``msgtype`` is the ROS type name (``sensor_msgs/msg/Image``).
    """
    if msgtype == "sensor_msgs/msg/Image":
        _spec(str(msg.encoding))
    elif msgtype == "sensor_msgs/msg/CompressedImage":
        _compressed_kind(str(msg.format))


def convert_color(pixels: npt.NDArray[Any], src: str, dst: str) -> npt.NDArray[Any]:
    """Convert ``pixels`` from encoding ``src`` to ``dst`` (same array if equal).

    Supported: any pair among rgb8, bgr8, rgba8, bgra8, mono8; mono16 only to itself.
    """
    _spec(src)
    _spec(dst)
    if src == dst:
        return pixels
    code = _CV_CODES.get((src, dst))
    if code is None:
        raise EncodingError(f"no conversion from {src} to {dst}; convert mono16 yourself")
    return np.asarray(cv2.cvtColor(np.ascontiguousarray(pixels), code))


def compressed_to_array(msg: Any, encoding: str = "rgb8") -> npt.NDArray[Any]:
    """Decode a CompressedImage (``format``, ``data``) into an array of ``encoding``.

    Raises EncodingError for unsupported formats and for bytes that do not decode.
    """
    kind = _compressed_kind(str(msg.format))
    buf = np.frombuffer(_as_bytes_view(msg.data), dtype=np.uint8)
    flag = cv2.IMREAD_UNCHANGED if encoding == "mono16" else cv2.IMREAD_COLOR
    if encoding == "mono8":
        flag = cv2.IMREAD_GRAYSCALE
    decoded = cv2.imdecode(buf, flag)
    if decoded is None:
        raise EncodingError(f"{kind} data of {len(buf)} bytes does not decode: corrupt image")
    if encoding == "mono16":
        if decoded.dtype != np.uint16 or decoded.ndim != 2:
            raise EncodingError("mono16 needs a 16-bit single-channel png")
        return np.asarray(decoded)
    if encoding == "mono8":
        return np.asarray(decoded)
    return convert_color(np.asarray(decoded), "bgr8", encoding)


def colour_image(msg: Any, compressed: bool, encoding: str = "rgb8") -> npt.NDArray[Any]:
    """A colour frame for stage I from an Image (``compressed`` False) or CompressedImage.

    Raises EncodingError (unknown encoding, data of the wrong size, undecodable bytes) or
    InputDataError (a mono image, an image without pixels): what stage I rejects, and what
    ``glamr run``'s pre-flight check finds before anything starts.
    """
    if compressed:
        return compressed_to_array(msg, encoding)
    pixels = image_to_array(msg)
    if pixels.shape[0] < 2 or pixels.shape[1] < 2:  # 0x0: cv2 asserts on it
        raise InputDataError(f"a {msg.width}x{msg.height} image has no pixels")
    if pixels.ndim != 3:
        raise InputDataError(f"stage I needs a colour image, got {msg.encoding}")
    return convert_color(pixels, str(msg.encoding), encoding)


def array_to_compressed(
    pixels: npt.NDArray[Any], encoding: str, fmt: str = "jpeg", quality: int = 90
) -> tuple[str, bytes]:
    """Encode ``pixels`` (of ``encoding``) as ``(format, data)`` for a CompressedImage.

    Args:
        pixels: ``(H, W, C)`` / ``(H, W)`` array of ``encoding``.
        encoding: the pixels' encoding (see the table at the top).
        fmt: ``jpeg`` or ``png``.
        quality: JPEG quality 1-100 (ignored for png).
    Returns:
        ``(format, data)``: format is ``"<encoding>; <fmt> compressed bgr8"`` (image_transport
        style; ``mono8`` / ``mono16`` for grey) and data the file bytes.
    """
    kind = _compressed_kind(fmt)
    array_to_image(pixels, encoding)  # validates shape and dtype
    if encoding in ("mono8", "mono16"):
        if kind == "jpeg" and encoding == "mono16":
            raise EncodingError("jpeg cannot hold mono16; use png")
        src, stored = pixels, encoding
    else:
        src, stored = convert_color(pixels, encoding, "bgr8"), "bgr8"
    params = [cv2.IMWRITE_JPEG_QUALITY, int(quality)] if kind == "jpeg" else []
    ok, out = cv2.imencode(".jpg" if kind == "jpeg" else ".png", src, params)
    if not ok:
        raise EncodingError(f"cv2 could not encode a {pixels.shape} {encoding} image as {kind}")
    return f"{encoding}; {kind} compressed {stored}", out.tobytes()
