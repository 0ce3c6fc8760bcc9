"""The paper's multi-scale CNN family ``topo-{nl}-{nc}-{nf}`` and its patch-wise application.

Limmer et al. (ITSC 2016), section "Scene Labeling" and "Training of the CNN". The same weights are
applied in two ways; both start from the same preprocessing (:func:`normalized_pyramid`):

* patch-wise (this module): :meth:`MultiScaleCNN.forward` takes one patch per pyramid level and runs
  the ordinary strided network (2x2 max pooling with stride 2) -> 6 logits per patch;
  :func:`patch_logits` cuts those patches out of a whole image for chosen pixels;
* dense (:mod:`roadpred.perception.dense`): overlapping pooling, fragmentation, defragmentation,
  upscaling and a 1x1 convolutional output layer give the same logits for every pixel at once.

Conventions (the paper is silent on these; each is the standard choice and is tested):

* **Pyramid.** Level 0 is the input image itself. For the lower levels the image is first
  reflect-padded at the bottom and right to ``H' x W'``, multiples of ``2**(nl - 1)`` pixels; level
  ``l >= 1`` is then the 2x2 average (box filter, stride 2) of the padded level ``l - 1``, so it has
  ``H' / 2**l >= ceil(H / 2**l)`` rows and every level-0 pixel lies inside one level-``l`` pixel.
* **Local normalization.** Each level separately: ``mu = G * x``, ``v = x - mu``,
  ``sigma2 = G * v**2``, ``y = v / sqrt(sigma2 + eps)`` with ``G`` a normalized Gaussian window of
  ``sigma = 3`` level pixels truncated at radius 7 (15 x 15), borders mirrored (``numpy.pad`` mode
  ``reflect``), ``eps = 1e-4`` for images scaled to [0, 1] (a std floor of 0.01 ~ 2.5 grey levels,
  so flat dark areas are not blown up to unit variance). A constant image maps to zeros.
* **Branch.** ``np`` (default 2, configurable as ``n_pool``) 2x2 max-pooling layers alternating with
  ``np + 1`` blocks of ``nc`` "valid" ReLU convolutions of kernel ``kc``; ``nf`` filters in the
  first block, doubled after every pooling. Each block crops ``nc * (kc - 1) = 6`` pixels for both
  allowed ``(nc, kc)`` pairs, so the patch size depends on ``np`` only: 7, 20, 46, 98 for
  ``np`` = 0, 1, 2, 3 (46 x 46 at every pyramid level for the default ``np = 2``).
* **Patch centre.** The patch for pixel ``u`` of a level covers rows ``u - P//2 .. u - P//2 + P - 1``
  (for even ``P`` the centre pixel is the lower-right of the four central pixels), likewise columns.
* **Alignment.** Level-0 pixel ``(r, c)`` uses the level-``l`` pixel that contains it,
  ``(r // 2**l, c // 2**l)``; the dense path matches this by nearest-neighbour upscaling.
* **Borders.** Each normalized level is reflect-padded (``numpy.pad`` mode ``reflect``, repeated
  periodically where the pad exceeds the level size) so every pixel gets a full patch.
* **Output layer.** One fully connected layer over the concatenated last-block features of all levels
  (level 0 first) -> 6 logits for the classes 0 background, 1 road, 2 vehicle, 3 sky, 4 vru,
  5 infrastructure.
* **Initialization.** All weights are drawn from Gaussians (as in the paper) with He standard
  deviation ``sqrt(2 / fan_in)`` for the ReLU convolutions and ``sqrt(1 / fan_in)`` for the output
  layer; biases are zero. The draw uses only the ``torch.Generator`` (or int seed) passed in.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

N_CLASSES = 6
"""Output classes: 0 background, 1 road, 2 vehicle, 3 sky, 4 vru, 5 infrastructure."""

CONV_VARIANTS: tuple[tuple[int, int], ...] = ((1, 7), (3, 3))
"""Allowed ``(nc, kc)`` pairs (paper, "Training of the CNN")."""
FILTER_VARIANTS: tuple[int, ...] = (16, 32)
"""Allowed ``nf``."""
LEVEL_RANGE: tuple[int, int] = (1, 5)
"""Allowed ``nl``, inclusive."""

NORM_SIGMA_PX = 3.0
"""Standard deviation of the Gaussian normalization window [level pixels]."""
NORM_RADIUS_PX = 7
"""Truncation radius of the normalization window [level pixels] (window 15 x 15)."""
NORM_EPS = 1e-4
"""Variance floor of the local normalization [(image units)^2, images in [0, 1]]."""

_NAME_PATTERN = re.compile(r"topo-(\d+)-(\d+)-(\d+)")
_KERNEL_FOR_NC = dict(CONV_VARIANTS)


@dataclass(frozen=True)
class Topology:
    """One member of the ``topo-{nl}-{nc}-{nf}`` family; validated when built.

    Attributes
    ----------
    n_levels : int
        Pyramid levels ``nl`` in 1..5.
    n_conv : int
        Convolutions per block ``nc``; the kernel ``kc`` follows from it (1 -> 7, 3 -> 3).
    n_filters : int
        Filters of the first block ``nf``, 16 or 32.
    n_pool : int
        2x2 max-pooling layers per branch ``np`` (not stated by the paper; default 2).
    """

    n_levels: int
    n_conv: int
    n_filters: int
    n_pool: int = 2

    def __post_init__(self) -> None:
        lo, hi = LEVEL_RANGE
        if not (isinstance(self.n_levels, int) and lo <= self.n_levels <= hi):
            raise ValueError(f"n_levels (nl) must be an integer in {lo}..{hi}, got {self.n_levels!r}")
        if self.n_conv not in _KERNEL_FOR_NC:
            raise ValueError(f"n_conv (nc) must be one of {sorted(_KERNEL_FOR_NC)}, got {self.n_conv!r}")
        if self.n_filters not in FILTER_VARIANTS:
            raise ValueError(f"n_filters (nf) must be one of {FILTER_VARIANTS}, got {self.n_filters!r}")
        if not (isinstance(self.n_pool, int) and 0 <= self.n_pool <= 4):
            raise ValueError(f"n_pool (np) must be an integer in 0..4, got {self.n_pool!r}")

    @property
    def name(self) -> str:
        """The paper's name, e.g. ``"topo-4-3-32"`` (``n_pool`` is not part of it)."""
        return f"topo-{self.n_levels}-{self.n_conv}-{self.n_filters}"

    @property
    def kernel(self) -> int:
        """Convolution kernel size ``kc`` [pixels]."""
        return _KERNEL_FOR_NC[self.n_conv]

    @property
    def n_blocks(self) -> int:
        """Convolution blocks per branch, ``np + 1``."""
        return self.n_pool + 1

    @property
    def block_channels(self) -> tuple[int, ...]:
        """Filters of each block: ``nf`` doubled after every pooling."""
        return tuple(self.n_filters * 2**k for k in range(self.n_blocks))

    @property
    def crop_per_block(self) -> int:
        """Pixels a block's valid convolutions remove per axis, ``nc * (kc - 1)`` (6 for all variants)."""
        return self.n_conv * (self.kernel - 1)

    @property
    def patch_size(self) -> int:
        """Input patch side ``P`` per pyramid level [level pixels] giving one output; 46 for ``np = 2``."""
        size = 1
        for _ in range(self.n_pool):
            size = 2 * (size + self.crop_per_block)
        return size + self.crop_per_block

    @property
    def feature_channels(self) -> int:
        """Inputs of the fully connected output layer: last-block filters times ``nl``."""
        return self.block_channels[-1] * self.n_levels


