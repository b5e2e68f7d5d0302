"""Stage III: the global trajectory predictor (GLAMR's CVAE LSTM) and its ablations.

Input: the occlusion-free body motion as the 23 non-root joint positions (69-D per frame) from
SMPL forward kinematics with zero root rotation, zero root translation and zero betas
(:func:`trajectory_input`). Output: the person's root trajectory in its own trajectory frame
(frame 0 at xy = 0 facing +x), as the egocentric trajectory psi (T, 11) of
:mod:`glamr_core.geometry` turned into root positions and rotations by ``ego_to_global``.

Networks (:class:`TrajectoryNet`, plain nn.Module, sizes in :class:`TrajectoryConfig`):

- input MLP 69 -> 256 (ReLU), then the **context network**: 2 bidirectional LSTM layers,
  hidden 256 (128 per direction, as the reference code) -> context c_t (T, 256).
- **prior** p(v | X): the mean of c_t -> Gaussian v (128-D). **Posterior** q(v | X, Y)
  (training): a bidirectional LSTM over [input features; target] -> mean -> Gaussian.
- **decoder**: per-frame MLP (512, 256) on [v; c_t] -> psi_t (11-D), or, for the
  *global* ablation, the root position (3) and rotation (6D) relative to frame 0 directly.
- ablation *transformer*: both LSTMs replaced by pre-LN Transformer encoders (d 256, 2 layers,
  8 heads, feed-forward 512, sinusoidal time encoding).
- **causal** variant (streaming, DESIGN.md stage III): the context network is a 2-layer
  *unidirectional* LSTM (hidden 256) and the decoder for frame t reads the state after frame
  ``t + delay`` (delay = the fixed lag L, 10 by default), so psi_t depends only on frames
  ``<= t + L``. The prior is the standard normal (a sequence-level prior would need the whole
  sequence). At the end of a sequence the last input frame is repeated ``delay`` times.
  :class:`TrajectoryStream` steps it one frame at a time with carried LSTM state; its
  committed output equals :meth:`TrajectoryPredictor.predict` of the same net (tested).

Frame 0 of psi carries absolute values (xy_0, heading_0); the predictor's trajectory frame puts
them at 0, so the network's outputs for them are overwritten with (0, 0) and (cos 0, sin 0).
"""

from __future__ import annotations

import math
import weakref
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
import torch
from torch import Tensor, nn

from glamr_core import geometry as geo
from glamr_core.body_model import BodyModel
from glamr_core.checkpoint import load_strict
from glamr_core.errors import ConfigError, InputDataError

FloatArray = npt.NDArray[np.float64]

IN_DIM = 69
"""23 non-root joints x 3."""

ContextKind = Literal["lstm", "transformer"]
OutputKind = Literal["ego", "global"]


@dataclass(frozen=True)
class TrajectoryConfig:
    """Architecture of a trajectory predictor (paper sizes by default)."""

    context: ContextKind = "lstm"
    """Context / posterior network type: "lstm" (paper) or "transformer" (ablation)."""
    output: OutputKind = "ego"
    """"ego": egocentric psi (paper); "global": root position + 6D rotation directly (ablation)."""
    causal: bool = False
    """Unidirectional LSTM with output delay (streaming variant); needs context="lstm"."""
    delay: int = 10
    """Causal variant: frames of look-ahead the output for frame t may use (fixed lag L)."""
    hidden: int = 256
    """Context width (bidirectional: hidden / 2 per direction)."""
    n_layers: int = 2
    """LSTM / Transformer layers."""
    latent: int = 128
    """Size of the latent v."""
    in_mlp: int = 256
    """Width of the input MLP."""
    dec_mlp: tuple[int, ...] = (512, 256)
    """Hidden sizes of the per-frame decoder MLP."""
    n_heads: int = 8
    """Transformer ablation: attention heads."""
    d_ff: int = 512
    """Transformer ablation: feed-forward width."""
    dropout: float = 0.1
    """Transformer ablation: dropout."""

    def __post_init__(self) -> None:
        if self.context not in ("lstm", "transformer") or self.output not in ("ego", "global"):
            raise ConfigError(f"trajectory context {self.context!r} / output {self.output!r}")
        if self.causal and self.context != "lstm":
            raise ConfigError("the causal trajectory variant needs context='lstm'")
        if self.delay < 0 or self.hidden % 2:
            raise ConfigError("trajectory delay must be >= 0 and hidden even")

    @property
    def out_dim(self) -> int:
        """Per-frame output size: 11 (psi) or 9 (position + 6D)."""
        return geo.EGO_DIM if self.output == "ego" else 9


