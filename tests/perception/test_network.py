"""Tests of the multi-scale CNN (roadpred.perception.network) and its dense application (.dense)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.ndimage
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from roadpred.perception.dense import defragment, dense_logits, fragment
from roadpred.perception.network import (
    N_CLASSES,
    NORM_EPS,
    NORM_RADIUS_PX,
    NORM_SIGMA_PX,
    Topology,
    all_topology_names,
    build_network,
    build_pyramid,
    extract_patches,
    local_normalize,
    normalized_pyramid,
    pad_levels,
    parse_topology,
    patch_logits,
    reflect_indices,
)


def _image(shape: tuple[int, ...], seed: int) -> torch.Tensor:
    """Smooth-ish random test image in [0, 1] with some structure (not pure noise)."""
    g = torch.Generator().manual_seed(seed)
    noise = torch.rand(shape, generator=g)
    rows = torch.linspace(0.0, 1.0, shape[-2])[:, None]
    return (0.5 * noise + 0.5 * rows.expand(shape[-2], shape[-1])).clamp(0.0, 1.0)


def _expected_param_count(nl: int, nc: int, kc: int, nf: int, n_pool: int) -> int:
    """Independent count: per branch, block k has nc convs of nf * 2**k filters; one FC layer."""
    total, in_ch = 0, 1
    for k in range(n_pool + 1):
        out_ch = nf * 2**k
        for _ in range(nc):
            total += in_ch * out_ch * kc * kc + out_ch
            in_ch = out_ch
    return nl * total + (nl * in_ch) * N_CLASSES + N_CLASSES


# --- construction ---------------------------------------------------------------------------------


def test_all_twenty_topologies_build_with_expected_sizes() -> None:
    names = all_topology_names()
    assert len(names) == 20 and len(set(names)) == 20
    for name in names:
        net = build_network(name, generator=0)
        nl, nc, nf = (int(v) for v in name.split("-")[1:])
        kc = 7 if nc == 1 else 3
        assert net.topology == Topology(nl, nc, nf) and net.topology.name == name
        assert net.topology.kernel == kc and net.topology.patch_size == 46
        assert len(net.branches) == nl and all(len(branch) == 3 for branch in net.branches)
        n_params = sum(p.numel() for p in net.parameters())
        assert n_params == _expected_param_count(nl, nc, kc, nf, n_pool=2), name


def test_known_parameter_count_of_smallest_topology() -> None:
    # 1->16, 16->32, 32->64 convs of 7x7 plus a 64 -> 6 output layer.
    expected = (16 * 49 + 16) + (16 * 32 * 49 + 32) + (32 * 64 * 49 + 64) + (64 * 6 + 6)
    assert sum(p.numel() for p in build_network("topo-1-1-16", generator=0).parameters()) == expected


@pytest.mark.parametrize(("n_pool", "patch_size"), [(0, 7), (1, 20), (2, 46), (3, 98)])
def test_patch_size_depends_on_pooling_only(n_pool: int, patch_size: int) -> None:
    for nc in (1, 3):
        assert parse_topology(f"topo-2-{nc}-16", n_pool=n_pool).patch_size == patch_size


@pytest.mark.parametrize(
    "name",
    [
        "topo-0-1-16",
        "topo-6-3-32",
        "topo-3-2-16",
        "topo-3-3-8",
        "topo-3-1-64",
        "topo3-3-16",
        "topo-3-3",
        "",
        "TOPO-1-1-16",
        "topo-01-1-16",
        "topo-1-1-16 ",
        "vgg16",
    ],
)
def test_bad_names_raise_value_error_naming_the_name(name: str) -> None:
    with pytest.raises(ValueError, match="nl in 1..5") as info:
        build_network(name, generator=0)
    assert repr(name) in str(info.value)


@pytest.mark.parametrize("n_pool", [-1, 5, 1.5])
def test_bad_pool_count_raises(n_pool: object) -> None:
    with pytest.raises(ValueError, match="n_pool"):
        parse_topology("topo-1-1-16", n_pool=n_pool)  # type: ignore[arg-type]


def test_bad_generator_raises() -> None:
    with pytest.raises(ValueError, match="generator"):
        build_network("topo-1-1-16", generator=-3)


# --- determinism ----------------------------------------------------------------------------------


def test_same_generator_seed_gives_identical_weights_without_touching_global_rng() -> None:
    global_state = torch.get_rng_state()
    a = build_network("topo-2-3-16", generator=torch.Generator().manual_seed(11))
    b = build_network("topo-2-3-16", generator=torch.Generator().manual_seed(11))
    c = build_network("topo-2-3-16", generator=11)
    d = build_network("topo-2-3-16", generator=12)
    assert torch.equal(torch.get_rng_state(), global_state)
    for key, value in a.state_dict().items():
        assert torch.equal(value, b.state_dict()[key]) and torch.equal(value, c.state_dict()[key])
    assert not torch.equal(a.classifier.weight, d.classifier.weight)


def test_dense_inference_is_deterministic() -> None:
    net = build_network("topo-1-3-16", generator=2)
    image = _image((1, 1, 24, 20), seed=3)
    with torch.inference_mode():
        assert torch.equal(dense_logits(net, image), dense_logits(net, image))


# --- dense == patch-wise --------------------------------------------------------------------------


def _border_and_random_pixels(height: int, width: int, count: int, seed: int) -> tuple[torch.Tensor, ...]:
    g = torch.Generator().manual_seed(seed)
    fixed_r = [0, 0, height - 1, height - 1, 1, height - 2, height // 2, 0, height - 1]
    fixed_c = [0, width - 1, 0, width - 1, width - 2, 1, 0, width // 2, width // 2 + 1]
    rows = torch.cat([torch.tensor(fixed_r), torch.randint(0, height, (count,), generator=g)])
    cols = torch.cat([torch.tensor(fixed_c), torch.randint(0, width, (count,), generator=g)])
    return rows, cols


@pytest.mark.parametrize(
    ("name", "n_pool", "shape"),
    [
        ("topo-1-1-16", 2, (40, 48)),
        ("topo-3-1-16", 2, (40, 48)),
        ("topo-3-3-16", 2, (37, 45)),  # odd sizes: pyramid padding and odd fragment sizes
        ("topo-5-3-16", 2, (40, 48)),  # lowest level 3 x 3: patch padding far wider than the level
        ("topo-2-3-32", 2, (40, 48)),
        ("topo-2-1-16", 1, (21, 30)),
        ("topo-1-3-16", 3, (23, 18)),
    ],
)
def test_dense_equals_patchwise(name: str, n_pool: int, shape: tuple[int, int]) -> None:
    net = build_network(name, generator=7, n_pool=n_pool)
    image = _image((2, 1, *shape), seed=5)
    rows, cols = _border_and_random_pixels(*shape, count=40, seed=6)
    batch = torch.arange(rows.numel()) % 2
    with torch.inference_mode():
        dense = dense_logits(net, image)
        patch = patch_logits(net, image, rows, cols, batch_index=batch)
    assert dense.shape == (2, N_CLASSES, *shape)
    assert patch.abs().max() > 1e-2  # the comparison is not trivially between zeros
    torch.testing.assert_close(dense[batch, :, rows, cols], patch, atol=1e-4, rtol=0.0)


# --- linear upscaling of the lower levels -----------------------------------------------------------


def test_linear_upscale_interpolates_between_block_centres() -> None:
    """A level map linear in (u, v) becomes linear in (r, c) at level 0, through the block centres."""
    from roadpred.perception.dense import _upscale

    for level in (1, 2, 3):
        h_l, w_l = 6, 7
        u = torch.arange(h_l, dtype=torch.float64)[:, None]
        v = torch.arange(w_l, dtype=torch.float64)[None, :]
        level_map = (2.0 * u - 0.5 * v + 1.0).expand(1, 6, h_l, w_l).contiguous()
        scale = 2**level
        out = _upscale(level_map, h_l * scale, w_l * scale, level, "linear")
        r = torch.arange(h_l * scale, dtype=torch.float64)[:, None]
        c = torch.arange(w_l * scale, dtype=torch.float64)[None, :]
        tr = ((r - (scale - 1) / 2) / scale).clamp(0, h_l - 1)
        tc = ((c - (scale - 1) / 2) / scale).clamp(0, w_l - 1)
        torch.testing.assert_close(out[0, 0], 2.0 * tr - 0.5 * tc + 1.0, atol=1e-12, rtol=0.0)
        # the block average of the interior blocks is the block's own value (nothing shifts)
        blocks = out[0, 0].reshape(h_l, scale, w_l, scale).mean(dim=(1, 3))
        torch.testing.assert_close(blocks[1:-1, 1:-1], level_map[0, 0, 1:-1, 1:-1], atol=1e-12, rtol=0.0)
        nearest = _upscale(level_map, h_l * scale, w_l * scale, level, "nearest")
        assert torch.equal(nearest[0, 0, ::scale, ::scale], level_map[0, 0])


def test_linear_upscale_keeps_level_zero_and_single_level_networks_exact() -> None:
    image = _image((1, 1, 40, 48), seed=5)
    single = build_network("topo-1-3-16", generator=7)
    multi = build_network("topo-3-3-16", generator=7)
    with torch.inference_mode():
        assert torch.equal(dense_logits(single, image, upscale="linear"), dense_logits(single, image))
        lin, near = dense_logits(multi, image, upscale="linear"), dense_logits(multi, image, upscale="nearest")
    assert lin.shape == near.shape == (1, N_CLASSES, 40, 48)
    assert not torch.equal(lin, near)  # the lower levels are interpolated
    # the same per-level contributions, only redistributed within about a block: close on average
    assert (lin - near).abs().mean() < 0.5 * near.abs().mean()


def test_unknown_upscale_mode_is_refused() -> None:
    net = build_network("topo-2-1-16", generator=0)
    with pytest.raises(ValueError, match="upscale must be one of nearest, linear"):
        dense_logits(net, _image((1, 1, 16, 16), seed=0), upscale="cubic")


# --- shapes, dtypes, bad input --------------------------------------------------------------------


def test_output_shapes_and_dtypes() -> None:
    net = build_network("topo-2-1-16", generator=0)
    image = _image((3, 1, 17, 26), seed=1)
    with torch.inference_mode():
        dense = dense_logits(net, image)
        patches = torch.zeros((5, 2, 46, 46))
        logits = net(patches)
        double = dense_logits(net.double(), image.double())
    assert dense.shape == (3, N_CLASSES, 17, 26) and dense.dtype == torch.float32
    assert logits.shape == (5, N_CLASSES) and logits.dtype == torch.float32
    assert double.dtype == torch.float64
    torch.testing.assert_close(double.float(), dense, atol=1e-4, rtol=0.0)


@pytest.mark.parametrize(
    "image",
    [torch.zeros((1, 8, 8)), torch.zeros((1, 3, 8, 8)), torch.zeros((1, 1, 8, 8), dtype=torch.uint8)],
)
def test_bad_images_raise(image: torch.Tensor) -> None:
    net = build_network("topo-1-1-16", generator=0)
    with pytest.raises(ValueError, match="image"):
        dense_logits(net, image)


def test_bad_patch_shape_and_pixels_raise() -> None:
    net = build_network("topo-2-1-16", generator=0)
    with pytest.raises(ValueError, match="patches must have shape"):
        net(torch.zeros((1, 1, 46, 46)))
    with pytest.raises(ValueError, match="inside"):
        patch_logits(net, torch.zeros((1, 1, 8, 8)), torch.tensor([8]), torch.tensor([0]))


# --- preprocessing --------------------------------------------------------------------------------


def _reference_normalize(image: np.ndarray) -> np.ndarray:
    """Straightforward scipy version: Gaussian mean and variance with whole-sample mirroring."""
    truncate = NORM_RADIUS_PX / NORM_SIGMA_PX
    smooth = lambda a: scipy.ndimage.gaussian_filter(a, NORM_SIGMA_PX, mode="mirror", truncate=truncate)  # noqa: E731
    centred = image - smooth(image)
    return centred / np.sqrt(smooth(centred**2) + NORM_EPS)


def test_local_normalize_constant_image_gives_zeros() -> None:
    out = local_normalize(torch.full((2, 1, 12, 15), 0.37))
    assert out.shape == (2, 1, 12, 15)
    torch.testing.assert_close(out, torch.zeros_like(out), atol=1e-5, rtol=0.0)


def test_local_normalize_matches_scipy_reference() -> None:
    image = _image((1, 1, 30, 33), seed=9).double()
    expected = _reference_normalize(image[0, 0].numpy())
    np.testing.assert_allclose(local_normalize(image)[0, 0].numpy(), expected, atol=1e-10)


def test_local_normalize_has_unit_local_variance_on_noise() -> None:
    image = _image((1, 1, 64, 64), seed=4)
    out = local_normalize(image)[0, 0, 16:-16, 16:-16]
    assert abs(float(out.mean())) < 0.1 and 0.8 < float(out.std()) < 1.2


@given(size=st.integers(1, 6), before=st.integers(0, 15), after=st.integers(0, 15))
@settings(max_examples=60, deadline=None)
def test_reflect_indices_match_numpy_reflect(size: int, before: int, after: int) -> None:
    expected = (
        np.pad(np.arange(size), (before, after), mode="reflect")
        if size > 1
        else np.zeros(size + before + after, dtype=int)
    )
    np.testing.assert_array_equal(reflect_indices(size, before, after).numpy(), expected)


def test_pyramid_is_two_by_two_average_with_padded_odd_sizes() -> None:
    image = _image((1, 1, 13, 10), seed=2)
    levels = build_pyramid(image, 3)
    assert [tuple(level.shape[-2:]) for level in levels] == [(13, 10), (8, 6), (4, 3)]
    assert torch.equal(levels[0], image)
    padded = np.pad(image[0, 0].numpy(), ((0, 3), (0, 2)), mode="reflect")
    level1 = padded.reshape(8, 2, 6, 2).mean(axis=(1, 3))
    np.testing.assert_allclose(levels[1][0, 0].numpy(), level1, atol=1e-6)
    np.testing.assert_allclose(
        levels[2][0, 0].numpy(), level1.reshape(4, 2, 3, 2).mean(axis=(1, 3)), atol=1e-6
    )


def test_patch_centre_and_level_alignment() -> None:
    image = _image((1, 1, 20, 24), seed=8)
    levels = normalized_pyramid(image, 2)
    patches = extract_patches(
        pad_levels(levels, 46), torch.tensor([0, 0]), torch.tensor([5, 19]), torch.tensor([7, 23]), 46
    )
    assert patches.shape == (2, 2, 46, 46)
    # Centre pixel at index P // 2 = 23; level 1 uses the level-1 pixel containing the level-0 pixel.
    assert patches[0, 0, 23, 23] == levels[0][0, 0, 5, 7] and patches[0, 1, 23, 23] == levels[1][0, 0, 2, 3]
    assert (
        patches[1, 0, 23, 23] == levels[0][0, 0, 19, 23] and patches[1, 1, 23, 23] == levels[1][0, 0, 9, 11]
    )
    # The patch corner reaches level-0 pixel (5 - 23, 7 - 23) = (-18, -16), mirrored to (18, 16).
    assert patches[0, 0, 0, 0] == levels[0][0, 0, 18, 16]


def test_fragment_layout_and_round_trip() -> None:
    x = torch.arange(2 * 3 * 4 * 6, dtype=torch.float32).reshape(2, 3, 4, 6)
    frags = fragment(x)
    assert frags.shape == (8, 3, 2, 3)
    for di in (0, 1):
        for dj in (0, 1):
            for n in (0, 1):
                assert torch.equal(frags[(2 * di + dj) * 2 + n], x[n, :, di::2, dj::2])
    assert torch.equal(defragment(frags), x)
    square = x[..., :4]
    assert torch.equal(defragment(defragment(fragment(fragment(square)))), square)
    with pytest.raises(ValueError, match="even"):
        fragment(x[..., :3, :])
