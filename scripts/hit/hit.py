"""HIT (Humanoid Imitation Transformer, HumanPlus) as the seed paper configures it.

One shared image backbone (ResNet-18, stride 32) → 1×1 conv to `hidden` → the cameras' feature maps side
by side (concatenated along width) → tokens. Token sequence = [proprio token, image tokens, `chunk` learned
action query tokens]; learned position embeddings for the proprio and query tokens, a fixed 2-D sine
embedding (DETR's) for the image grid. A decoder-only transformer (self-attention over every token, no
CVAE encoder) and a linear action head on the last `chunk` tokens. Training adds the feature loss:
a linear head on the image-token outputs predicts the (stop-gradient) projected image features of a
future frame, L2, weight 0.005.

Inputs: `proprio` (B, proprio_dim): the concatenation, in `cfg.inputs` order, of the non-image inputs
(qpos, qvel, gyro, gravity, yaw_since_start, last_command, time_since_start; contract.ALLOWED_INPUTS), each
already normalised; the proprio token is one Linear over it. `image` (B, n_cam, 3, H, W) RGB in [0, 1];
ImageNet normalisation happens inside. Output (B, chunk, action_dim + 3): per chunk step the normalised
actions, then the normalised root_command (vx, vy, yaw rate). export.py wraps the model with the named raw
inputs and outputs (normalisation inside the graph, hit/2).

Choices of this implementation (not given by the paper): pre-norm transformer blocks with a final
LayerNorm; the position embedding added to queries and keys in every block (as DETR/ACT do); dropout
0.1; BatchNorm in a randomly initialised backbone, FrozenBatchNorm (ACT/DETR) when ImageNet weights are
loaded with --backbone-weights.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import torch
import torch.nn.functional as F
from torch import nn

import contract as C
from presets import CPU_PRESET

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


@dataclass
class HITConfig:
    state_dim: int = 29
    action_dim: int = 17
    n_cam: int = 2
    image_hw: tuple[int, int] = (480, 640)
    chunk: int = 50
    hidden: int = 512
    ff: int = 512
    layers: int = 6
    heads: int = 8
    dropout: float = 0.1
    backbone: str = "resnet18"  # or "tiny"
    tiny_channels: tuple[int, ...] = (16, 32, 64, 64)
    backbone_weights: str | None = None
    frozen_bn: bool | None = None  # None: frozen exactly when backbone_weights is given
    feature_loss_weight: float = 0.005
    inputs: tuple[str, ...] = C.HIT_INPUTS  # graph inputs in order (contract names); image plus the proprio ones
    command_dim: int = C.ROOT_COMMAND_DIM  # root_command dims predicted after the actions per chunk step

    @staticmethod
    def paper(**kw) -> "HITConfig":
        return HITConfig(**kw)

    @staticmethod
    def tiny(**kw) -> "HITConfig":
        base = dict(image_hw=(240, 320), hidden=64, ff=64, layers=2, heads=4, backbone="tiny")
        base.update(kw)
        return HITConfig(**base)

    @staticmethod
    def cpu(**kw) -> "HITConfig":
        """The CPU recipe's model (train_skills.py --cpu; sizes measured on 2 cores at 96×128, README "CPU
        recipe"): the tiny backbone, a wider/deeper transformer than --tiny."""
        base = dict(image_hw=(96, 128), hidden=CPU_PRESET["hidden"], ff=CPU_PRESET["ff"], layers=CPU_PRESET["layers"],
                    heads=CPU_PRESET["heads"], backbone="tiny", tiny_channels=tuple(CPU_PRESET["tiny_channels"]))
        base.update(kw)
        return HITConfig(**base)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["image_hw"] = list(self.image_hw)
        d["tiny_channels"] = list(self.tiny_channels)
        d["inputs"] = list(self.inputs)
        return d

    @staticmethod
    def from_dict(d: dict) -> "HITConfig":
        d = dict(d)
        d["image_hw"] = tuple(d["image_hw"])
        d["tiny_channels"] = tuple(d.get("tiny_channels", (16, 32, 64, 64)))
        d["inputs"] = tuple(d.get("inputs", C.HIT_INPUTS))
        return HITConfig(**d)

    @property
    def proprio_inputs(self) -> list[str]:
        """The non-image inputs, in order: what the proprio token is made of."""
        return [n for n in self.inputs if n != C.INPUT_IMAGE]

    @property
    def proprio_dim(self) -> int:
        return sum(C.input_width(n, self.state_dim) for n in self.proprio_inputs)

    @property
    def out_dim(self) -> int:
        """Per chunk step: action_dim actions, then command_dim root_command values."""
        return self.action_dim + self.command_dim

    def check(self) -> None:
        C.check_inputs(self.inputs)
        if C.INPUT_IMAGE not in self.inputs:
            raise ValueError(f"inputs {list(self.inputs)}: HIT needs 'image'")
        if not self.proprio_inputs:
            raise ValueError(f"inputs {list(self.inputs)}: HIT needs at least one non-image input (its proprio token)")