def _sinusoid(length: int, dim: int) -> Tensor:
    pos = torch.arange(length, dtype=torch.float32)[:, None]
    div = torch.exp(torch.arange(0, dim, 2, dtype=torch.float32) * (-math.log(10000.0) / dim))
    pe = torch.zeros(length, dim)
    pe[:, 0::2] = torch.sin(pos * div)
    pe[:, 1::2] = torch.cos(pos * div)
    return pe


class _SeqEncoder(nn.Module):
    """(B, T, in) -> (B, T, hidden): bidirectional LSTM, unidirectional LSTM or Transformer."""

    def __init__(self, cfg: TrajectoryConfig, in_dim: int, causal: bool) -> None:
        super().__init__()
        self.kind = cfg.context
        self.causal = causal
        if cfg.context == "lstm":
            if causal:
                self.lstm = nn.LSTM(in_dim, cfg.hidden, cfg.n_layers, batch_first=True)
            else:
                self.lstm = nn.LSTM(
                    in_dim, cfg.hidden // 2, cfg.n_layers, batch_first=True, bidirectional=True
                )
        else:
            self.proj = nn.Linear(in_dim, cfg.hidden)
            layer = nn.TransformerEncoderLayer(
                cfg.hidden, cfg.n_heads, cfg.d_ff, cfg.dropout, batch_first=True, norm_first=True
            )
            self.tf = nn.TransformerEncoder(layer, cfg.n_layers, enable_nested_tensor=False)
            self.norm = nn.LayerNorm(cfg.hidden)

    def forward(self, x: Tensor) -> Tensor:
        if self.kind == "lstm":
            out: Tensor = self.lstm(x)[0]
            return out
        T = x.shape[1]
        h = self.proj(x) + _sinusoid(T, self.proj.out_features).to(x)
        res: Tensor = self.norm(self.tf(h))
        return res


@dataclass
class TrajectoryOutput:
    """One forward pass (training / evaluation)."""

    raw: Tensor
    """(B, T, out_dim) network output (psi or position + 6D), frame-0 entries fixed."""
    position: Tensor
    """(B, T, 3) root (pelvis) positions in the trajectory frame."""
    rotation: Tensor
    """(B, T, 3, 3) root rotations in the trajectory frame."""
    prior_mu: Tensor
    """(B, latent)."""
    prior_logvar: Tensor
    """(B, latent)."""
    post_mu: Tensor | None
    """(B, latent) or None."""
    post_logvar: Tensor | None
    """(B, latent) or None."""


def target_features(position: Tensor, rotation: Tensor, output: OutputKind) -> Tensor:
    """Per-frame target representation (B, T, out_dim) of a trajectory (B, T, 3)/(B, T, 3, 3)."""
    if output == "ego":
        return geo.global_to_ego(position, rotation)
    return torch.cat([position, geo.matrix_to_rot6d(rotation)], -1)


def fix_ego(raw: Tensor, starts: bool) -> Tensor:
    """Make predicted psi (..., T, 11) well-formed: eta heading-free (it is heading^-1 R by
    definition, so the prediction is projected onto that), and, when ``starts``, frame 0's
    absolute entries set to the trajectory frame's origin (xy 0, heading 0)."""
    eta = geo.matrix_to_rot6d(geo.remove_heading(geo.rot6d_to_matrix(raw[..., 3:9])))
    raw = torch.cat([raw[..., :3], eta, raw[..., 9:]], -1)
    if not starts:
        return raw
    keep = torch.ones_like(raw[..., :1, :])
    keep[..., 0, 0:2] = 0.0
    keep[..., 0, 9:11] = 0.0
    fixed = torch.zeros_like(keep)
    fixed[..., 0, 9] = 1.0
    return torch.cat([raw[..., :1, :] * keep + fixed, raw[..., 1:, :]], -2)


