"""BlazePose model files: where they live, how they are fetched, how they are loaded.

The two TFLite files come out of the ``mediapipe==0.10.14`` wheel on PyPI (Apache-2.0; later
releases no longer ship the pose models). They are extracted into a cache folder and checked by
sha256. They run under ``ai-edge-litert`` (the maintained TFLite runtime; works with numpy 2).

A third file is derived from the landmark model at set-up (:func:`prune_outputs`): the same
graph without its person-segmentation output and the ops that only feed it (a 256x256 mask this
project never reads). Every other output is bit-identical; one run costs about 10 instead of
16 ms on one core. A fourth is that one with its middle stages quantized to int8
(:data:`POSE_LANDMARK_INT8MID`, glamr_core.perception.quantize, from committed calibration
ranges): about 30 % less time per run, landmarks a median 0.6 px (256-px ROI) from the float
ones. Both are written beside the fetched files and sha256-checked like them.

Cache folder: ``$GLAMR_BLAZEPOSE_DIR`` if set, else ``<repo>/data_cache/blazepose``.
Fetch: ``python scripts/fetch_blazepose.py`` (uses ``pip download``).
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from glamr_core.errors import ModelError
from glamr_core.paths import repo_root

MEDIAPIPE_VERSION = "0.10.14"
FETCH_COMMAND = "python scripts/fetch_blazepose.py"


@dataclass(frozen=True)
class ModelFile:
    """One model file inside the mediapipe wheel.

    Attributes:
        name: file name in the cache folder.
        wheel_path: path inside the wheel (a zip).
        sha256: expected digest.
        size: expected size in bytes.
    """

    name: str
    wheel_path: str
    sha256: str
    size: int


POSE_DETECTOR = ModelFile(
    "pose_detection.tflite",
    "mediapipe/modules/pose_detection/pose_detection.tflite",
    "9ba9dd3d42efaaba86b4ff0122b06f29c4122e756b329d89dca1e297fd8f866c",
    2_959_046,
)
POSE_LANDMARK_FULL = ModelFile(
    "pose_landmark_full.tflite",
    "mediapipe/modules/pose_landmark/pose_landmark_full.tflite",
    "e9a5c5cb17f736fafd4c2ec1da3b3d331d6edbe8a0d32395855aeb2cdfd64b9f",
    6_440_512,
)
MODEL_FILES = (POSE_DETECTOR, POSE_LANDMARK_FULL)


@dataclass(frozen=True)
class DerivedModelFile:
    """A model file made at set-up from a fetched one by :func:`prune_outputs` and, with
    ``int8_ops``, :func:`glamr_core.perception.quantize.quantize_ops`.

    Attributes:
        name: file name in the cache folder.
        source: the fetched file it is made from.
        drop_outputs: names of the source's graph outputs that are removed, with every op that
            only fed them.
        sha256: expected digest of the result (deterministic for the pinned ai-edge-litert
            and ai-edge-quantizer).
        size: expected size in bytes.
        int8_ops: op index spans (inclusive, in the weight-folded graph) quantized to int8
            with the committed activation ranges in ``ranges``; empty: all float.
        ranges: file name of those ranges in ``glamr_core/data`` (written by ``python -m
            glamr_core.perception.cli calibrate``).
    """

    name: str
    source: ModelFile
    drop_outputs: tuple[str, ...]
    sha256: str
    size: int
    int8_ops: tuple[tuple[int, int], ...] = ()
    ranges: str = "pose_landmark_int8_ranges.json"


# the landmark model without its segmentation mask (output "Identity_2", (1, 256, 256, 1))
POSE_LANDMARK_FULL_NOSEG = DerivedModelFile(
    "pose_landmark_full_noseg.tflite",
    POSE_LANDMARK_FULL,
    ("Identity_2",),
    "18994b04bf6401b665e7272e4d58c3cfcda02a5dbf1e646930937935095aa8ad",
    6_430_056,
)
# the same, with its 32x32, 16x16 and 8x8 stages (ops 15-68) in int8: about 30 % less time per
# run, landmarks a median 0.6 px (256-px ROI) from the float model's (quantize.py)
POSE_LANDMARK_INT8MID = DerivedModelFile(
    "pose_landmark_full_noseg_int8mid.tflite",
    POSE_LANDMARK_FULL,
    ("Identity_2",),
    "dfe6557fe0c913235df20c04de0d782b79f5f8e9fa2100505a5502d34e556664",
    8_407_824,
    int8_ops=((15, 68),),
)
# the person detector with its 28x28 to 7x7 backbone stages and its feature pyramid (ops 15-84)
# in int8: about half the time per run on a VNNI CPU, detections on vtest crops the same
# (docs/stage1.md, round 12)
POSE_DETECTOR_INT8MID = DerivedModelFile(
    "pose_detection_int8mid.tflite",
    POSE_DETECTOR,
    (),
    "7570ea1fb2b915d01257f0d230ba328cd486f850e54f90c5a13d0e9d838a0c5b",
    3_728_144,
    int8_ops=((15, 84),),
    ranges="pose_detection_int8_ranges.json",
)
DERIVED_FILES = (POSE_LANDMARK_FULL_NOSEG, POSE_LANDMARK_INT8MID, POSE_DETECTOR_INT8MID)


def default_model_dir() -> Path:
    """The cache folder: ``$GLAMR_BLAZEPOSE_DIR`` or ``<repo>/data_cache/blazepose``."""
    env = os.environ.get("GLAMR_BLAZEPOSE_DIR")
    if env:
        return Path(env)
    return repo_root() / "data_cache" / "blazepose"


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _verified(path: Path, sha256: str) -> bool:
    """Whether ``path`` is a file with this sha256."""
    return path.is_file() and _sha256(path.read_bytes()) == sha256


def prune_outputs(model: bytes, drop: tuple[str, ...]) -> bytes:
    """A TFLite flatbuffer without the graph outputs named in ``drop`` and without every op
    whose results no remaining output needs (the weights only they used are emptied). The
    remaining ops, tensors and weights are untouched, so the remaining outputs are the same
    numbers. Raises ModelError if a name is not an output."""
    from ai_edge_litert.tools import flatbuffer_utils

    m = flatbuffer_utils.read_model_from_bytearray(bytearray(model))
    if len(m.subgraphs) != 1:
        raise ModelError(f"prune_outputs expects a single-graph model, got {len(m.subgraphs)}")
    sg = m.subgraphs[0]
    names = {sg.tensors[i].name.decode(): int(i) for i in sg.outputs}
    missing = [d for d in drop if d not in names]
    if missing:
        raise ModelError(f"outputs {missing} not in the model (it has {sorted(names)})")
    sg.outputs = [names[n] for n in names if n not in drop]
    while True:  # drop ops whose results nothing needs, until none is left
        needed = {int(i) for i in sg.outputs}
        for op in sg.operators:
            needed.update(int(i) for i in op.inputs if i >= 0)
        live = [op for op in sg.operators if any(int(o) in needed for o in op.outputs)]
        if len(live) == len(sg.operators):
            break
        sg.operators = live
    used = {int(i) for i in sg.inputs} | {int(i) for i in sg.outputs}
    for op in sg.operators:
        used.update(int(i) for i in op.inputs if i >= 0)
        used.update(int(i) for i in op.outputs)
    used_buffers = {sg.tensors[i].buffer for i in used}
    for i, t in enumerate(sg.tensors):
        if i not in used and t.buffer not in used_buffers and t.buffer > 0:
            m.buffers[t.buffer].data = None  # weights of removed ops only
    return bytes(flatbuffer_utils.convert_object_to_bytearray(m))


def pruned_source(model: DerivedModelFile, model_dir: Path | None = None) -> bytes:
    """``model``'s fetched source (sha256-verified) without its ``drop_outputs``: the graph
    :func:`derive_model` quantizes (after ``quantize.fold_weights``), so also the one its
    activation ranges must be calibrated on."""
    folder = default_model_dir() if model_dir is None else model_dir
    src = model_path(model.source, folder).read_bytes()
    if _sha256(src) != model.source.sha256:
        raise ModelError(
            f"{folder / model.source.name} has sha256 {_sha256(src)}, expected "
            f"{model.source.sha256}; delete it and run `{FETCH_COMMAND}` again"
        )
    return prune_outputs(src, model.drop_outputs)


def derive_model(model: DerivedModelFile, model_dir: Path | None = None) -> Path:
    """Make ``model`` from its (fetched, verified) source in the cache folder; quick, offline."""
    folder = default_model_dir() if model_dir is None else model_dir
    data = pruned_source(model, folder)
    if model.int8_ops:
        from glamr_core.perception import quantize

        ranges_path = quantize.ranges_path(model)
        spans, ranges = quantize.load_ranges(ranges_path)
        if tuple(spans) != model.int8_ops:
            raise ModelError(
                f"{ranges_path} holds ranges for ops {spans}, {model.name} needs "
                f"{list(model.int8_ops)}; recompute them (python -m "
                "glamr_core.perception.cli calibrate VIDEO)"
            )
        data = quantize.quantize_ops(quantize.fold_weights(data), spans, ranges)
    if _sha256(data) != model.sha256:
        raise ModelError(
            f"deriving {model.name} from {model.source.name} gave sha256 {_sha256(data)}, "
            f"expected {model.sha256}; use ai-edge-litert==2.3.0 and ai-edge-quantizer==0.10.0 "
            "(requirements.txt), whose flatbuffer writer and quantizer made it"
        )
    tmp = folder / (model.name + ".part")
    tmp.write_bytes(data)
    tmp.replace(folder / model.name)
    return folder / model.name


def model_path(model: ModelFile | DerivedModelFile, model_dir: Path | None = None) -> Path:
    """Path of a fetched, verified model file; raises ModelError naming the fetch command. A
    derived file that is missing is made from its source first (when that is there)."""
    folder = default_model_dir() if model_dir is None else model_dir
    if isinstance(model, DerivedModelFile) and not (folder / model.name).is_file():
        derive_model(model, folder)
    path = folder / model.name
    if not path.is_file():
        raise ModelError(
            f"BlazePose model file {path} is missing; fetch it with `{FETCH_COMMAND}` "
            f"(or `--dest {folder}`), which extracts it from the mediapipe=={MEDIAPIPE_VERSION} "
            "wheel on PyPI"
        )
    if path.stat().st_size != model.size:
        raise ModelError(
            f"BlazePose model file {path} has {path.stat().st_size} bytes, expected "
            f"{model.size}; delete it and run `{FETCH_COMMAND}` again"
        )
    return path


def extract_from_wheel(wheel: Path, dest: Path) -> list[Path]:
    """Extract and sha256-check the model files from a mediapipe wheel into ``dest``."""
    dest.mkdir(parents=True, exist_ok=True)
    out = []
    try:
        with zipfile.ZipFile(wheel) as zf:
            for model in MODEL_FILES:
                data = zf.read(model.wheel_path)
                if _sha256(data) != model.sha256:
                    raise ModelError(
                        f"{model.wheel_path} in {wheel} has sha256 {_sha256(data)}, expected "
                        f"{model.sha256}; use the mediapipe=={MEDIAPIPE_VERSION} wheel"
                    )
                tmp = dest / (model.name + ".part")
                tmp.write_bytes(data)
                tmp.replace(dest / model.name)
                out.append(dest / model.name)
    except (zipfile.BadZipFile, KeyError) as err:
        raise ModelError(f"{wheel} is not a mediapipe=={MEDIAPIPE_VERSION} wheel: {err}") from err
    return out


def fetch_models(dest: Path | None = None, wheel: Path | None = None) -> list[Path]:
    """Make sure the model files are in ``dest`` (downloading the wheel with pip if needed), and
    the derived ones (:data:`DERIVED_FILES`) made from them.

    Quick when the files are already there and verified.
    """
    folder = default_model_dir() if dest is None else dest
    fetched = _fetch_sources(folder, wheel)
    derived = []
    for d in DERIVED_FILES:
        path = folder / d.name
        if not _verified(path, d.sha256):
            derive_model(d, folder)
        derived.append(path)
    return fetched + derived


def _fetch_sources(folder: Path, wheel: Path | None) -> list[Path]:
    if all(_verified(folder / m.name, m.sha256) for m in MODEL_FILES):
        return [folder / m.name for m in MODEL_FILES]
    if wheel is not None:
        return extract_from_wheel(wheel, folder)
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [
            sys.executable, "-m", "pip", "download", f"mediapipe=={MEDIAPIPE_VERSION}",
            "--no-deps", "--only-binary=:all:", "--disable-pip-version-check", "-q", "-d", tmp,
        ]  # fmt: skip
        res = subprocess.run(cmd, capture_output=True, text=True, check=False)
        wheels = sorted(Path(tmp).glob("mediapipe-*.whl"))
        if res.returncode != 0 or not wheels:
            raise ModelError(
                f"`{' '.join(cmd)}` failed ({res.stderr.strip()[-400:]}); a mediapipe "
                f"{MEDIAPIPE_VERSION} wheel exists for CPython 3.9-3.12 on x86_64/aarch64 Linux. "
                "Download one elsewhere and pass it with --wheel"
            )
        return extract_from_wheel(wheels[0], folder)


def load_interpreter(
    model: ModelFile | DerivedModelFile, model_dir: Path | None = None, num_threads: int = 1
) -> Any:
    """A ready (allocated) litert Interpreter for ``model``, pinned to ``num_threads``."""
    path = model_path(model, model_dir)
    try:
        from ai_edge_litert.interpreter import Interpreter
    except ImportError as err:
        raise ModelError(
            "ai-edge-litert is not installed; run `pip install ai-edge-litert==2.3.0` "
            "(it is in requirements.txt)"
        ) from err
    try:
        interp = Interpreter(model_path=str(path), num_threads=num_threads)
        interp.allocate_tensors()
    except (ValueError, RuntimeError) as err:
        raise ModelError(f"cannot load {path}: {err}; run `{FETCH_COMMAND}` again") from err
    return interp