def _norm_layer(frozen: bool):
    if frozen:
        from torchvision.ops.misc import FrozenBatchNorm2d

        return FrozenBatchNorm2d
    return nn.BatchNorm2d


def build_backbone(cfg: HITConfig) -> tuple[nn.Module, int]:
    """(module mapping (N, 3, H, W) → (N, C, H/32, W/32), C)."""
    frozen = cfg.frozen_bn if cfg.frozen_bn is not None else cfg.backbone_weights is not None
    if cfg.backbone == "resnet18":
        import torchvision

        net = torchvision.models.resnet18(weights=None, norm_layer=_norm_layer(frozen))
        if cfg.backbone_weights:
            sd = torch.load(cfg.backbone_weights, map_location="cpu", weights_only=True)
            sd = {k: v for k, v in sd.items() if not k.startswith("fc.")}
            missing, unexpected = net.load_state_dict(sd, strict=False)
            missing = [k for k in missing if not k.startswith("fc.")]
            if missing or unexpected:
                raise ValueError(f"{cfg.backbone_weights}: missing {missing}, unexpected {unexpected}")
        body = nn.Sequential(net.conv1, net.bn1, net.relu, net.maxpool, net.layer1, net.layer2, net.layer3, net.layer4)
        return body, 512
    if cfg.backbone == "tiny":
        from torchvision.models.resnet import BasicBlock

        norm = _norm_layer(frozen)
        ch = list(cfg.tiny_channels)
        layers: list[nn.Module] = [nn.Conv2d(3, ch[0], 3, 2, 1, bias=False), norm(ch[0]), nn.ReLU(inplace=True),
                                   nn.MaxPool2d(3, 2, 1)]
        cin = ch[0]
        for c in ch[1:]:  # each block halves the resolution: stem /4, then /2 per block → /32 with 3 blocks
            down = nn.Sequential(nn.Conv2d(cin, c, 1, 2, bias=False), norm(c))
            layers.append(BasicBlock(cin, c, stride=2, downsample=down, norm_layer=norm))
            cin = c
        return nn.Sequential(*layers), cin
    raise ValueError(f"unknown backbone {cfg.backbone!r} (resnet18, tiny)")