def decode_output(raw: Tensor, output: OutputKind) -> tuple[Tensor, Tensor, Tensor]:
    """Network output (..., T, out_dim) of a whole sequence -> (raw, position, rotation);
    for "ego" through :func:`fix_ego` and EgoToGlobal."""
    if output == "ego":
        raw = fix_ego(raw, starts=True)
        pos, rot = geo.ego_to_global(raw)
        return raw, pos, rot
    return raw, raw[..., :3], geo.rot6d_to_matrix(raw[..., 3:9])


class TrajectoryNet(nn.Module):
    """The CVAE trajectory predictor (see the module docstring).

    ``forward(joints (B, T, 69))``; for the causal variant the input has ``T + delay`` frames
    and the output ``T`` frames (use :func:`pad_for_delay`).
    """

    def __init__(self, cfg: TrajectoryConfig | None = None) -> None:
        super().__init__()
        self.cfg = cfg = cfg or TrajectoryConfig()
        self.in_mlp = nn.Sequential(nn.Linear(IN_DIM, cfg.in_mlp), nn.ReLU())
        self.context_net = _SeqEncoder(cfg, cfg.in_mlp, cfg.causal)
        self.prior_head = nn.Linear(cfg.hidden, 2 * cfg.latent)
        self.post_net = _SeqEncoder(cfg, cfg.in_mlp + cfg.out_dim, causal=False)
        self.post_head = nn.Linear(cfg.hidden, 2 * cfg.latent)
        layers: list[nn.Module] = []
        d = cfg.latent + cfg.hidden
        for h in cfg.dec_mlp:
            layers += [nn.Linear(d, h), nn.ReLU()]
            d = h
        head = nn.Linear(d, cfg.out_dim)
        # Start near a person standing upright at 0.9 m facing +x: a sane output from step 0
        # (6D of geometry.SMPL_CANONICAL_ROT; cos 1 of the heading change for psi).
        with torch.no_grad():
            head.weight.mul_(0.1)
            bias = torch.zeros(cfg.out_dim)
            up6d = torch.tensor([0.0, 1.0, 0.0, 0.0, 0.0, 1.0])
            if cfg.output == "ego":
                bias[geo.EGO_Z] = 0.9
                bias[geo.EGO_ETA] = up6d
                bias[9] = 1.0
            else:
                bias[2] = 0.9
                bias[3:9] = up6d
            head.bias.copy_(bias)
        layers.append(head)
        self.decoder = nn.Sequential(*layers)
        for lin in (self.prior_head, self.post_head):
            nn.init.zeros_(lin.weight)  # prior = posterior = N(0, I) at the start: KL = 0
            nn.init.zeros_(lin.bias)

    def context(self, joints: Tensor) -> Tensor:
        """Context features (B, T_out, hidden) from joints (B, T_in, 69)."""
        c: Tensor = self.context_net(self.in_mlp(joints))
        if self.cfg.causal and self.cfg.delay:
            c = c[:, self.cfg.delay :]
        return c

    def prior(self, ctx: Tensor) -> tuple[Tensor, Tensor]:
        """Prior (mu, logvar) (B, latent): N(0, I) for the causal variant."""
        if self.cfg.causal:
            z = ctx.new_zeros(ctx.shape[0], self.cfg.latent)
            return z, z
        mu, lv = self.prior_head(ctx.mean(1)).chunk(2, -1)
        return mu, lv.clamp(-10.0, 5.0)

    def posterior(self, joints: Tensor, target: Tensor) -> tuple[Tensor, Tensor]:
        """Posterior (mu, logvar) from joints (B, T, 69) (unpadded) and target (B, T, out)."""
        x = torch.cat([self.in_mlp(joints), target], -1)
        mu, lv = self.post_head(self.post_net(x).mean(1)).chunk(2, -1)
        return mu, lv.clamp(-10.0, 5.0)

    def decode(self, v: Tensor, ctx: Tensor) -> Tensor:
        """Raw per-frame output (B, T, out_dim) from v (B, latent) and ctx (B, T, hidden)."""
        vv = v[:, None, :].expand(-1, ctx.shape[1], -1)
        out: Tensor = self.decoder(torch.cat([vv, ctx], -1))
        return out

    def forward(
        self, joints: Tensor, target: Tensor | None = None, eps: Tensor | None = None
    ) -> TrajectoryOutput:
        """One pass.

        Args:
            joints: (B, T_in, 69) root-relative joints (T_in = T + delay for the causal net).
            target: (B, T, out_dim) target features (training): v from the posterior.
            eps: (B, latent) standard-normal noise, or None for the distribution's mean.
        """
        if joints.ndim != 3 or joints.shape[-1] != IN_DIM:
            raise InputDataError(f"joints must be (B, T, {IN_DIM}), got {tuple(joints.shape)}")
        ctx = self.context(joints)
        if ctx.shape[1] < 1:
            raise InputDataError("need at least one output frame (T_in > delay)")
        p_mu, p_lv = self.prior(ctx)
        q_mu = q_lv = None
        if target is not None:
            T = ctx.shape[1]
            q_mu, q_lv = self.posterior(joints[:, :T], target)
            mu, lv = q_mu, q_lv
        else:
            mu, lv = p_mu, p_lv
        v = mu if eps is None else mu + torch.exp(0.5 * lv) * eps
        raw = self.decode(v, ctx)
        # the geometry (EgoToGlobal's integration) always runs in float32 or wider, also when
        # the network runs under bf16 autocast in training
        with torch.autocast("cpu", enabled=False):
            raw, pos, rot = decode_output(raw.to(joints.dtype), self.cfg.output)
        return TrajectoryOutput(raw, pos, rot, p_mu, p_lv, q_mu, q_lv)


