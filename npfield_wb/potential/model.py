"""The NPField network: map and footprint encoders, a map decoder, and the NPFunction head.

Encoders run once per control step (map window, footprint image -> embeddings). The NPFunction
maps a pose in the window frame to the potential; its first layer takes the pose embedding and
the scene embedding side by side, so `W_e @ e + b` is a per-step constant (`scene_bias`) and the
part a solver evaluates is a small function of the pose alone.
"""

from __future__ import annotations

import itertools

import torch
from torch import nn

from npfield_wb.errors import InputError
from npfield_wb.potential.model_config import ModelConfig


class ResidualBlock(nn.Module):
    def __init__(self, channels: int):
        super().__init__()
        self.body = nn.Sequential(
            nn.Conv2d(channels, channels, 3, padding=1, bias=False),
            nn.BatchNorm2d(channels),
            nn.ReLU(inplace=True),
            nn.Conv2d(channels, channels, 3, padding=1, bias=False),
            nn.BatchNorm2d(channels),
        )

    def forward(self, x):
        return torch.relu(x + self.body(x))


def _conv_stages(channels: tuple[int, ...], inputs: int = 1) -> nn.Sequential:
    layers, previous = [], inputs
    for c in channels:
        layers += [
            nn.Conv2d(previous, c, 3, stride=2, padding=1, bias=False),
            nn.BatchNorm2d(c),
            nn.ReLU(inplace=True),
            ResidualBlock(c),
        ]
        previous = c
    return nn.Sequential(*layers)


def _feature_side(image_size: int, stages: int = 3) -> int:
    side = image_size
    for _ in range(stages):
        side = (side + 1) // 2
    return side


class ImageEncoder(nn.Module):
    """Strided ResNet-style stages, an optional self-attention stage, and a linear embedding.

    Input `(B, 1, S, S)` float (1 = occupied); output `(B, embedding)`.
    """

    def __init__(
        self,
        image_size: int,
        channels,
        embedding: int,
        attention: bool,
        coords: bool = False,
        squash: str = "tanh",
    ):
        super().__init__()
        self.use_coords = coords
        if coords:
            # CoordConv: the cells' window coordinates as two more input channels.
            axis = torch.linspace(-1.0, 1.0, image_size)
            grid = torch.stack(torch.meshgrid(axis, axis, indexing="xy"))
            self.register_buffer("coords", grid[None], persistent=False)
        self.stages = _conv_stages(tuple(channels), 3 if coords else 1)
        side = _feature_side(image_size)
        width = channels[-1]
        self.attention = None
        if attention:
            self.position = nn.Parameter(torch.zeros(1, side * side, width))
            nn.init.normal_(self.position, std=0.02)
            self.attention = nn.TransformerEncoderLayer(
                width, nhead=4, dim_feedforward=2 * width, dropout=0.0, batch_first=True
            )
        if squash not in ("tanh", "layernorm"):
            raise InputError(f"unknown embedding squash '{squash}' (tanh | layernorm)")
        self.project = nn.Sequential(
            nn.Flatten(),
            nn.Linear(width * side * side, embedding),
            nn.Tanh() if squash == "tanh" else nn.LayerNorm(embedding),
        )

    def forward(self, image):
        if self.use_coords:
            image = torch.cat(
                [image, self.coords.expand(image.shape[0], -1, -1, -1).to(image.dtype)], 1
            )
        features = self.stages(image)
        if self.attention is not None:
            b, c, h, w = features.shape
            tokens = features.flatten(2).transpose(1, 2) + self.position
            features = self.attention(tokens).transpose(1, 2).reshape(b, c, h, w)
        return self.project(features)