def sine_pos_2d(h: int, w: int, dim: int, temperature: float = 10000.0) -> torch.Tensor:
    """DETR's normalised sine embedding of an h×w grid → (h·w, dim)."""
    npf = dim // 2
    y = torch.arange(1, h + 1, dtype=torch.float32)[:, None].expand(h, w)
    x = torch.arange(1, w + 1, dtype=torch.float32)[None, :].expand(h, w)
    eps, scale = 1e-6, 2 * math.pi
    y = y / (h + eps) * scale
    x = x / (w + eps) * scale
    dim_t = torch.arange(npf, dtype=torch.float32)
    dim_t = temperature ** (2 * (dim_t // 2) / npf)
    px, py = x[..., None] / dim_t, y[..., None] / dim_t
    px = torch.stack((px[..., 0::2].sin(), px[..., 1::2].cos()), dim=3).flatten(2)
    py = torch.stack((py[..., 0::2].sin(), py[..., 1::2].cos()), dim=3).flatten(2)
    pos = torch.cat((py, px), dim=2)  # (h, w, 2·npf)
    if pos.shape[-1] < dim:
        pos = F.pad(pos, (0, dim - pos.shape[-1]))
    return pos.reshape(h * w, dim)


class Block(nn.Module):
    """Pre-norm self-attention block; the position embedding is added to queries and keys."""

    def __init__(self, d: int, heads: int, ff: int, dropout: float):
        super().__init__()
        assert d % heads == 0, f"hidden {d} not divisible by heads {heads}"
        self.h, self.dh = heads, d // heads
        self.ln1, self.ln2 = nn.LayerNorm(d), nn.LayerNorm(d)
        self.qk = nn.Linear(d, 2 * d)
        self.v = nn.Linear(d, d)
        self.out = nn.Linear(d, d)
        self.ff1, self.ff2 = nn.Linear(d, ff), nn.Linear(ff, d)
        self.drop = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor, pos: torch.Tensor) -> torch.Tensor:
        b, t, d = x.shape
        y = self.ln1(x)
        q, k = self.qk(y + pos).chunk(2, dim=-1)
        v = self.v(y)
        q = q.reshape(b, t, self.h, self.dh).transpose(1, 2)
        k = k.reshape(b, t, self.h, self.dh).transpose(1, 2)
        v = v.reshape(b, t, self.h, self.dh).transpose(1, 2)
        att = torch.softmax((q @ k.transpose(-2, -1)) * (1.0 / math.sqrt(self.dh)), dim=-1)
        o = (self.drop(att) @ v).transpose(1, 2).reshape(b, t, d)
        x = x + self.drop(self.out(o))
        x = x + self.drop(self.ff2(self.drop(F.relu(self.ff1(self.ln2(x))))))
        return x


class HIT(nn.Module):
    def __init__(self, cfg: HITConfig):
        super().__init__()
        cfg.check()
        self.cfg = cfg
        d = cfg.hidden
        self.backbone, c = build_backbone(cfg)
        self.input_proj = nn.Conv2d(c, d, kernel_size=1)
        self.proprio = nn.Linear(cfg.proprio_dim, d)
        fh, fw = self.feature_hw()
        self.n_img = fh * fw * cfg.n_cam
        self.register_buffer("img_pos", sine_pos_2d(fh, fw * cfg.n_cam, d), persistent=False)
        self.proprio_pos = nn.Parameter(torch.zeros(1, d))
        self.query = nn.Parameter(torch.zeros(cfg.chunk, d))
        self.query_pos = nn.Parameter(torch.zeros(cfg.chunk, d))
        nn.init.normal_(self.proprio_pos, std=0.02)
        nn.init.normal_(self.query, std=0.02)
        nn.init.normal_(self.query_pos, std=0.02)
        self.blocks = nn.ModuleList(Block(d, cfg.heads, cfg.ff, cfg.dropout) for _ in range(cfg.layers))
        self.ln_f = nn.LayerNorm(d)
        self.action_head = nn.Linear(d, cfg.out_dim)
        self.feature_head = nn.Linear(d, d)
        self.register_buffer("img_mean", torch.tensor(IMAGENET_MEAN).view(1, 1, 3, 1, 1), persistent=False)
        self.register_buffer("img_std", torch.tensor(IMAGENET_STD).view(1, 1, 3, 1, 1), persistent=False)

    def feature_hw(self) -> tuple[int, int]:
        """The backbone's output grid for the configured image size (computed by running it once)."""
        h, w = self.cfg.image_hw
        was = self.backbone.training
        self.backbone.eval()
        with torch.no_grad():
            y = self.backbone(torch.zeros(1, 3, h, w))
        self.backbone.train(was)
        return int(y.shape[-2]), int(y.shape[-1])

    def image_tokens(self, image: torch.Tensor) -> torch.Tensor:
        """(B, n_cam, 3, H, W) in [0, 1] → (B, n_img, hidden): per camera features, side by side along width."""
        b, n, _, h, w = image.shape
        x = ((image - self.img_mean) / self.img_std).reshape(b * n, 3, h, w)
        f = self.input_proj(self.backbone(x))  # (B·n, d, fh, fw)
        d, fh, fw = f.shape[1], f.shape[2], f.shape[3]
        f = f.reshape(b, n, d, fh, fw).permute(0, 2, 3, 1, 4).reshape(b, d, fh, n * fw)
        return f.flatten(2).transpose(1, 2)  # (B, fh·n·fw, d), row-major over the side-by-side grid

    def trunk(self, proprio: torch.Tensor, image: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        b = proprio.shape[0]
        img = self.image_tokens(image)
        tokens = torch.cat([self.proprio(proprio)[:, None, :], img, self.query[None].expand(b, -1, -1)], dim=1)
        pos = torch.cat([self.proprio_pos, self.img_pos, self.query_pos], dim=0)[None]
        x = tokens
        for blk in self.blocks:
            x = blk(x, pos)
        return self.ln_f(x), img

    def forward(self, proprio: torch.Tensor, image: torch.Tensor) -> torch.Tensor:
        """(B, proprio_dim) normalised, (B, n_cam, 3, H, W) → (B, chunk, action_dim + command_dim) normalised."""
        hs, _ = self.trunk(proprio, image)
        return self.action_head(hs[:, -self.cfg.chunk:])

    def losses(self, proprio, image, target, valid, future_image=None) -> dict[str, torch.Tensor]:
        """L1 on the valid steps of the normalised target (B, chunk, action_dim + command_dim: actions, then
        root_command) + feature_loss_weight · L2 between predicted and future image features."""
        hs, _ = self.trunk(proprio, image)
        pred = self.action_head(hs[:, -self.cfg.chunk:])
        v = valid.to(pred.dtype)
        err = (pred - target).abs() * v
        l1 = err.sum() / v.sum().clamp_min(1.0)
        a = self.cfg.action_dim
        out = {"l1": l1,
               "l1_actions": err[..., :a].sum().detach() / v[..., :a].sum().clamp_min(1.0),
               "l1_root_command": err[..., a:].sum().detach() / v[..., a:].sum().clamp_min(1.0)}
        total = l1
        if future_image is not None and self.cfg.feature_loss_weight > 0:
            with torch.no_grad():
                target = self.image_tokens(future_image)
            feat_pred = self.feature_head(hs[:, 1 : 1 + self.n_img])
            feat = F.mse_loss(feat_pred, target)
            out["feature"] = feat
            total = total + self.cfg.feature_loss_weight * feat
        out["loss"] = total
        return out


def count_params(m: nn.Module) -> int:
    return sum(p.numel() for p in m.parameters())


def inference_params(m: HIT) -> int:
    """Parameters the exported graph uses (everything except the training-only feature head)."""
    return count_params(m) - count_params(m.feature_head)