def pad_for_delay(joints: Tensor, delay: int) -> Tensor:
    """Repeat the last frame of joints (B, T, 69) ``delay`` times -> (B, T + delay, 69)."""
    if delay == 0:
        return joints
    return torch.cat([joints, joints[:, -1:].expand(-1, delay, -1)], 1)


def save_trajectory_net(net: TrajectoryNet, path: Path, extra: dict[str, object]) -> None:
    """Save config + state_dict (+ extra metadata) for :func:`load_trajectory_net`."""
    cfg = asdict(net.cfg)
    torch.save({"config": cfg, "state_dict": net.state_dict(), **extra}, path)


def load_trajectory_net(path: Path | str, device: str = "cpu") -> TrajectoryNet:
    """Load a trained trajectory predictor from an explicit file, strictly.

    Raises:
        ModelError: the file is missing, unreadable, or does not match the network.
    """

    def build(cfg_d: dict[str, Any]) -> TrajectoryNet:
        cfg_d["dec_mlp"] = tuple(cfg_d["dec_mlp"])
        return TrajectoryNet(TrajectoryConfig(**cfg_d))

    return load_strict(
        path,
        build,
        "trajectory",
        "TrajectoryNet",
        "use the files in glamr_core/weights/ from the repository, or train them with "
        "`glamr train trajectory --out DIR`",
        device,
    )


# --------------------------------------------------------------------------------------------
# Inference
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class TrajectoryResult:
    """A predicted root trajectory in the person's trajectory frame."""

    ego: FloatArray
    """(T, 11) psi (ego nets; for the global ablation: GlobalToEgo of its output)."""
    root_position: FloatArray
    """(T, 3) pelvis positions."""
    root_rotmat: FloatArray
    """(T, 3, 3) root rotations."""


def _noise(latent: int, seed: int | None, n: int) -> Tensor | None:
    if seed is None:
        return None
    g = torch.Generator()
    g.manual_seed(seed)
    return torch.randn(n, latent, generator=g)


