"""Part-int8 BlazePose landmark model: static int8 quantization of a chosen span of its ops.

The shipped TFLite files store their weights as float16 behind DEQUANTIZE ops (the detector
also sparse, behind DENSIFY), which a quantizer cannot see through. :func:`fold_weights` turns
them into plain float32 constants (the same numbers), names each op's outputs ``opNNN/...``
after its index, and adds the ``serving_default`` signature the quantizer addresses.
:func:`quantize_ops` then quantizes the ops in the given index spans to int8 (per-channel
weights, per-tensor activations, ``ai-edge-quantizer``'s static min/max recipe) with activation
ranges read from a file, and leaves every other op float.

The ranges (:data:`LANDMARK_RANGES`, committed) come from :func:`calibrate`: the float model
run on landmark inputs that Stage I itself made on vtest (one in 40 of its 5282 ROI crops). So
the set-up derives the model offline from the fetched file and this small file, and the result
is sha256-checked like the other derived files (``models.POSE_LANDMARK_INT8MID``).

Which ops: measured on 100 held-out vtest crops against the float model (docs/stage1.md,
round 7), int8 in the 128x128 / 64x64 stem (ops 0-14) or in the 4x4 / 2x2 branch that feeds
the pose flag (ops 76-119) moves the 2D landmarks by 2-4 px and flips the pose flag on up to a
quarter of the crops; ops 15-68 (the 32x32, 16x16 and 8x8 stages) move them by a median 0.6 px
(256-px ROI) and flip no flag, at about 30 % less time per run.

Recompute the ranges: ``python -m glamr_core.perception.cli calibrate VIDEO``
(:mod:`glamr_core.perception.cli`, which gathers the crops with Stage I; this module imports
nothing of Stage I, so the model files it derives do not depend on it).
"""

from __future__ import annotations

import contextlib
import io
import json
import warnings
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from glamr_core.errors import ModelError
from glamr_core.paths import repo_root

DATA = repo_root() / "glamr_core" / "data"
LANDMARK_RANGES = DATA / "pose_landmark_int8_ranges.json"
DETECTOR_RANGES = DATA / "pose_detection_int8_ranges.json"
SIGNATURE = "serving_default"


def _flatbuffers() -> tuple[Any, Any]:
    from ai_edge_litert import schema_py_generated as schema
    from ai_edge_litert.tools import flatbuffer_utils

    return flatbuffer_utils, schema


def fold_weights(model: bytes) -> bytes:
    """``model`` with every DEQUANTIZE / DENSIFY of a constant replaced by a float32 constant
    holding its result (read from the interpreter: the same numbers the runtime computes), the
    tensors nothing uses any more removed, each op's non-graph-output tensors renamed
    ``opNNN/<name>`` (NNN: the op's index in the result) and a ``serving_default`` signature.
    Raises ModelError for a model with more than one subgraph."""
    from ai_edge_litert.interpreter import Interpreter, OpResolverType

    fu, s = _flatbuffers()
    m = fu.read_model_from_bytearray(bytearray(model))
    if len(m.subgraphs) != 1:
        raise ModelError(f"fold_weights expects a single-graph model, got {len(m.subgraphs)}")
    with warnings.catch_warnings():  # preserve_all_tensors is "for debugging": so is this use
        warnings.simplefilter("ignore", UserWarning)
        interp = Interpreter(
            model_content=bytes(model),
            experimental_preserve_all_tensors=True,
            experimental_op_resolver_type=OpResolverType.BUILTIN_WITHOUT_DEFAULT_DELEGATES,
        )  # no delegate: it would keep the folded tensors to itself
    interp.allocate_tensors()
    for d in interp.get_input_details():
        interp.set_tensor(d["index"], np.zeros(d["shape"], dtype=d["dtype"]))
    interp.invoke()
    sg = m.subgraphs[0]
    const = {
        i for i, t in enumerate(sg.tensors)
        if t.buffer > 0 and m.buffers[t.buffer].data is not None and len(m.buffers[t.buffer].data)
    }  # fmt: skip
    folding = (s.BuiltinOperator.DEQUANTIZE, s.BuiltinOperator.DENSIFY)
    kept = []
    for op in sg.operators:
        code = m.operatorCodes[op.opcodeIndex].builtinCode
        if code in folding and int(op.inputs[0]) in const:
            out = int(op.outputs[0])
            value = np.asarray(interp.get_tensor(out))
            if sg.tensors[out].type == s.TensorType.FLOAT16:
                value = value.astype(np.float16)
            buf = s.BufferT()
            buf.data = np.frombuffer(value.tobytes(), dtype=np.uint8)
            m.buffers.append(buf)
            sg.tensors[out].buffer = len(m.buffers) - 1
            const.add(out)
            continue
        kept.append(op)
    sg.operators = kept
    graph_io = [int(i) for i in sg.inputs] + [int(i) for i in sg.outputs]
    used = sorted(
        {int(i) for op in sg.operators for i in [*op.inputs, *op.outputs] if i >= 0} | set(graph_io)
    )
    new = {old: k for k, old in enumerate(used)}
    sg.tensors = [sg.tensors[i] for i in used]
    for op in sg.operators:
        op.inputs = [new[int(i)] if i >= 0 else -1 for i in op.inputs]
        op.outputs = [new[int(i)] for i in op.outputs]
    sg.inputs = [new[int(i)] for i in sg.inputs]
    sg.outputs = [new[int(i)] for i in sg.outputs]
    referenced = {int(t.buffer) for t in sg.tensors}
    for k, buf in enumerate(m.buffers):
        if k not in referenced:
            buf.data = None  # the float16 / sparse weights that were folded
    outputs = {int(i) for i in sg.outputs}
    for k, op in enumerate(sg.operators):
        for o in op.outputs:
            if int(o) not in outputs:
                sg.tensors[int(o)].name = f"op{k:03d}/".encode() + sg.tensors[int(o)].name
    sig = s.SignatureDefT()
    sig.signatureKey = SIGNATURE
    sig.subgraphIndex = 0

    def tmap(i: int) -> Any:
        t = s.TensorMapT()
        t.name = sg.tensors[i].name
        t.tensorIndex = int(i)
        return t

    sig.inputs = [tmap(i) for i in sg.inputs]
    sig.outputs = [tmap(i) for i in sg.outputs]
    m.signatureDefs = [sig]
    return bytes(fu.convert_object_to_bytearray(m))