def parse_topology(name: str, *, n_pool: int = 2) -> Topology:
    """Parse ``"topo-{nl}-{nc}-{nf}"`` into a :class:`Topology`.

    Raises
    ------
    ValueError
        Naming the bad name and the allowed pattern and ranges.
    """
    allowed = (
        f"expected 'topo-{{nl}}-{{nc}}-{{nf}}' with nl in {LEVEL_RANGE[0]}..{LEVEL_RANGE[1]}, "
        f"nc in {sorted(_KERNEL_FOR_NC)} (kernel 7 for nc=1, 3 for nc=3), nf in {list(FILTER_VARIANTS)}"
    )
    match = _NAME_PATTERN.fullmatch(name) if isinstance(name, str) else None
    if match is None:
        raise ValueError(f"unknown network topology {name!r}: {allowed}")
    nl, nc, nf = (int(g) for g in match.groups())
    try:
        topology = Topology(n_levels=nl, n_conv=nc, n_filters=nf, n_pool=n_pool)
    except ValueError as err:
        raise ValueError(f"unknown network topology {name!r}: {allowed} ({err})") from None
    if topology.name != name:  # e.g. leading zeros, "topo-01-1-16"
        raise ValueError(f"unknown network topology {name!r}: {allowed}")
    return topology


def all_topology_names() -> tuple[str, ...]:
    """The paper's 20 topology names, ordered by ``nl``, ``(nc, kc)``, ``nf``."""
    lo, hi = LEVEL_RANGE
    return tuple(
        f"topo-{nl}-{nc}-{nf}"
        for nl in range(lo, hi + 1)
        for nc, _ in CONV_VARIANTS
        for nf in FILTER_VARIANTS
    )