class TrajectoryPredictor:
    """Batch (whole-sequence) inference with a trained :class:`TrajectoryNet`."""

    def __init__(self, net: TrajectoryNet) -> None:
        self.net = net.eval()

    @classmethod
    def from_file(cls, path: Path | str) -> TrajectoryPredictor:
        """Load strictly from ``path`` (ModelError naming the file when missing)."""
        return cls(load_trajectory_net(path))

    @torch.inference_mode()
    def predict(self, joints: FloatArray, seed: int | None = None) -> TrajectoryResult:
        """Trajectory of one sequence.

        Args:
            joints: (T, 23, 3) or (T, 69) root-relative joints (:func:`trajectory_input`).
            seed: None for the prior mean, else a seeded sample of v.

        Returns:
            The trajectory; for the causal net the output for frame t used frames
            <= t + delay only (the tail is padded by repeating the last frame).
        """
        return self.predict_samples(joints, [seed])[0]

    @torch.inference_mode()
    def predict_samples(
        self, joints: FloatArray, seeds: list[int | None]
    ) -> list[TrajectoryResult]:
        """One trajectory per seed (the best-of-k evaluation), batched."""
        x = _joints_tensor(joints).to(_dtype(self.net))
        cfg = self.net.cfg
        if cfg.causal:
            x = pad_for_delay(x, cfg.delay)
        xb = x.expand(len(seeds), -1, -1)
        eps_rows = [
            torch.zeros(cfg.latent) if s is None else _noise(cfg.latent, s, 1)[0]  # type: ignore[index]
            for s in seeds
        ]
        eps = torch.stack(eps_rows).to(x.dtype)
        out = self.net(xb, eps=eps)
        res = []
        for b in range(len(seeds)):
            pos = out.position[b].double().numpy()
            rot = out.rotation[b].double().numpy()
            ego = (
                out.raw[b].double().numpy() if cfg.output == "ego" else geo.global_to_ego(pos, rot)
            )
            res.append(TrajectoryResult(ego, pos, rot))
        return res

    def new_stream(self, seed: int | None = None) -> TrajectoryStream:
        """A causal per-person stream (needs a causal net)."""
        return TrajectoryStream(self.net, seed)


def _dtype(net: nn.Module) -> torch.dtype:
    return next(net.parameters()).dtype


def _joints_tensor(joints: FloatArray) -> Tensor:
    j = np.asarray(joints, dtype=np.float32)
    if j.ndim == 3 and j.shape[1:] == (23, 3):
        j = j.reshape(len(j), IN_DIM)
    if j.ndim != 2 or j.shape[1] != IN_DIM or len(j) < 1:
        raise InputDataError(f"joints must be (T, 23, 3) or (T, 69), T >= 1, got {j.shape}")
    if not np.isfinite(j).all():
        raise InputDataError("joints contain NaN/inf")
    return torch.from_numpy(j)[None]


@dataclass(frozen=True)
class CommittedTrajectory:
    """One frame of a person's trajectory that became final."""

    index: int
    """Frame index in the person's stream."""
    ego: FloatArray
    """(11,) psi_t."""
    root_position: FloatArray
    """(3,) pelvis position in the trajectory frame."""
    root_rotmat: FloatArray
    """(3, 3) root rotation in the trajectory frame."""


_NpArray = npt.NDArray[Any]


@dataclass(frozen=True)
class _StreamWeights:
    """A causal net's streaming weights as numpy arrays in the net's dtype: per layer of the
    input MLP and the decoder (W^T, b, ReLU after it), per LSTM layer the stacked
    [W_ih W_hh]^T (in + H, 4H) and bias b_ih + b_hh (4H,)."""

    in_mlp: list[tuple[_NpArray, _NpArray, bool]]
    cells: list[tuple[_NpArray, _NpArray]]
    decoder: list[tuple[_NpArray, _NpArray, bool]]
    hidden: int
    dtype: Any


