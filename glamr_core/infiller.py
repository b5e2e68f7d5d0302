"""Stage II: the motion infiller (GLAMR's CVAE Transformer) and its baselines.

The network (:class:`MotionInfillerNet`) works on windows of ``h = 50`` frames of 69-D body pose
(23 joints x axis-angle, radians, no normalisation) and a visibility mask:

- **context network**: visible frames become tokens (token MLP 69 -> 512 -> 256, ReLU);
  invisible frames are *not* padded with guessed poses: they are dropped from attention by a
  key-padding mask, so their input values never reach any output. Every position gets the
  sinusoidal encoding of its time index in the window. A pre-LN Transformer encoder (2 layers,
  8 heads, feed-forward 512, dropout 0.1) gives the context features.
- **prior** ``p(z | context)``: the masked mean of the context features -> Gaussian, z 128-D.
- **posterior** ``q(z | motion, context)`` (training and "reconstructed" evaluation only): a
  second encoder over the ground-truth tokens of all frames plus the context features.
- **decoder**: queries = time encoding + projection of z, a Transformer decoder attending to the
  visible context features only, then a token MLP (256 -> 512 -> 256) and a linear head to 69-D.

Deviation from the paper, written down on purpose: the decoder predicts a **residual** on top of
:func:`interpolation_base` (linear interpolation between the nearest visible frames in the
window, or holding the nearest one where the gap has no anchor on one side). With the few
minutes of CPU training this project has (the paper trained for days on GPUs) this makes the
network start from the linear-interpolation baseline and learn the motion on top of it. The
network still generates freely without an end anchor (the base then only holds the last pose).

Two more deviations, both measured (docs/model_card.md): the pose inputs are normalised per
dimension and the token MLP outputs are multiplied by ``sqrt(d_model)`` before the time encoding
is added (without this the pose content of a token was ~1 % of the encoding and a few thousand
steps learned nothing: ratio 1.00 to linear interpolation); and the decoder queries carry the
gap geometry of their frame (:func:`gap_features`: interpolation base, the velocities at the
gap's edges, the position in the gap), so that the decoder does not have to find the gap edges
by attention first. Weight files from before these options load as the network they were
(:data:`LEGACY_OPTIONS`).

Inference (all take and return numpy ``(T, 23, 3)`` body poses; observed frames are returned
unchanged, only invisible frames are filled):

- :meth:`CvaeInfiller.infill_batch`: the paper's autoregressive sliding window over a whole
  sequence: windows of 50 frames = 10 context + 30 infilled + 10 look-ahead, advanced 30 frames
  a step; infilled frames become context of the next window. Non-causal reference.
- :meth:`CvaeInfiller.new_stream` -> :class:`CvaeInfillerStream`: the causal streaming variant.
  ``step(pose, betas, visible)`` takes one frame and returns the frames that became final
  (fixed lag ``L``): frame ``t`` is committed when frame ``t + L`` has been seen and never
  changes afterwards. For an invisible frame the model runs on the window
  ``[t - 10, t + 39]``: context = the 10 committed frames before ``t``, then frames ``t..t+L``
  as observed (visible ones are keys, invisible ones are not), and the unseen future as
  invisible. One run makes a *plan* for up to 40 frames; it is reused for the next frames of
  the same gap while it stays valid (no new information: see :func:`_needs_rerun`), so a gap
  costs about ``2 + G / 40`` network runs, not one per frame. Gaps longer than the look-ahead
  are generated without an end anchor.
- :func:`infill_lagged_offline`: the same fixed-lag algorithm written over whole arrays (no
  ring buffers); the tests check that the stream's committed output equals it.
- Baselines behind the same :class:`Infiller` protocol: :class:`LinearInterpolationInfiller`
  and :class:`LastPoseInfiller` (batch and streaming with the same lag).

Betas (shape) are carried along: linearly interpolated between visible frames (held where one
side is missing), as the paper does for shapes.

Sampling is seeded: ``seed=None`` decodes from the prior mean (deterministic, the default for the
pipeline); an integer seed draws ``z`` from the prior with a generator seeded from
``(seed, frame index)`` so that streaming and offline runs draw the same numbers.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt
import torch
from torch import Tensor, nn

from glamr_core.checkpoint import load_strict
from glamr_core.errors import ConfigError, InputDataError

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

POSE_DIM = 69
"""23 body joints x axis-angle."""
NUM_BETAS_DEFAULT = 10


# --------------------------------------------------------------------------------------------
# Network
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class InfillerConfig:
    """Sizes of the CVAE Transformer infiller (the paper's values are the defaults)."""

    window: int = 50
    """Window length h in frames (10 context + 30 infilled + 10 look-ahead)."""
    context: int = 10
    """Frames at the start of a window that are already committed (context)."""
    step: int = 30
    """Frames the batch sliding window advances per step."""
    pose_dim: int = POSE_DIM
    """Pose vector size per frame (69 = 23 x axis-angle)."""
    d_model: int = 256
    """Transformer width."""
    n_layers: int = 2
    """Layers of each Transformer (context, posterior, decoder)."""
    n_heads: int = 8
    """Attention heads."""
    d_ff: int = 512
    """Feed-forward width inside the Transformer layers."""
    dropout: float = 0.1
    """Dropout inside the Transformer layers."""
    latent: int = 128
    """Size of the latent code z."""
    token_mlp: tuple[int, ...] = (512, 256)
    """Hidden sizes of the token MLPs (input embedding and output head), ReLU."""
    token_scale: float = 16.0
    """Factor on the token MLP outputs before the time encoding is added (sqrt(d_model), as in
    the original Transformer): with the default initialisation the pose tokens were ~1 % of the
    time encoding, and the context carried almost no pose information."""
    normalise_input: bool = True
    """Pose inputs are normalised per dimension (``pose_mean`` / ``pose_std`` buffers, set by
    the training from its split and stored in the weights)."""
    gap_query: bool = True
    """Decoder queries also carry the gap geometry of their frame (:func:`gap_features`: the
    interpolation base, the pose velocities at the gap's edges, the pose change across the gap,
    the position in the gap); without it the decoder has to find the gap edges by attention."""

    def __post_init__(self) -> None:
        if self.context < 1 or self.window <= self.context or self.step < 1:
            raise ConfigError(
                f"infiller window {self.window} / context {self.context} / step {self.step}: "
                "need window > context >= 1 and step >= 1"
            )
        if self.step > self.window - self.context:
            raise ConfigError("infiller step must be <= window - context")
        if self.token_mlp[-1] != self.d_model:
            raise ConfigError("the last token_mlp size must equal d_model")


def mlp(in_dim: int, hidden: tuple[int, ...]) -> nn.Sequential:
    """Linear + ReLU for each size in ``hidden`` (the output has ``hidden[-1]`` features)."""
    layers: list[nn.Module] = []
    d = in_dim
    for h in hidden:
        layers += [nn.Linear(d, h), nn.ReLU()]
        d = h
    return nn.Sequential(*layers)


def sinusoidal_encoding(length: int, dim: int) -> Tensor:
    """Transformer sinusoidal encoding of time indices 0..length-1: (length, dim)."""
    pos = torch.arange(length, dtype=torch.float32)[:, None]
    div = torch.exp(torch.arange(0, dim, 2, dtype=torch.float32) * (-math.log(10000.0) / dim))
    pe = torch.zeros(length, dim)
    pe[:, 0::2] = torch.sin(pos * div)
    pe[:, 1::2] = torch.cos(pos * div)
    return pe


GAP_SCALARS = 7
"""Scalar features per frame in :func:`gap_features`."""


def gap_features(pose: Tensor, visible: Tensor) -> Tensor:
    """Per-frame geometry of the gap a frame lies in, for the decoder queries.

    Args:
        pose: (B, T, D) poses (already normalised by the caller); invisible frames never read.
        visible: (B, T) bool.

    Returns:
        (B, T, 3 * D + 7): with ``a`` the last visible frame <= t and ``c`` the first visible
        frame >= t: the velocity at the gap start ``10 (pose[a] - pose[a - 1])`` and at the gap
        end ``10 (pose[c + 1] - pose[c])`` (zero where that frame pair is not visible), the
        change across the gap ``pose[c] - pose[a]`` (zero without both anchors), then ``u =
        (t - a) / (c - a)``, ``4 u (1 - u)``, ``(t - a) / 30``, ``(c - t) / 30``, has-a, has-c,
        invisible. Depends only on visible frames.
    """
    B, T, D = pose.shape
    idx = torch.arange(T, device=pose.device).expand(B, T)
    prev = torch.where(visible, idx, torch.full_like(idx, -1)).cummax(dim=1).values
    nxt = torch.where(visible, idx, torch.full_like(idx, T)).flip(1).cummin(dim=1).values.flip(1)
    has_p, has_n = prev >= 0, nxt < T
    pc, nc = prev.clamp(min=0), nxt.clamp(max=T - 1)
    pc1, nc1 = (pc - 1).clamp(min=0), (nc + 1).clamp(max=T - 1)

    def at(i: Tensor) -> Tensor:
        return torch.gather(pose, 1, i[..., None].expand(B, T, D))

    p_a, p_c = at(pc), at(nc)
    ok_a = has_p & (prev >= 1) & torch.gather(visible, 1, pc1)
    ok_c = has_n & (nxt <= T - 2) & torch.gather(visible, 1, nc1)
    zero = torch.zeros_like(p_a)
    v_a = torch.where(ok_a[..., None], 10.0 * (p_a - at(pc1)), zero)
    v_c = torch.where(ok_c[..., None], 10.0 * (at(nc1) - p_c), zero)
    both = has_p & has_n
    delta = torch.where(both[..., None], p_c - p_a, zero)
    fdt = pose.dtype
    span = (nxt - prev).clamp(min=1).to(fdt)
    u = torch.where(both, (idx - prev).to(fdt) / span, torch.zeros_like(span))
    since = torch.where(has_p, (idx - prev).to(fdt), torch.zeros_like(span)) / 30.0
    until = torch.where(has_n, (nxt - idx).to(fdt), torch.zeros_like(span)) / 30.0
    scal = [u, 4.0 * u * (1.0 - u), since, until, has_p.to(fdt), has_n.to(fdt), (~visible).to(fdt)]
    return torch.cat([v_a, v_c, delta, torch.stack(scal, -1)], dim=-1)


def interpolation_base(pose: Tensor, visible: Tensor) -> Tensor:
    """Linear interpolation over invisible frames between the nearest visible ones.

    Args:
        pose: (B, T, D); values at invisible frames are never read.
        visible: (B, T) bool.

    Returns:
        (B, T, D): visible frames unchanged; an invisible frame between two visible ones is
        their linear interpolation in time; with a visible frame on one side only it holds that
        frame; zeros where the row has no visible frame at all.
    """
    B, T, D = pose.shape
    idx = torch.arange(T, device=pose.device).expand(B, T)
    prev = torch.where(visible, idx, torch.full_like(idx, -1)).cummax(dim=1).values
    nxt_rev = torch.where(visible, idx, torch.full_like(idx, T)).flip(1).cummin(dim=1).values
    nxt = nxt_rev.flip(1)
    has_prev = prev >= 0
    has_next = nxt < T
    p_pose = torch.gather(pose, 1, prev.clamp(min=0)[..., None].expand(B, T, D))
    n_pose = torch.gather(pose, 1, nxt.clamp(max=T - 1)[..., None].expand(B, T, D))
    span = (nxt - prev).clamp(min=1).to(pose.dtype)
    w = ((idx - prev).to(pose.dtype) / span)[..., None]
    both = (has_prev & has_next)[..., None]
    lerp = p_pose + w * (n_pose - p_pose)
    one = torch.where(has_prev[..., None], p_pose, n_pose)
    base = torch.where(both, lerp, one)
    any_side = (has_prev | has_next)[..., None]
    base = torch.where(any_side, base, torch.zeros_like(base))
    return torch.where(visible[..., None], pose, base)


@dataclass
class InfillerOutput:
    """What one forward pass gives (training and evaluation)."""

    pose: Tensor
    """(B, T, pose_dim) predicted poses, observed frames NOT yet substituted."""
    prior_mu: Tensor
    """(B, latent)."""
    prior_logvar: Tensor
    """(B, latent)."""
    post_mu: Tensor | None
    """(B, latent) or None when no ground truth was given."""
    post_logvar: Tensor | None
    """(B, latent) or None."""


def _encoder(cfg: InfillerConfig) -> nn.TransformerEncoder:
    layer = nn.TransformerEncoderLayer(
        cfg.d_model, cfg.n_heads, cfg.d_ff, cfg.dropout, batch_first=True, norm_first=True
    )
    return nn.TransformerEncoder(layer, cfg.n_layers, enable_nested_tensor=False)


class MotionInfillerNet(nn.Module):
    """GLAMR's CVAE Transformer motion infiller over one window (see the module docstring).

    Input ``pose (B, T, 69)`` with ``T <= window``, ``visible (B, T)`` bool; every row needs at
    least one visible frame.
    """

    def __init__(self, cfg: InfillerConfig | None = None) -> None:
        super().__init__()
        self.cfg = cfg = cfg or InfillerConfig()
        d = cfg.d_model
        self.time_enc: Tensor
        self.register_buffer("time_enc", sinusoidal_encoding(cfg.window, d), persistent=False)
        self.pose_mean: Tensor
        self.pose_std: Tensor
        keep = cfg.normalise_input  # stored in the weights only when used
        self.register_buffer("pose_mean", torch.zeros(cfg.pose_dim), persistent=keep)
        self.register_buffer("pose_std", torch.ones(cfg.pose_dim), persistent=keep)
        self.in_mlp = mlp(cfg.pose_dim, cfg.token_mlp)
        self.missing_token = nn.Parameter(torch.zeros(d))
        self.context_encoder = _encoder(cfg)
        self.context_norm = nn.LayerNorm(d)
        self.prior_head = nn.Linear(d, 2 * cfg.latent)
        self.post_in_mlp = mlp(cfg.pose_dim, cfg.token_mlp)
        self.post_encoder = _encoder(cfg)
        self.post_head = nn.Linear(d, 2 * cfg.latent)
        self.z_proj = nn.Linear(cfg.latent, d)
        self.query_mlp: nn.Sequential | None = None
        if cfg.gap_query:
            self.query_mlp = mlp(4 * cfg.pose_dim + GAP_SCALARS, cfg.token_mlp)
        dec_layer = nn.TransformerDecoderLayer(
            d, cfg.n_heads, cfg.d_ff, cfg.dropout, batch_first=True, norm_first=True
        )
        self.decoder = nn.TransformerDecoder(dec_layer, cfg.n_layers)
        self.out_mlp = mlp(d, cfg.token_mlp)
        self.out_head = nn.Linear(cfg.token_mlp[-1], cfg.pose_dim)
        for head in (self.out_head, self.prior_head, self.post_head):
            nn.init.zeros_(head.weight)  # start at the interpolation base, KL = 0
            nn.init.zeros_(head.bias)

    def _check(self, pose: Tensor, visible: Tensor) -> None:
        if pose.ndim != 3 or pose.shape[-1] != self.cfg.pose_dim:
            raise InputDataError(f"pose must be (B, T, {self.cfg.pose_dim}), got {pose.shape}")
        if visible.shape != pose.shape[:2] or visible.dtype != torch.bool:
            raise InputDataError(f"visible must be bool (B, T) = {pose.shape[:2]}")
        if pose.shape[1] > self.cfg.window:
            raise InputDataError(f"window of {pose.shape[1]} frames > {self.cfg.window}")
        if not bool(visible.any(dim=1).all()):
            raise InputDataError("every window needs at least one visible (or committed) frame")

    def set_pose_normalisation(self, mean: Tensor, std: Tensor) -> None:
        """Per-dimension input normalisation (69,) each (the training sets it from its split;
        stored in the weights)."""
        with torch.no_grad():
            self.pose_mean.copy_(mean)
            self.pose_std.copy_(std)

    def _norm(self, pose: Tensor) -> Tensor:
        return (pose - self.pose_mean) / self.pose_std

    def encode_context(self, pose: Tensor, visible: Tensor) -> Tensor:
        """Context features (B, T, d_model) from the visible frames only."""
        T = pose.shape[1]
        tok = self.in_mlp(self._norm(pose)) * self.cfg.token_scale
        tok = torch.where(visible[..., None], tok, self.missing_token.expand_as(tok))
        tok = tok + self.time_enc[:T]
        ctx = self.context_encoder(tok, src_key_padding_mask=~visible)
        out: Tensor = self.context_norm(ctx)
        return out

    def prior(self, ctx: Tensor, visible: Tensor) -> tuple[Tensor, Tensor]:
        """Prior (mu, logvar) (B, latent) from the masked mean of the context features."""
        w = visible[..., None].to(ctx.dtype)
        pooled = (ctx * w).sum(1) / w.sum(1).clamp(min=1.0)
        mu, logvar = self.prior_head(pooled).chunk(2, dim=-1)
        return mu, logvar.clamp(-10.0, 5.0)

    def posterior(self, gt_pose: Tensor, ctx: Tensor) -> tuple[Tensor, Tensor]:
        """Posterior (mu, logvar) (B, latent) from the full ground-truth window."""
        T = gt_pose.shape[1]
        tok = self.post_in_mlp(self._norm(gt_pose)) * self.cfg.token_scale + ctx + self.time_enc[:T]
        h = self.post_encoder(tok)
        mu, logvar = self.post_head(h.mean(1)).chunk(2, dim=-1)
        return mu, logvar.clamp(-10.0, 5.0)

    def decode(self, z: Tensor, ctx: Tensor, pose: Tensor, visible: Tensor) -> Tensor:
        """Poses (B, T, pose_dim) from z (B, latent) and the context features."""
        T = pose.shape[1]
        q = self.time_enc[:T].expand(z.shape[0], T, -1) + self.z_proj(z)[:, None, :]
        base = interpolation_base(pose, visible)
        if self.query_mlp is not None:
            npose = self._norm(pose)
            feat = torch.cat([self._norm(base), gap_features(npose, visible)], dim=-1)
            q = q + self.query_mlp(feat) * self.cfg.token_scale
        h = self.decoder(q, ctx, memory_key_padding_mask=~visible)
        residual: Tensor = self.out_head(self.out_mlp(h))
        return base + residual

    def forward(
        self,
        pose: Tensor,
        visible: Tensor,
        gt_pose: Tensor | None = None,
        eps: Tensor | None = None,
    ) -> InfillerOutput:
        """One pass.

        Args:
            pose: (B, T, pose_dim) observed poses (invisible frames are ignored).
            visible: (B, T) bool.
            gt_pose: (B, T, pose_dim) full ground truth; when given, z comes from the posterior
                (training, "reconstructed" evaluation).
            eps: (B, latent) standard-normal noise; z = mu + exp(logvar / 2) * eps. None means
                eps = 0 (the mean of the distribution z is taken from).
        """
        self._check(pose, visible)
        ctx = self.encode_context(pose, visible)
        p_mu, p_lv = self.prior(ctx, visible)
        q_mu: Tensor | None = None
        q_lv: Tensor | None = None
        if gt_pose is not None:
            q_mu, q_lv = self.posterior(gt_pose, ctx)
            mu, lv = q_mu, q_lv
        else:
            mu, lv = p_mu, p_lv
        z = mu if eps is None else mu + torch.exp(0.5 * lv) * eps
        out = self.decode(z, ctx, pose, visible)
        return InfillerOutput(out, p_mu, p_lv, q_mu, q_lv)


def kl_divergence(mu_q: Tensor, lv_q: Tensor, mu_p: Tensor, lv_p: Tensor) -> Tensor:
    """KL(q || p) of diagonal Gaussians, summed over the latent: (B,)."""
    return 0.5 * (lv_p - lv_q + (torch.exp(lv_q) + (mu_q - mu_p) ** 2) / torch.exp(lv_p) - 1.0).sum(
        -1
    )


LEGACY_OPTIONS: dict[str, Any] = {"token_scale": 1.0, "normalise_input": False, "gap_query": False}
"""Config values of weight files written before ``token_scale`` / ``normalise_input`` /
``gap_query`` existed (the network they were trained as)."""


def load_infiller(path: Path | str, device: str = "cpu") -> MotionInfillerNet:
    """Load a trained infiller from an explicit file, strictly.

    The file is a ``torch.save`` dict with ``config`` (InfillerConfig fields) and ``state_dict``.

    Raises:
        ModelError: the file is missing, unreadable, or does not match the network.
    """

    def build(cfg_d: dict[str, Any]) -> MotionInfillerNet:
        cfg_d["token_mlp"] = tuple(cfg_d["token_mlp"])
        if "token_scale" not in cfg_d:  # weights from before these options: that network
            cfg_d.update(LEGACY_OPTIONS)
        return MotionInfillerNet(InfillerConfig(**cfg_d))

    return load_strict(
        path,
        build,
        "infiller",
        "MotionInfillerNet",
        "use glamr_core/weights/infiller.pt from the repository, or train them with "
        "`glamr train infiller --out DIR`",
        device,
    )


# --------------------------------------------------------------------------------------------
# Common interface
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class CommittedPose:
    """One frame that became final in a stream."""

    index: int
    """0-based frame index within this person's stream."""
    body_pose: FloatArray
    """(23, 3) axis-angle."""
    betas: FloatArray
    """(NUM_BETAS,)."""
    infilled: bool
    """True where the frame was not observed (the pose is generated)."""


class InfillerStream(Protocol):
    """Per-person streaming infiller with a fixed lag."""

    lag: int

    def step(self, body_pose: FloatArray, betas: FloatArray, visible: bool) -> list[CommittedPose]:
        """Take one frame (pose (23, 3), betas (B,); ignored when not visible) and return the
        frames that became final (at most one, frame ``n - lag``)."""
        ...

    def flush(self) -> list[CommittedPose]:
        """End of stream: commit every pending frame with the look-ahead that exists."""
        ...


class Infiller(Protocol):
    """A stage II method: batch (non-causal) and streaming (fixed lag)."""

    name: str

    def infill_batch(
        self, body_pose: FloatArray, visible: BoolArray, seed: int | None
    ) -> FloatArray:
        """Fill invisible frames of ``body_pose (T, 23, 3)`` given ``visible (T,)``."""
        ...

    def new_stream(self, lag: int, seed: int | None, num_betas: int) -> InfillerStream:
        """A new per-person stream with lag ``lag`` frames."""
        ...


def _check_sequence(body_pose: FloatArray, visible: BoolArray) -> tuple[FloatArray, BoolArray]:
    pose = np.asarray(body_pose, dtype=np.float64)
    vis = np.asarray(visible, dtype=bool)
    if pose.ndim != 3 or pose.shape[1:] != (23, 3):
        raise InputDataError(f"body_pose must be (T, 23, 3), got {pose.shape}")
    if vis.shape != (pose.shape[0],):
        raise InputDataError(f"visible must be ({pose.shape[0]},), got {vis.shape}")
    if not vis.any():
        raise InputDataError("no visible frame in the sequence: nothing to infill from")
    if not np.isfinite(pose[vis]).all():
        raise InputDataError("body_pose has NaN/inf on visible frames")
    return pose, vis


def _check_lag(lag: int, max_lag: int) -> None:
    if not 0 <= lag <= max_lag:
        raise ConfigError(f"infiller lag {lag} must be in [0, {max_lag}] frames")


def lerp_fill(values: FloatArray, known: BoolArray) -> FloatArray:
    """Linear interpolation over unknown rows of ``values (T, ...)`` (numpy), holding the
    nearest known row at the ends. Rows with no known row at all stay as given."""
    v = np.array(values, dtype=np.float64, copy=True)
    k = np.asarray(known, dtype=bool)
    if not k.any():
        return v
    T = len(v)
    t = np.arange(T)
    kt = t[k]
    flat = v.reshape(T, -1)
    for c in range(flat.shape[1]):
        flat[~k, c] = np.interp(t[~k], kt, flat[k, c])
    return flat.reshape(v.shape)


def _aa_to_quat(aa: FloatArray) -> FloatArray:
    """Axis-angle (..., 3) -> unit quaternions (..., 4) (x, y, z, w): numpy twins of
    glamr_core.geometry.axis_angle_to_quaternion / quaternion_to_axis_angle (the same values up
    to the quaternion's sign, which geometry's keeps at w >= 0; tested), a fifth of their
    per-call cost on stage II's per-person-frame path."""
    th = np.sqrt((aa * aa).sum(-1, keepdims=True))
    k = np.where(th > 1e-12, np.sin(th / 2) / np.maximum(th, 1e-300), 0.5)
    return np.concatenate([aa * k, np.cos(th / 2)], -1)


def _quat_to_aa(q: FloatArray) -> FloatArray:
    """Quaternions (..., 4) (x, y, z, w), any norm -> axis-angle (..., 3), angle in [0, pi]."""
    q = q * np.where(q[..., 3:] < 0, -1.0, 1.0)
    n = np.sqrt((q[..., :3] ** 2).sum(-1, keepdims=True))
    th = 2.0 * np.arctan2(n, q[..., 3:])
    k = np.where(n > 1e-12, th / np.maximum(n, 1e-300), 2.0 / np.maximum(q[..., 3:], 1e-300))
    return np.asarray(q[..., :3] * k)


def smooth_observed_poses(
    stamps_ns: npt.ArrayLike, body_pose: FloatArray, visible: BoolArray, sigma_s: float,
    max_frames: int, at: Sequence[int] | None = None,
) -> FloatArray:  # fmt: skip
    """Stage I's body poses (T, 23, 3) axis-angle with each observed frame replaced by the
    Gaussian-weighted mean (std ``sigma_s`` seconds of the frames' stamps, out to 2.5 std and at
    most ``max_frames`` frames either side) of the observed frames around it, per joint (the
    normalised mean of sign-aligned quaternions). Hidden frames are neither used nor changed;
    ``sigma_s`` <= 0 returns the poses as given. The same function serves the whole-track batch
    reference and the fixed-lag stream (InfillerStage), so both give the same poses wherever the
    stream has seen ``max_frames`` frames ahead. ``at``: only these frames are smoothed (the
    stream's one frame being committed)."""
    src = np.asarray(body_pose, dtype=np.float64)
    pose = src.copy()
    vis = np.asarray(visible, dtype=bool)
    if sigma_s <= 0 or max_frames <= 0 or vis.sum() < 2:
        return pose
    t_s = (np.asarray(stamps_ns, dtype=np.int64) - int(np.asarray(stamps_ns)[0])) * 1e-9
    reach = 2.5 * sigma_s
    for i in np.flatnonzero(vis) if at is None else [i for i in at if vis[i]]:
        a, b = max(0, i - max_frames), min(len(pose), i + max_frames + 1)
        dt = t_s[a:b] - t_s[i]
        use = vis[a:b] & (np.abs(dt) <= reach + 1e-9)
        if use.sum() < 2:
            continue
        w = np.exp(-0.5 * (dt[use] / sigma_s) ** 2)
        qs = _aa_to_quat(src[a:b][use])  # (n, 23, 4): only the frames within reach
        qs = qs * np.where((qs * _aa_to_quat(src[i])).sum(-1, keepdims=True) < 0, -1.0, 1.0)
        pose[i] = _quat_to_aa((w[:, None, None] * qs).sum(0))
    return pose


# --------------------------------------------------------------------------------------------
# Fixed-lag streaming machinery shared by all methods
# --------------------------------------------------------------------------------------------


@dataclass
class _Frame:
    pose: FloatArray  # (69,)
    betas: FloatArray
    visible: bool


@dataclass
class StreamState:
    """Bounded per-person state of a fixed-lag stream.

    The pending frames (not yet committed, at most ``lag + 1``) and the last ``context``
    committed frames are kept in ring buffers (deques with a maximum length), plus the current
    plan of generated poses.
    """

    lag: int
    """Fixed lag L in frames."""
    context: int
    """Committed frames kept as context."""
    num_betas: int
    """Betas per frame."""
    n_seen: int = 0
    """Frames received so far."""
    n_committed: int = 0
    """Frames committed so far (the next frame to commit has this index)."""
    pending: deque[_Frame] = field(default_factory=deque)
    """Frames n_committed .. n_seen - 1."""
    committed_pose: deque[FloatArray] = field(default_factory=deque)
    """(69,) poses of the last ``context`` committed frames."""
    committed_known: deque[bool] = field(default_factory=deque)
    """Whether each of those came from an observation or the model (not a rest-pose fallback)."""
    last_betas: FloatArray | None = None
    """Betas of the last visible frame seen committed (held over gaps)."""
    plan: FloatArray | None = None
    """(P, 69) generated poses for frames plan_start .. plan_start + P - 1."""
    plan_start: int = 0
    """Frame index of the first plan row."""
    plan_made_at: int = -1
    """n_seen - 1 when the plan was made."""
    plan_has_anchor: bool = False
    """Whether the plan's window had a visible frame after the gap start."""
    ever_visible: bool = False
    """Whether any visible frame has been committed or is pending."""

    def __post_init__(self) -> None:
        self.pending = deque(maxlen=self.lag + 1)
        self.committed_pose = deque(maxlen=self.context)
        self.committed_known = deque(maxlen=self.context)


class _Planner(Protocol):
    def plan(
        self, ctx_pose: FloatArray, ctx_known: BoolArray, ahead_pose: FloatArray,
        ahead_vis: BoolArray, t: int,
    ) -> FloatArray:  # fmt: skip
        """Generated poses (P, 69) for frames t.. given context (C, 69) + known flags and the
        look-ahead frames t..t+k (k+1, 69) with visibility. Context rows are oldest first."""
        ...


def _needs_rerun(st: StreamState, t: int, ahead_vis: BoolArray) -> bool:
    """Whether the plan must be remade for invisible frame ``t`` (deterministic rule).

    Remade when there is no plan covering ``t`` (a plan serves one gap: it is dropped when a
    visible frame is committed), or the plan was made without any visible frame
    after its gap start and a visible frame is now in the look-ahead (the gap's end anchor
    appeared). Otherwise the plan carries exactly the information the look-ahead holds.
    """
    if st.plan is None or t < st.plan_start or t >= st.plan_start + len(st.plan):
        return True
    return (not st.plan_has_anchor) and bool(ahead_vis[1:].any())


def _commit_one(st: StreamState, planner: _Planner) -> CommittedPose:
    """Commit frame ``st.n_committed`` using the pending frames as look-ahead."""
    t = st.n_committed
    frames = list(st.pending)
    cur = frames[0]
    ahead_vis = np.array([f.visible for f in frames], dtype=bool)
    # betas: interpolate between the last visible betas and the next visible one ahead
    if cur.visible:
        betas = cur.betas.copy()
        pose = cur.pose.copy()
        infilled = False
        known = True
    else:
        nxt = next((i for i, f in enumerate(frames) if f.visible), None)
        if st.last_betas is not None and nxt is not None:
            # last visible committed frame index is unknown here; interpolate by gap position
            betas = st.last_betas + (frames[nxt].betas - st.last_betas) / (nxt + 1)
        elif st.last_betas is not None:
            betas = st.last_betas.copy()
        elif nxt is not None:
            betas = frames[nxt].betas.copy()
        else:
            betas = np.zeros(st.num_betas)
        ctx_known = np.array(st.committed_known, dtype=bool)
        if not ctx_known.any() and not ahead_vis.any():
            pose = np.zeros(POSE_DIM)  # nothing seen yet: the rest pose
            known = False
        else:
            if _needs_rerun(st, t, ahead_vis):
                ctx_pose = (
                    np.stack(list(st.committed_pose)) if st.committed_pose
                    else np.zeros((0, POSE_DIM))
                )  # fmt: skip
                ahead_pose = np.stack([f.pose if f.visible else np.zeros(POSE_DIM)
                                       for f in frames])  # fmt: skip
                st.plan = planner.plan(ctx_pose, ctx_known, ahead_pose, ahead_vis, t)
                st.plan_start = t
                st.plan_made_at = st.n_seen - 1
                st.plan_has_anchor = bool(ahead_vis[1:].any())
            assert st.plan is not None
            pose = st.plan[t - st.plan_start].copy()
            known = True
        infilled = True
    if cur.visible:
        st.last_betas = cur.betas.copy()
        st.plan = None  # a plan serves one gap
    elif st.last_betas is not None:
        st.last_betas = betas.copy()
    st.pending.popleft()
    st.committed_pose.append(pose)
    st.committed_known.append(known)
    st.n_committed += 1
    return CommittedPose(t, pose.reshape(23, 3), betas, infilled)


class FixedLagStream:
    """A fixed-lag per-person stream around a planner (model or baseline)."""

    def __init__(self, planner: _Planner, lag: int, context: int, num_betas: int) -> None:
        self.planner = planner
        self.lag = lag
        self.state = StreamState(lag=lag, context=context, num_betas=num_betas)

    def step(self, body_pose: FloatArray, betas: FloatArray, visible: bool) -> list[CommittedPose]:
        """Take frame ``n`` and return the frames that became final (frame ``n - lag``)."""
        st = self.state
        if visible:
            pose = np.asarray(body_pose, dtype=np.float64).reshape(-1)
            b = np.asarray(betas, dtype=np.float64).reshape(-1)
            if pose.shape != (POSE_DIM,) or not np.isfinite(pose).all():
                raise InputDataError(f"visible body_pose must be finite (23, 3), got {pose.shape}")
            if b.shape != (st.num_betas,):
                raise InputDataError(f"betas must be ({st.num_betas},), got {b.shape}")
        else:
            pose = np.zeros(POSE_DIM)
            b = np.zeros(st.num_betas)
        st.pending.append(_Frame(pose, b, bool(visible)))
        st.n_seen += 1
        out: list[CommittedPose] = []
        if st.n_seen - st.n_committed > self.lag:
            out.append(_commit_one(st, self.planner))
        return out

    def flush(self) -> list[CommittedPose]:
        """Commit every pending frame (end of the stream)."""
        out = []
        while self.state.pending:
            out.append(_commit_one(self.state, self.planner))
        return out


# --------------------------------------------------------------------------------------------
# The CVAE infiller as a method
# --------------------------------------------------------------------------------------------


def _window_generator(seed: int, frame: int) -> torch.Generator:
    g = torch.Generator()
    g.manual_seed((seed * 1_000_003 + frame) % (2**63 - 1))
    return g


class _ModelPlanner:
    """Runs the network on one streaming window (see the module docstring)."""

    def __init__(self, net: MotionInfillerNet, seed: int | None) -> None:
        self.net = net
        self.seed = seed
        self.runs = 0
        """Network runs so far (for cost accounting)."""

    def plan(
        self, ctx_pose: FloatArray, ctx_known: BoolArray, ahead_pose: FloatArray,
        ahead_vis: BoolArray, t: int,
    ) -> FloatArray:  # fmt: skip
        cfg = self.net.cfg
        C, W = cfg.context, cfg.window
        pose = np.zeros((W, POSE_DIM), dtype=np.float32)
        vis = np.zeros(W, dtype=bool)
        nc = len(ctx_pose)
        pose[C - nc : C] = ctx_pose
        vis[C - nc : C] = ctx_known
        k = min(len(ahead_pose), W - C)
        pose[C : C + k] = ahead_pose[:k]
        vis[C : C + k] = ahead_vis[:k]
        out = run_window(self.net, pose[None], vis[None], self.seed, [t])
        self.runs += 1
        return out[0, C:].astype(np.float64)


@torch.inference_mode()
def run_window(
    net: MotionInfillerNet,
    pose: npt.NDArray[np.float32],
    visible: BoolArray,
    seed: int | None,
    frames: list[int],
) -> npt.NDArray[np.float32]:
    """Run the net on a batch of windows: pose (B, W, 69), visible (B, W) -> (B, W, 69) with
    observed frames substituted. ``frames[b]`` seeds window b's noise when ``seed`` is set."""
    p = torch.from_numpy(np.ascontiguousarray(pose, dtype=np.float32))
    v = torch.from_numpy(np.ascontiguousarray(visible))
    eps = None
    if seed is not None:
        eps = torch.stack(
            [torch.randn(net.cfg.latent, generator=_window_generator(seed, f)) for f in frames]
        )
    out = net(p, v, eps=eps).pose
    out = torch.where(v[..., None], p, out)
    return out.numpy()


class CvaeInfiller:
    """The trained CVAE Transformer behind the :class:`Infiller` protocol."""

    name = "cvae"

    def __init__(self, net: MotionInfillerNet) -> None:
        self.net = net.eval()

    @classmethod
    def from_file(cls, path: Path | str) -> CvaeInfiller:
        """Load strictly from ``path`` (raises ModelError naming the file)."""
        return cls(load_infiller(path))

    def infill_batch(
        self, body_pose: FloatArray, visible: BoolArray, seed: int | None
    ) -> FloatArray:
        """The paper's autoregressive sliding window over a whole sequence (non-causal).

        Windows start at s = 0, 30, 60, ...; frames [s, s+10) are context (already final),
        [s+10, s+40) are filled (the first window fills from 0), the rest is look-ahead.
        Frames before the first visible frame are filled from it by the first window that
        contains it.

        Args:
            body_pose: (T, 23, 3); invisible frames are ignored.
            visible: (T,) bool.
            seed: None for the prior mean, else seeded samples (one per window).

        Returns:
            (T, 23, 3) with observed frames unchanged.
        """
        pose, vis = _check_sequence(body_pose, visible)
        cfg = self.net.cfg
        T = len(pose)
        W, C, S = cfg.window, cfg.context, cfg.step
        out = pose.reshape(T, POSE_DIM).copy()
        known = vis.copy()
        s = 0
        while True:
            fill_from = s if s == 0 else s + C
            fill_to = T if s + C + S >= T else s + C + S
            e = min(T, s + W)
            todo = ~known[fill_from:fill_to]
            if todo.any():
                wpose = np.zeros((W, POSE_DIM), dtype=np.float32)
                wvis = np.zeros(W, dtype=bool)
                wpose[: e - s] = out[s:e]
                wvis[: e - s] = known[s:e]
                if wvis.any():
                    res = run_window(self.net, wpose[None], wvis[None], seed, [s])[0]
                    sel = np.arange(fill_from, fill_to)[todo]
                    out[sel] = res[sel - s]
                    known[sel] = True
            if fill_to >= T:
                break
            s += S
        if not known.all():  # windows with nothing known: hold the nearest known frame
            out = lerp_fill(out, known)
        return out.reshape(T, 23, 3)

    def new_stream(
        self, lag: int, seed: int | None, num_betas: int = NUM_BETAS_DEFAULT
    ) -> FixedLagStream:
        """A causal per-person stream with fixed lag ``lag`` (0 .. window - context - 1)."""
        cfg = self.net.cfg
        _check_lag(lag, cfg.window - cfg.context - 1)
        return FixedLagStream(_ModelPlanner(self.net, seed), lag, cfg.context, num_betas)

    def infill_lagged(self, body_pose: FloatArray, visible: BoolArray, lag: int,
                      seed: int | None) -> FloatArray:  # fmt: skip
        """Offline run of the fixed-lag algorithm (see :func:`infill_lagged_offline`)."""
        cfg = self.net.cfg
        _check_lag(lag, cfg.window - cfg.context - 1)
        return infill_lagged_offline(_ModelPlanner(self.net, seed), body_pose, visible, lag,
                                     cfg.context)  # fmt: skip


def infill_lagged_offline(
    planner: _Planner, body_pose: FloatArray, visible: BoolArray, lag: int, context: int
) -> FloatArray:
    """The fixed-lag algorithm over whole arrays (no ring buffers, no incremental state).

    For each frame t in order: visible frames are kept; an invisible frame takes the plan's row
    for t, where the plan is (re)made, by :func:`_needs_rerun`'s rule, from the committed frames
    ``[t - context, t)`` and the observed frames ``[t, min(T, t + lag + 1))``.

    Args:
        body_pose: (T, 23, 3); invisible frames ignored. visible: (T,) bool.

    Returns:
        (T, 23, 3) — what a stream with the same planner and lag commits.
    """
    pose = np.asarray(body_pose, dtype=np.float64).reshape(len(body_pose), POSE_DIM)
    vis = np.asarray(visible, dtype=bool)
    T = len(pose)
    out = np.zeros_like(pose)
    known = np.zeros(T, dtype=bool)
    plan: FloatArray | None = None
    plan_start = 0
    plan_anchor = False
    for t in range(T):
        if vis[t]:
            out[t] = pose[t]
            known[t] = True
            plan = None  # a plan serves one gap
            continue
        e = min(T, t + lag + 1)
        a_vis = vis[t:e]
        a_pose = np.where(a_vis[:, None], pose[t:e], 0.0)
        c0 = max(0, t - context)
        if not known[c0:t].any() and not a_vis.any():
            continue  # rest pose (zeros)
        rerun = (plan is None or t < plan_start or t >= plan_start + len(plan)
                 or ((not plan_anchor) and bool(a_vis[1:].any())))  # fmt: skip
        if rerun:
            plan = planner.plan(out[c0:t], known[c0:t], a_pose, a_vis, t)
            plan_start = t
            plan_anchor = bool(a_vis[1:].any())
        assert plan is not None
        out[t] = plan[t - plan_start]
        known[t] = True
    result: FloatArray = out.reshape(T, 23, 3)
    return result


# --------------------------------------------------------------------------------------------
# Baselines
# --------------------------------------------------------------------------------------------


class _LerpPlanner:
    """Linear interpolation from the last committed frame to the next visible one ahead,
    holding the last committed frame when none is ahead."""

    def plan(
        self, ctx_pose: FloatArray, ctx_known: BoolArray, ahead_pose: FloatArray,
        ahead_vis: BoolArray, t: int,
    ) -> FloatArray:  # fmt: skip
        kidx = np.flatnonzero(ctx_known)
        nxt = np.flatnonzero(ahead_vis)
        nxt = nxt[nxt > 0]
        if len(kidx) == 0:
            return np.repeat(ahead_pose[nxt[0]][None], int(nxt[0]), axis=0)
        last = ctx_pose[kidx[-1]]
        d_last = len(ctx_pose) - kidx[-1]  # frames from the last known frame to t
        if len(nxt) == 0:
            return np.repeat(last[None], len(ahead_pose), axis=0)
        n = int(nxt[0])
        w = (d_last + np.arange(n)) / (d_last + n)
        res: FloatArray = last[None] + w[:, None] * (ahead_pose[n] - last)[None]
        return res


class _HoldPlanner:
    """Hold the last committed frame (or the next visible one when nothing was committed)."""

    def plan(
        self, ctx_pose: FloatArray, ctx_known: BoolArray, ahead_pose: FloatArray,
        ahead_vis: BoolArray, t: int,
    ) -> FloatArray:  # fmt: skip
        kidx = np.flatnonzero(ctx_known)
        if len(kidx) == 0:
            nxt = np.flatnonzero(ahead_vis)
            return np.repeat(ahead_pose[nxt[0]][None], int(nxt[0]), axis=0)
        return np.repeat(ctx_pose[kidx[-1]][None], len(ahead_pose), axis=0)


class LinearInterpolationInfiller:
    """Baseline: linear interpolation of axis-angle between visible frames; ends held."""

    name = "linear"
    context = 10

    def infill_batch(
        self, body_pose: FloatArray, visible: BoolArray, seed: int | None
    ) -> FloatArray:
        """(T, 23, 3) -> (T, 23, 3), non-causal (uses the next visible frame wherever it is)."""
        pose, vis = _check_sequence(body_pose, visible)
        return lerp_fill(pose, vis)

    def new_stream(
        self, lag: int, seed: int | None, num_betas: int = NUM_BETAS_DEFAULT
    ) -> FixedLagStream:
        """Causal: interpolates only towards a visible frame within the look-ahead."""
        _check_lag(lag, 10_000)
        return FixedLagStream(_LerpPlanner(), lag, self.context, num_betas)


class LastPoseInfiller:
    """Baseline: hold the last visible pose (the first visible one before it)."""

    name = "last_pose"
    context = 10

    def infill_batch(
        self, body_pose: FloatArray, visible: BoolArray, seed: int | None
    ) -> FloatArray:
        """(T, 23, 3) -> (T, 23, 3)."""
        pose, vis = _check_sequence(body_pose, visible)
        T = len(pose)
        idx = np.where(vis, np.arange(T), -1)
        prev = np.maximum.accumulate(idx)
        first = int(np.flatnonzero(vis)[0])
        prev[prev < 0] = first
        return pose[prev].copy()

    def new_stream(
        self, lag: int, seed: int | None, num_betas: int = NUM_BETAS_DEFAULT
    ) -> FixedLagStream:
        """Causal hold of the last committed pose."""
        _check_lag(lag, 10_000)
        return FixedLagStream(_HoldPlanner(), lag, self.context, num_betas)