class MultiScaleCNN(nn.Module):
    """The multi-scale CNN: one unshared branch per pyramid level joined by a fully connected layer.

    ``forward`` is the patch-wise (strided) network; :func:`roadpred.perception.dense.dense_logits`
    applies the same weights densely to whole images.

    Attributes
    ----------
    topology : Topology
    branches : nn.ModuleList
        ``branches[l][k]`` is the ``nn.ModuleList`` of the ``nc`` convolutions of block ``k`` of level ``l``.
    classifier : nn.Linear
        ``(6, feature_channels)`` output layer; inputs ordered level 0 first.
    """

    def __init__(self, topology: Topology, *, generator: torch.Generator | int) -> None:
        super().__init__()
        self.topology = topology
        self.branches = nn.ModuleList(_make_branch(topology) for _ in range(topology.n_levels))
        self.classifier = nn.utils.skip_init(nn.Linear, topology.feature_channels, N_CLASSES)
        init_weights(self, generator=generator)

    def forward(self, patches: torch.Tensor) -> torch.Tensor:
        """Patch-wise logits.

        Parameters
        ----------
        patches : (N, nl, P, P) float
            One normalized patch per pyramid level (level 0 first), ``P = topology.patch_size``.

        Returns
        -------
        (N, 6) float
            Class logits for the centre pixel of each patch.
        """
        size = self.topology.patch_size
        expected = (self.topology.n_levels, size, size)
        if patches.ndim != 4 or tuple(patches.shape[1:]) != expected:
            raise ValueError(
                f"patches must have shape (N, {', '.join(map(str, expected))}), got {tuple(patches.shape)}"
            )
        features = [
            branch_features(blocks, patches[:, level : level + 1]).flatten(1)
            for level, blocks in enumerate(self.branches)
        ]
        return self.classifier(torch.cat(features, dim=1))


def _make_branch(topology: Topology) -> nn.ModuleList:
    blocks = []
    in_channels = 1
    for channels in topology.block_channels:
        convs = []
        for _ in range(topology.n_conv):
            # skip_init: no draw from torch's global RNG; init_weights draws from the given generator.
            convs.append(nn.utils.skip_init(nn.Conv2d, in_channels, channels, topology.kernel))
            in_channels = channels
        blocks.append(nn.ModuleList(convs))
    return nn.ModuleList(blocks)


def branch_features(blocks: nn.ModuleList, x: torch.Tensor) -> torch.Tensor:
    """Run one branch in strided (patch-wise) mode.

    Parameters
    ----------
    blocks : nn.ModuleList
        One branch of :attr:`MultiScaleCNN.branches`.
    x : (N, 1, S, S) float
        Normalized input; ``S = P`` gives a ``1 x 1`` output.

    Returns
    -------
    (N, C_last, S', S') float
        Last-block features after ReLU.
    """
    for k, convs in enumerate(blocks):
        if k > 0:
            x = max_pool_2x2(x)
        for conv in convs:
            x = F.relu(conv(x))
    return x