_WEIGHTS: weakref.WeakKeyDictionary[nn.Module, tuple[Any, _StreamWeights]] = (
    weakref.WeakKeyDictionary()
)
"""Streaming weights per causal net (:func:`_stream_weights`)."""


def _mlp_layers(seq: nn.Module) -> list[tuple[_NpArray, _NpArray, bool]]:
    """An nn.Sequential of Linear / ReLU as (W^T, b, ReLU after it) per Linear."""
    layers: list[tuple[_NpArray, _NpArray, bool]] = []
    for m in seq.children():
        if isinstance(m, nn.Linear):
            w, b = m.weight.detach().numpy(), m.bias.detach().numpy()
            layers.append((np.ascontiguousarray(w.T), b.copy(), False))
        elif isinstance(m, nn.ReLU) and layers:
            layers[-1] = (layers[-1][0], layers[-1][1], True)
        else:
            raise ConfigError(f"streaming stage III: unexpected layer {type(m).__name__}")
    return layers


def _stream_weights(net: TrajectoryNet) -> _StreamWeights:
    """The net's :class:`_StreamWeights`, made once and shared by its streams while its
    parameters stay the same tensors (a training step or a load makes them anew)."""
    key = tuple((q.data_ptr(), q.dtype, q._version) for q in net.parameters())
    cached = _WEIGHTS.get(net)
    if cached is not None and cached[0] == key:
        return cached[1]
    lstm = net.context_net.lstm
    with torch.inference_mode():
        cells = []
        for k in range(lstm.num_layers):
            w = torch.cat([getattr(lstm, f"weight_ih_l{k}"), getattr(lstm, f"weight_hh_l{k}")], 1)
            b = getattr(lstm, f"bias_ih_l{k}") + getattr(lstm, f"bias_hh_l{k}")
            cells.append((np.ascontiguousarray(w.T.numpy()), b.numpy().copy()))
        weights = _StreamWeights(_mlp_layers(net.in_mlp), cells, _mlp_layers(net.decoder),
                                 lstm.hidden_size, cells[0][0].dtype)
    _WEIGHTS[net] = (key, weights)
    return weights


def _mlp(layers: list[tuple[_NpArray, _NpArray, bool]], x: _NpArray) -> _NpArray:
    for w, b, relu in layers:
        x = x @ w + b
        if relu:
            x = np.maximum(x, 0)
    return x


def _sigmoid(x: _NpArray) -> _NpArray:
    out: _NpArray = 0.5 * (np.tanh(0.5 * x) + 1.0)  # no overflow warning for large |x|
    return out


def _fix_ego_rows(raw: _NpArray) -> _NpArray:
    """:func:`fix_ego` (``starts=False``) of per-frame outputs (B, 11) in numpy: eta projected
    onto the heading-free rotations (Gram-Schmidt, Rz(heading)^T R, back to 6D)."""
    R = geo.rot6d_to_matrix_np(raw[:, 3:9])
    h = geo.heading_np(R)
    c, s = np.cos(h), np.sin(h)

    def unturn(v: _NpArray) -> _NpArray:  # Rz(h)^T v: columns 0 and 1 only (the 6D)
        return np.stack([c * v[:, 0] + s * v[:, 1], -s * v[:, 0] + c * v[:, 1], v[:, 2]], -1)

    b1, b2 = R[:, :, 0], R[:, :, 1]
    return np.concatenate([raw[:, :3], unturn(b1), unturn(b2), raw[:, 9:]], -1)


