"""fogsim.viz: colour maps and contact sheets, their values and their refusals."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from tests.checks import refused
from fogsim.viz import colorize_depth, colorize_scalar, contact_sheet

TURBO = cv2.applyColorMap(np.arange(256, dtype=np.uint8)[:, None], cv2.COLORMAP_TURBO)[:, 0, ::-1]


def test_colorize_scalar_maps_the_range_onto_turbo():
    v = np.array([[0.0, 0.5, 1.0, -3.0, 7.0, np.inf, -np.inf, np.nan]])
    rgb = colorize_scalar(v, 0.0, 1.0)
    assert rgb.shape == (1, 8, 3) and rgb.dtype == np.uint8
    for k, code in enumerate([0, 128, 255, 0, 255, 255, 0]):
        assert np.array_equal(rgb[0, k], TURBO[code]), k
    assert np.array_equal(rgb[0, 7], [0, 0, 0])  # NaN is black
    # a shifted range: the same colours at the same relative positions
    assert np.array_equal(colorize_scalar(v[:, :3] * 10 + 5, 5.0, 15.0), rgb[:, :3])
    assert np.array_equal(colorize_scalar(v[:, :3, None]), rgb[:, :3])  # (H, W, 1)


def test_colorize_depth_is_inverse_depth():
    d = np.array([[0.5, 1.0, 2.0, 4.0, np.inf, np.nan, 0.0]])
    rgb = colorize_depth(d, near_m=1.0)
    expect = colorize_scalar(np.array([[1.0, 1.0, 0.5, 0.25, 0.0, np.nan, 1.0]]))
    assert np.array_equal(rgb, expect)
    assert not np.array_equal(rgb[0, 4], [0, 0, 0])  # the sky is dark blue, not "no data"
    assert np.array_equal(colorize_depth(d * 3, near_m=3.0), rgb)  # scale-free in near_m


@pytest.mark.parametrize("call, match", [
    (lambda: colorize_scalar(np.ones((2, 2)), 1.0, 1.0), "vmin < vmax"),
    (lambda: colorize_scalar(np.ones((2, 2)), 2.0, 1.0), "vmin < vmax"),
    (lambda: colorize_scalar(np.ones((2, 2)), np.nan, 1.0), "vmin=nan"),
    (lambda: colorize_scalar(np.ones((2, 2)), 0.0, np.inf), "vmax=inf"),
    (lambda: colorize_scalar(np.ones((2, 2, 3))), "(2, 2, 3); expected a non-empty (H, W) array (one colour map per channel: pass values[..., c])"),
    (lambda: colorize_scalar(np.ones(5)), "shape (5,)"),
    (lambda: colorize_scalar(np.ones((0, 4))), "non-empty"),
    (lambda: colorize_scalar(np.ones((2, 2), complex)), "complex"),
    (lambda: colorize_scalar("a"), "values='a'"),
    (lambda: colorize_depth(np.array([[1.0, -2.0]])), "1 negative value(s) (min -2)"),
    (lambda: colorize_depth(np.ones((2, 2)), near_m=0), "near_m=0"),
    (lambda: colorize_depth(np.ones((2, 2)), near_m=True), "near_m=True"),
    (lambda: colorize_depth(5.0), "shape ()"),
])
def test_colour_maps_refuse_bad_input(call, match):
    refused(call, match=match)


def _img(h, w, value):
    return np.full((h, w, 3), value, np.uint8)


def test_contact_sheet_layout_and_colours():
    ims = [_img(10, 20, 10 * k) for k in range(5)]
    sheet = contact_sheet(ims, ncols=3, thumb_width=40, gap=2)
    # 2 rows of 20-pixel tiles, 3 columns of 40 with 2-pixel gaps
    assert sheet.shape == (20 + 2 + 20, 3 * 40 + 2 * 2, 3)
    assert np.all(sheet[:20, :40] == 0) and np.all(sheet[:20, 42:82] == 10)
    assert np.all(sheet[22:, 42:82] == 40)
    assert np.all(sheet[22:, 84:] == 255)  # the last row is padded with white
    assert np.all(sheet[20:22] == 255)  # the gap


def test_contact_sheet_takes_batches_generators_grey_and_alpha():
    batch = np.stack([_img(10, 20, 30), _img(10, 20, 60)])
    a = contact_sheet(batch, thumb_width=20)
    b = contact_sheet(iter([batch[0], batch[1]]), thumb_width=20)
    grey = contact_sheet([batch[0, ..., 0], batch[1, ..., :1]], thumb_width=20)
    rgba = contact_sheet([np.dstack([im, np.zeros((10, 20), np.uint8)]) for im in batch],
                         thumb_width=20)
    assert a.shape == (10, 20 + 4 + 20, 3)  # ncols capped at the number of images: no blank tiles
    for other in (b, grey, rgba):
        assert np.array_equal(a, other)


def test_contact_sheet_titles_add_a_white_bar():
    sheet = contact_sheet([_img(10, 20, 0)], ["MOR 50 m"], thumb_width=120)  # fits one line
    assert sheet.shape == (22 + 60, 120, 3)
    assert np.any(sheet[:22] < 255) and np.all(sheet[22:] == 0)  # text in the bar, image below


@pytest.mark.parametrize("call, match", [
    (lambda: contact_sheet([]), "no images"),
    (lambda: contact_sheet(np.zeros((4, 4), np.uint8)), "(N, H, W[, C])"),
    (lambda: contact_sheet(5), "images=5"),
    (lambda: contact_sheet([_img(4, 4, 0)], ncols=0), "ncols=0"),
    (lambda: contact_sheet([_img(4, 4, 0)], ncols=2.0), "ncols=2.0"),
    (lambda: contact_sheet([_img(4, 4, 0)], thumb_width=0), "thumb_width=0"),
    (lambda: contact_sheet([_img(4, 4, 0)], gap=-1), "gap=-1"),
    (lambda: contact_sheet([_img(4, 4, 0)], titles="a"), "titles='a'"),
    (lambda: contact_sheet([_img(4, 4, 0)], titles=["a", "b"]), "2 titles for 1 images"),
    (lambda: contact_sheet([_img(4, 4, 0)], titles=[3]), "title 0 is 3"),
    (lambda: contact_sheet([np.zeros((4, 4, 3))]), "image 0 is float64, expected uint8"),
    (lambda: contact_sheet([_img(4, 4, 0), np.zeros((4, 4, 2), np.uint8)]), "image 1 has shape (4, 4, 2)"),
    (lambda: contact_sheet([np.zeros((0, 4, 3), np.uint8)]), "image 0 is empty"),
    (lambda: contact_sheet([None]), "image 0 is None"),
    (lambda: contact_sheet([np.zeros((4000, 1, 3), np.uint8)], thumb_width=320), "up to 32768"),
])
def test_contact_sheet_refuses_bad_input(call, match):
    refused(call, match=match)


def test_a_caption_wider_than_its_tile_is_wrapped_not_cut():
    cap = "path-traced truth, 64 spp (OIDN-denoised, display only)"
    img = np.full((40, 80, 3), 128, np.uint8)
    sheet = contact_sheet([img, img], titles=[cap, "short"], thumb_width=300, ncols=2, gap=4)
    ink = (sheet[:60, :300] < 128).any(axis=2)  # the first tile's caption bar
    assert ink.any() and np.flatnonzero(ink.any(axis=0)).max() < 296  # inside the tile
    rows = np.flatnonzero(ink.any(axis=1))
    assert rows.max() - rows.min() > 16  # on two lines
    assert sheet.shape[0] == 22 + 16 + round(300 * 40 / 80)  # both bars as tall as the longest


def test_colorize_scalar_over_a_range_near_the_float_limits():
    v = np.array([[-1e308, 0.0, 1e308]])
    rgb = colorize_scalar(v, -1e308, 1e308)
    ends = colorize_scalar(np.array([[0.0, 0.5, 1.0]]), 0.0, 1.0)
    assert np.array_equal(rgb, ends)


def test_a_tile_narrower_than_one_character_still_gets_its_caption():
    """The wrap looped forever when one character was wider than the tile."""
    sheet = contact_sheet([np.zeros((20, 20, 3), np.uint8)], titles=["W"], thumb_width=12)
    assert sheet.shape[1] == 12