def _recipe(spans: Sequence[tuple[int, int]]) -> list[dict[str, Any]]:
    """ai-edge-quantizer's static int8 recipe for the ops whose index lies in ``spans``
    (inclusive); ops matched by no entry stay float."""
    from ai_edge_quantizer import recipe

    out: list[dict[str, Any]] = []
    for a, b in spans:
        if not 0 <= a <= b:
            raise ModelError(f"op span {(a, b)} must be 0 <= first <= last")
        rx = "^op(" + "|".join(f"{k:03d}" for k in range(a, b + 1)) + ")/"
        for entry in recipe.static_wi8_ai8():
            entry["regex"] = rx
            out.append(entry)
    return out


def _quantizer(folded: bytes, spans: Sequence[tuple[int, int]]) -> Any:
    try:
        from ai_edge_quantizer import quantizer
    except ImportError as err:
        raise ModelError(
            "ai-edge-quantizer is not installed; run `pip install ai-edge-quantizer==0.10.0` "
            "(it is in requirements.txt)"
        ) from err
    qt = quantizer.Quantizer(bytearray(folded))
    qt.load_quantization_recipe(_recipe(spans))
    return qt


def calibrate(
    folded: bytes, spans: Sequence[tuple[int, int]], inputs: Iterable[np.ndarray]
) -> dict[str, dict[str, Any]]:
    """Activation ranges (min / max per tensor) for quantizing ``spans`` of the folded model,
    from running it on ``inputs`` (each one input array with the model's input shape)."""
    qt = _quantizer(folded, spans)
    data = [{_input_name(folded): np.asarray(x, dtype=np.float32)} for x in inputs]
    if not data:
        raise ModelError("calibrate needs at least one input")
    with contextlib.redirect_stderr(io.StringIO()), contextlib.redirect_stdout(io.StringIO()):
        qsv = qt.calibrate({SIGNATURE: data}, num_threads=1)
    return {
        name: {k: np.asarray(v, dtype=np.float64).tolist() for k, v in q.items()}
        for name, q in sorted(qsv.items())
    }


def quantize_ops(
    folded: bytes, spans: Sequence[tuple[int, int]], ranges: dict[str, dict[str, Any]]
) -> bytes:
    """The folded model with the ops in ``spans`` quantized to int8 using ``ranges`` (from
    :func:`calibrate`); raises ModelError if a range is missing."""
    qt = _quantizer(folded, spans)
    qsv = {
        name: {k: np.asarray(v, dtype=np.float32) for k, v in q.items()}
        for name, q in ranges.items()
    }
    try:
        with contextlib.redirect_stderr(io.StringIO()), contextlib.redirect_stdout(io.StringIO()):
            res = qt.quantize(qsv)
    except (ValueError, KeyError) as err:
        raise ModelError(f"quantizing ops {list(spans)} failed: {err}") from err
    if res.quantized_model is None:
        raise ModelError(f"quantizing ops {list(spans)} produced no model")
    return bytes(res.quantized_model)


def _input_name(folded: bytes) -> str:
    from ai_edge_litert.interpreter import Interpreter

    sig = Interpreter(model_content=bytes(folded)).get_signature_list()[SIGNATURE]
    return str(sig["inputs"][0])


def ranges_path(model: Any) -> Path:
    """Where the committed activation ranges of a ``models.DerivedModelFile`` are."""
    return DATA / str(model.ranges)


def load_ranges(path: Path = LANDMARK_RANGES) -> tuple[list[tuple[int, int]], dict[str, Any]]:
    """(op spans, ranges) stored by ``--calibrate``."""
    try:
        doc = json.loads(path.read_text())
        return [(int(a), int(b)) for a, b in doc["spans"]], dict(doc["ranges"])
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise ModelError(f"cannot read int8 calibration ranges {path}: {err}") from err