class TrajectoryStream:
    """Causal streaming trajectory prediction for one person, fixed lag = the net's delay.

    ``step(joints_t)`` feeds one frame through the unidirectional LSTM (state carried) and,
    once ``delay`` more frames have arrived, returns frame ``n - delay`` with its egocentric
    psi and the integrated root position and rotation. Bounded state: the LSTM (h, c), the
    last input frame and the integration state (last psi, position, heading).
    The net is stepped in numpy with its own weights and nn.LSTM's equations (see
    ``_feed_many``; per frame a few small matrix products, where torch's per-operation dispatch
    cost several times more); :func:`step_streams` steps several people's streams as one batch.
    """

    def __init__(self, net: TrajectoryNet, seed: int | None) -> None:
        if not net.cfg.causal or net.cfg.output != "ego":
            raise ConfigError("TrajectoryStream needs a causal egocentric net (traj-causal)")
        self.net = net.eval()
        self.delay = net.cfg.delay
        self.lag = self.delay
        eps = _noise(net.cfg.latent, seed, 1)
        self._weights: _StreamWeights | None = None
        dt = _dtype(net)
        v = torch.zeros(1, net.cfg.latent) if eps is None else eps
        self.v: _NpArray = v.to(dt).numpy()
        self._h: list[_NpArray] = []
        self._c: list[_NpArray] = []
        self.n_seen = 0
        """Real frames received."""
        self.n_fed = 0
        """Frames fed to the LSTM (real + end padding)."""
        self.n_committed = 0
        self.last_input: _NpArray | None = None
        self.last_ctx: _NpArray | None = None
        self.prev_psi: FloatArray | None = None
        self.prev_position: FloatArray | None = None
        self.prev_heading = 0.0

    def _weights_of(self) -> _StreamWeights:
        """The net's streaming weights (made once per net); the state (h, c) (1, H) per layer
        starts at zero."""
        if self._weights is None:
            w = self._weights = _stream_weights(self.net)
            z = np.zeros((1, w.hidden), dtype=w.dtype)
            self._h = [z.copy() for _ in w.cells]
            self._c = [z.copy() for _ in w.cells]
        return self._weights

    def _feed(self, x: _NpArray) -> None:
        _feed_many([self], x[None])

    def _emit(self) -> CommittedTrajectory:
        return _emit_many([self])[0]

    def _due(self) -> bool:
        return self.n_committed < self.n_seen and self.n_fed - 1 - self.delay >= self.n_committed

    def step(self, joints: FloatArray) -> list[CommittedTrajectory]:
        """Feed one frame, joints (23, 3) or (69,) root-relative; return what became final."""
        return step_streams([self], [joints])[0]

    def flush(self) -> list[CommittedTrajectory]:
        """End of stream: repeat the last frame up to ``delay`` times, commit the rest."""
        out: list[CommittedTrajectory] = []
        while self.last_input is not None and self.n_committed < self.n_seen:
            self._feed(self.last_input)
            if self._due():
                out.append(self._emit())
        return out


def _feed_many(streams: list[TrajectoryStream], x: _NpArray) -> None:
    """One LSTM step of several streams of one net at once, x (B, 69).

    Per layer one matrix product of [input; h] with the layer's stacked [W_ih W_hh] (nn.LSTM's
    own equations and weights), the people of a frame as the rows of one batch. Equality with
    nn.LSTM over the whole sequence is tested."""
    w = streams[0]._weights_of()
    for s in streams[1:]:
        s._weights_of()
    inp = _mlp(w.in_mlp, x)
    one = len(streams) == 1
    for k, (wk, bk) in enumerate(w.cells):
        h = streams[0]._h[k] if one else np.concatenate([s._h[k] for s in streams])
        c = streams[0]._c[k] if one else np.concatenate([s._c[k] for s in streams])
        gates = np.concatenate([inp, h], 1) @ wk + bk
        i, f, g, o = np.split(gates, 4, 1)
        c = _sigmoid(f) * c + _sigmoid(i) * np.tanh(g)
        h = _sigmoid(o) * np.tanh(c)
        for j, s in enumerate(streams):
            s._h[k], s._c[k] = h[j : j + 1], c[j : j + 1]
        inp = h
    for j, s in enumerate(streams):
        s.last_ctx = inp[j : j + 1]
        s.n_fed += 1