class MapDecoder(nn.Module):
    """Map embedding -> occupancy logits `(B, S, S)`, for the reconstruction loss."""

    def __init__(self, image_size: int, embedding: int, width: int = 32):
        super().__init__()
        self.side = _feature_side(image_size)
        self.width = width
        self.image_size = image_size
        self.expand = nn.Linear(embedding, width * self.side * self.side)
        self.up = nn.Sequential(
            nn.ConvTranspose2d(width, width, 4, stride=2, padding=1),
            nn.ReLU(inplace=True),
            nn.ConvTranspose2d(width, width // 2, 4, stride=2, padding=1),
            nn.ReLU(inplace=True),
            nn.ConvTranspose2d(width // 2, 1, 4, stride=2, padding=1),
        )

    def forward(self, embedding):
        x = self.expand(embedding).view(-1, self.width, self.side, self.side)
        logits = self.up(torch.relu(x))
        return logits[:, 0, : self.image_size, : self.image_size]


class NPFunction(nn.Module):
    """Pose (window frame) + scene embedding -> normalised potential.

    `pose_features = (x / L, y / L, sin theta, cos theta)` with L the half window side;
    `p = tanh(P f + b_p)`; `h1 = tanh(W_p p + scene_bias)` with `scene_bias = W_e e + b_1`;
    further tanh layers; a linear output in units of `w1 * pi`.
    """

    def __init__(self, config: ModelConfig):
        super().__init__()
        scene = config.map_embedding + config.footprint_embedding
        self.pose = nn.Linear(4, config.pose_embedding)
        self.first_pose = nn.Linear(config.pose_embedding, config.first_hidden, bias=False)
        self.first_scene = nn.Linear(scene, config.first_hidden)
        widths = [config.first_hidden, *config.hidden]
        self.hidden = nn.ModuleList(nn.Linear(a, b) for a, b in itertools.pairwise(widths))
        self.out = nn.Linear(widths[-1], 1)
        self.half_extent = config.half_extent
        with torch.no_grad():
            self.pose.weight.mul_(config.pose_init_scale)

    def pose_features(self, pose: torch.Tensor) -> torch.Tensor:
        """`(..., 3)` x, y (metres), theta -> `(..., 4)`."""
        return torch.stack(
            [
                pose[..., 0] / self.half_extent,
                pose[..., 1] / self.half_extent,
                torch.sin(pose[..., 2]),
                torch.cos(pose[..., 2]),
            ],
            dim=-1,
        )

    def scene_bias(self, embedding: torch.Tensor) -> torch.Tensor:
        """`(B, scene)` -> `(B, first_hidden)`: the per-step constant of the first layer."""
        return self.first_scene(embedding)

    def head(self, pose: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
        """`pose (..., 3)`, `bias (..., first_hidden)` -> normalised potential `(...)`."""
        h = torch.tanh(self.first_pose(torch.tanh(self.pose(self.pose_features(pose)))) + bias)
        for layer in self.hidden:
            h = torch.tanh(layer(h))
        return self.out(h)[..., 0]


class NPFieldModel(nn.Module):
    """Encoders, decoder and NPFunction together."""

    def __init__(self, config: ModelConfig | None = None):
        super().__init__()
        self.config = config or ModelConfig()
        c = self.config
        self.map_encoder = ImageEncoder(
            c.image_size, c.map_channels, c.map_embedding, c.attention, c.coord_channels
        )
        self.footprint_encoder = ImageEncoder(
            c.image_size,
            c.footprint_channels,
            c.footprint_embedding,
            attention=False,
            squash=c.footprint_squash,
        )
        self.decoder = MapDecoder(c.image_size, c.map_embedding)
        self.npfunction = NPFunction(c)

    def encode(self, maps: torch.Tensor, footprints: torch.Tensor):
        """`(B, S, S)` map windows and footprint images -> `(map_embedding, scene_bias)`."""
        dtype = self.npfunction.out.weight.dtype
        m = self.map_encoder(maps[:, None].to(dtype))
        f = self.footprint_encoder(footprints[:, None].to(dtype))
        return m, self.npfunction.scene_bias(torch.cat([m, f], dim=1))

    def forward(self, maps, footprints, poses):
        """Potential (normalised) of `poses (B, P, 3)` for each of B scenes, and map logits."""
        m, bias = self.encode(maps, footprints)
        value = self.npfunction.head(poses, bias[:, None, :].expand(-1, poses.shape[1], -1))
        return value, self.decoder(m)