def max_pool_2x2(x: torch.Tensor) -> torch.Tensor:
    """2x2 max pooling with stride 2 (odd last rows/columns dropped): ``(N, C, H, W)`` -> ``(N, C, H//2, W//2)``.

    The values of ``F.max_pool2d(x, 2, stride=2)``. Without gradients two elementwise maxima of
    strided views (no argmax indices: torch's CPU kernel computes them even in inference mode, 15 %
    of the strided mode's time on the default model); with gradients ``F.max_pool2d`` itself.
    """
    if torch.is_grad_enabled() and x.requires_grad:
        return F.max_pool2d(x, kernel_size=2, stride=2)
    x = x[..., : x.shape[-2] // 2 * 2, : x.shape[-1] // 2 * 2]
    rows = torch.maximum(x[..., 0::2, :], x[..., 1::2, :])
    return torch.maximum(rows[..., 0::2], rows[..., 1::2])


def init_weights(net: MultiScaleCNN, *, generator: torch.Generator | int) -> None:
    """Draw all parameters of ``net`` in place from Gaussians, using only ``generator``.

    Convolutions get ``N(0, 2 / fan_in)`` (He), the output layer ``N(0, 1 / fan_in)``; biases are zero.
    Weights are drawn in module order (level 0 branch first, output layer last), so equal generators
    give equal weights; torch's global RNG is never used.
    """
    gen = as_generator(generator)
    with torch.no_grad():
        for module in net.modules():
            if isinstance(module, nn.Conv2d | nn.Linear):
                fan_in = module.weight[0].numel()
                gain = 2.0 if isinstance(module, nn.Conv2d) else 1.0
                module.weight.normal_(0.0, math.sqrt(gain / fan_in), generator=gen)
                module.bias.zero_()


def as_generator(generator: torch.Generator | int) -> torch.Generator:
    """A ``torch.Generator`` from a generator (returned as is) or a non-negative int seed."""
    if isinstance(generator, torch.Generator):
        return generator
    if isinstance(generator, int) and not isinstance(generator, bool) and generator >= 0:
        return torch.Generator().manual_seed(generator)
    raise ValueError(f"generator must be a torch.Generator or a non-negative int seed, got {generator!r}")


def build_network(name: str, *, generator: torch.Generator | int, n_pool: int = 2) -> MultiScaleCNN:
    """Build and initialize a topology by name, e.g. ``build_network("topo-4-3-32", generator=0)``.

    Parameters
    ----------
    name : str
        ``"topo-{nl}-{nc}-{nf}"``, see :func:`parse_topology`.
    generator : torch.Generator or int
        Source of the initial weights (an int is a seed for a fresh ``torch.Generator``).
    n_pool : int
        Pooling layers per branch ``np`` (default 2, patch size 46).
    """
    return MultiScaleCNN(parse_topology(name, n_pool=n_pool), generator=generator)


# --- preprocessing: pyramid and local normalization ----------------------------------------------


def reflect_indices(size: int, before: int, after: int) -> torch.Tensor:
    """Source indices of a mirror padding (``numpy.pad`` mode ``reflect``) of any width.

    Parameters
    ----------
    size : int
        Length of the axis to pad (>= 1).
    before, after : int
        Pad widths [pixels], may exceed ``size``; the mirror repeats with period ``2 * (size - 1)``.

    Returns
    -------
    (before + size + after,) int64
        ``padded = x[..., idx]``.
    """
    if size < 1 or before < 0 or after < 0:
        raise ValueError(f"need size >= 1 and non-negative pads, got size={size}, pads=({before}, {after})")
    positions = torch.arange(-before, size + after)
    if size == 1:
        return torch.zeros_like(positions)
    period = 2 * (size - 1)
    folded = torch.remainder(positions, period)
    return torch.where(folded < size, folded, period - folded)


def reflect_pad(x: torch.Tensor, top: int, bottom: int, left: int, right: int) -> torch.Tensor:
    """Mirror-pad the last two axes of ``x`` (``numpy.pad`` mode ``reflect``) by any widths [pixels]."""
    rows = reflect_indices(x.shape[-2], top, bottom).to(x.device)
    cols = reflect_indices(x.shape[-1], left, right).to(x.device)
    return x.index_select(-2, rows).index_select(-1, cols)


def gaussian_window(sigma_px: float = NORM_SIGMA_PX, radius_px: int = NORM_RADIUS_PX) -> torch.Tensor:
    """Normalized 1-D Gaussian taps, ``(2 * radius_px + 1,)`` float64, summing to one."""
    offsets = torch.arange(-radius_px, radius_px + 1, dtype=torch.float64)
    taps = torch.exp(-0.5 * (offsets / sigma_px) ** 2)
    return taps / taps.sum()


def _smooth(x: torch.Tensor, taps: torch.Tensor) -> torch.Tensor:
    """Separable mirror-border filtering of ``(B, 1, H, W)`` with 1-D ``taps``."""
    radius = (taps.numel() - 1) // 2
    padded = reflect_pad(x, radius, radius, radius, radius)
    kernel = taps.to(dtype=x.dtype, device=x.device)
    padded = F.conv2d(padded, kernel.view(1, 1, -1, 1))
    return F.conv2d(padded, kernel.view(1, 1, 1, -1))


def local_normalize(
    image: torch.Tensor,
    *,
    sigma_px: float = NORM_SIGMA_PX,
    radius_px: int = NORM_RADIUS_PX,
    eps: float = NORM_EPS,
) -> torch.Tensor:
    """Zero-mean, unit-variance normalization in a Gaussian neighbourhood.

    ``y = (x - G*x) / sqrt(G*(x - G*x)**2 + eps)`` with ``G`` the normalized Gaussian window of
    ``sigma_px`` truncated at ``radius_px`` and mirrored borders.

    Parameters
    ----------
    image : (B, 1, H, W) float
        Intensities, nominally in [0, 1].

    Returns
    -------
    (B, 1, H, W) float
        Normalized image, same dtype.
    """
    check_image(image)
    taps = gaussian_window(sigma_px, radius_px)
    centred = image - _smooth(image, taps)
    variance = _smooth(centred * centred, taps)
    return centred / torch.sqrt(variance + eps)


def build_pyramid(image: torch.Tensor, n_levels: int) -> list[torch.Tensor]:
    """Image pyramid by 2x2 average pooling (not normalized).

    Parameters
    ----------
    image : (B, 1, H, W) float
    n_levels : int
        Levels ``nl`` >= 1.

    Returns
    -------
    list of ``nl`` float tensors
        Level 0 is ``image`` (B, 1, H, W). Level ``l >= 1`` is (B, 1, H' / 2**l, W' / 2**l), the
        2x2 box average of the previous level, where ``H'``, ``W'`` are ``H``, ``W`` rounded up to a
        multiple of ``2**(nl - 1)`` by mirroring the image at its bottom and right border.
    """
    check_image(image)
    if n_levels < 1:
        raise ValueError(f"n_levels must be >= 1, got {n_levels}")
    step = 2 ** (n_levels - 1)
    height, width = image.shape[-2:]
    level = reflect_pad(image, 0, (-height) % step, 0, (-width) % step)
    levels = [image]
    for _ in range(n_levels - 1):
        level = F.avg_pool2d(level, kernel_size=2, stride=2)
        levels.append(level)
    return levels


def normalized_pyramid(image: torch.Tensor, n_levels: int, *, eps: float = NORM_EPS) -> list[torch.Tensor]:
    """:func:`build_pyramid` followed by :func:`local_normalize` of every level (the network input)."""
    return [local_normalize(level, eps=eps) for level in build_pyramid(image, n_levels)]


def check_image(image: torch.Tensor) -> None:
    """Raise ``ValueError`` unless ``image`` is a non-empty (B, 1, H, W) floating-point tensor."""
    if not isinstance(image, torch.Tensor) or image.ndim != 4 or image.shape[1] != 1:
        shape = tuple(image.shape) if isinstance(image, torch.Tensor) else type(image).__name__
        raise ValueError(f"image must be a (B, 1, H, W) float tensor, got {shape}")
    if not image.is_floating_point():
        raise ValueError(f"image must be floating point (scaled to [0, 1]), got {image.dtype}")
    if image.shape[-2] < 1 or image.shape[-1] < 1:
        raise ValueError(f"image must be non-empty, got {tuple(image.shape)}")


# --- patch-wise application ------------------------------------------------------------------------


def patch_margins(patch_size: int) -> tuple[int, int]:
    """Pixels a patch reaches ``(before, after)`` its centre pixel: ``(P // 2, P - 1 - P // 2)``."""
    return patch_size // 2, patch_size - 1 - patch_size // 2


def pad_levels(levels: Sequence[torch.Tensor], patch_size: int) -> list[torch.Tensor]:
    """Reflect-pad every normalized level by :func:`patch_margins` so each pixel has a full patch."""
    before, after = patch_margins(patch_size)
    return [reflect_pad(level, before, after, before, after) for level in levels]


def extract_patches(
    padded_levels: Sequence[torch.Tensor],
    batch_index: torch.Tensor,
    rows: torch.Tensor,
    cols: torch.Tensor,
    patch_size: int,
) -> torch.Tensor:
    """Cut the per-level patches for level-0 pixels.

    Parameters
    ----------
    padded_levels : list of (B, 1, H_l + P - 1, W_l + P - 1) float
        Output of :func:`pad_levels`.
    batch_index, rows, cols : (N,) int64
        Image index and level-0 pixel of each requested output.
    patch_size : int
        ``P``.

    Returns
    -------
    (N, nl, P, P) float
        Patch of level ``l`` centred (see module docstring) at ``(rows // 2**l, cols // 2**l)``.
    """
    offsets = torch.arange(patch_size)
    patches = []
    for level, padded in enumerate(padded_levels):
        # Padded index u + P//2 is level pixel u, so the patch starts at padded index u.
        r = (rows // 2**level)[:, None] + offsets[None, :]
        c = (cols // 2**level)[:, None] + offsets[None, :]
        plane = padded[:, 0]
        patches.append(plane[batch_index[:, None, None], r[:, :, None], c[:, None, :]])
    return torch.stack(patches, dim=1)


def patch_logits(
    net: MultiScaleCNN,
    image: torch.Tensor,
    rows: torch.Tensor,
    cols: torch.Tensor,
    *,
    batch_index: torch.Tensor | None = None,
    chunk: int = 256,
) -> torch.Tensor:
    """Patch-wise logits for chosen pixels of whole images (reference for the dense path).

    Parameters
    ----------
    net : MultiScaleCNN
    image : (B, 1, H, W) float
        Intensities in [0, 1].
    rows, cols : (N,) int64
        Level-0 pixels, ``0 <= rows < H``, ``0 <= cols < W``.
    batch_index : (N,) int64, optional
        Image of each pixel; default all 0.
    chunk : int
        Patches per forward pass.

    Returns
    -------
    (N, 6) float
    """
    rows, cols = torch.as_tensor(rows, dtype=torch.long), torch.as_tensor(cols, dtype=torch.long)
    if batch_index is None:
        batch_index = torch.zeros_like(rows)
    batch_index = torch.as_tensor(batch_index, dtype=torch.long)
    check_image(image)
    height, width = image.shape[-2:]
    if rows.numel() and (rows.min() < 0 or rows.max() >= height or cols.min() < 0 or cols.max() >= width):
        raise ValueError(f"pixels must lie inside the {height} x {width} image")
    size = net.topology.patch_size
    padded = pad_levels(normalized_pyramid(image, net.topology.n_levels), size)
    out = [
        net(
            extract_patches(
                padded, batch_index[i : i + chunk], rows[i : i + chunk], cols[i : i + chunk], size
            )
        )
        for i in range(0, rows.numel(), chunk)
    ]
    return torch.cat(out) if out else image.new_zeros((0, N_CLASSES))