def _emit_many(streams: list[TrajectoryStream]) -> list[CommittedTrajectory]:
    """Decode and commit the next frame of several streams at once (one decoder pass, one
    EgoToGlobal step of all from their previous roots, geometry.ego_to_global_step; a stream's
    first frame starts from xy 0, heading 0)."""
    w = streams[0]._weights_of()
    v = np.concatenate([s.v for s in streams])
    ctx = np.concatenate([s.last_ctx for s in streams if s.last_ctx is not None])
    raw_all = _fix_ego_rows(_mlp(w.decoder, np.concatenate([v, ctx], 1))).astype(np.float64)
    prev_pos = np.zeros((len(streams), 3))
    prev_heading = np.zeros(len(streams))
    for j, s in enumerate(streams):
        if s.n_committed == 0:  # the trajectory frame's origin (fix_ego, starts=True)
            raw_all[j, 0:2] = 0.0
            raw_all[j, 9:11] = (1.0, 0.0)
        else:
            assert s.prev_position is not None
            prev_pos[j], prev_heading[j] = s.prev_position, s.prev_heading
    pos_all, rot_all = geo.ego_to_global_step(prev_pos, prev_heading, raw_all)
    out = []
    for j, s in enumerate(streams):
        raw = raw_all[j].copy()
        t = s.n_committed
        heading = 0.0 if t == 0 else s.prev_heading + math.atan2(raw[10], raw[9])
        pos, rot = pos_all[j].copy(), rot_all[j].copy()
        s.prev_psi, s.prev_position, s.prev_heading = raw, pos, heading
        s.n_committed += 1
        out.append(CommittedTrajectory(t, raw, pos, rot))
    return out


def _joints_row(joints: FloatArray, dtype: Any) -> _NpArray:
    """One frame's joints (23, 3) or (69,) as a checked (69,) row in ``dtype``."""
    j = np.asarray(joints, dtype=np.float64).reshape(-1)
    if j.size != IN_DIM:
        raise InputDataError(f"joints must be (23, 3) or (69,), got {np.shape(joints)}")
    if not np.isfinite(j).all():
        raise InputDataError("joints contain NaN/inf")
    return j.astype(np.float32).astype(dtype)


def step_streams(
    streams: list[TrajectoryStream], joints: list[FloatArray]
) -> list[list[CommittedTrajectory]]:
    """``[s.step(j) for s, j in zip(streams, joints)]`` for streams of one net, batched: the
    people of a frame go through the LSTM and the decoder as one batch (float rounding of the
    float32 net aside, the same results as stepping them one by one)."""
    if not streams:
        return []
    if len(streams) != len(joints) or any(s.net is not streams[0].net for s in streams):
        raise ConfigError("step_streams needs one input per stream and streams of one net")
    dt = streams[0]._weights_of().dtype
    xs = [_joints_row(j, dt) for j in joints]
    _feed_many(streams, np.stack(xs))
    for s, x in zip(streams, xs, strict=True):
        s.last_input = x
        s.n_seen += 1
    due = [s for s in streams if s._due()]
    done = dict(zip(map(id, due), _emit_many(due), strict=True)) if due else {}
    return [[done[id(s)]] if id(s) in done else [] for s in streams]


def trajectory_input_from_pose(body_model: BodyModel, body_pose: FloatArray) -> FloatArray:
    """The predictor's input from body poses (T, 23, 3): FK with zero root rotation, zero
    root translation and zero betas (the model's mean shape) -> (T, 23, 3) joints 1..23
    relative to the pelvis."""
    pose = np.asarray(body_pose, dtype=np.float64)
    if pose.ndim != 3 or pose.shape[1:] != (23, 3):
        raise InputDataError(f"body_pose must be (T, 23, 3), got {pose.shape}")
    return trajectory_input(np.asarray(body_model.joints(pose)))


def trajectory_input(joints24: FloatArray) -> FloatArray:
    """Root-relative non-root joints (T, 23, 3) from FK joints (T, 24, 3) computed with zero
    root rotation, zero root translation and zero betas (subtracts the pelvis)."""
    j = np.asarray(joints24, dtype=np.float64)
    if j.ndim != 3 or j.shape[1:] != (24, 3):
        raise InputDataError(f"joints must be (T, 24, 3), got {j.shape}")
    return j[:, 1:] - j[:, :1]
