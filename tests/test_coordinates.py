"""mft_propagate/coordinates.py: the package's one pixel convention, checked against values
worked out by hand from the convention as docs/coordinates.md states it."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from mft_propagate.coordinates import (
    from_normalised,
    normalised_grid,
    outside,
    pixel_grid,
    sample,
    to_normalised,
)


def test_pixel_grid_puts_centres_at_integers_x_first():
    grid = pixel_grid(2, 3)
    assert grid.shape == (2, 2, 3) and grid.dtype == torch.float32
    assert grid[:, 1, 2].tolist() == [2.0, 1.0]  # row 1, column 2 is (x, y) = (2, 1)
    assert grid[0].tolist() == [[0, 1, 2], [0, 1, 2]] and grid[1].tolist() == [[0, 0, 0], [1, 1, 1]]


@pytest.mark.parametrize(
    ("x", "y", "out"),
    [
        (0.0, 0.0, False),
        (7.8, 3.0, False),  # the example: in an 8-pixel-wide frame, 7.8 is inside
        (7.999, 3.999, False),
        (8.0, 0.0, True),
        (-0.01, 2.0, True),
        (3.0, -0.2, True),
        (3.0, 4.0, True),
    ],
)
def test_inside_is_zero_to_size_half_open(x, y, out):
    # an 8 x 4 (W x H) image; numpy and torch give the same answer
    assert bool(outside(np.float32(x), np.float32(y), 8, 4)) is out
    assert bool(outside(torch.tensor(x), torch.tensor(y), 8, 4)) is out


def test_normalised_coordinates_of_both_conventions():
    points = torch.tensor([[0.0, 9.0, -0.5, 9.5], [0.0, 4.0, -0.5, 4.5]])  # a 10 x 5 (W x H) image
    corners = to_normalised(points, 5, 10, align_corners=True)
    assert torch.allclose(corners[:, :2], torch.tensor([[-1.0, 1.0], [-1.0, 1.0]]))  # outer centres at +-1
    edges = to_normalised(points, 5, 10, align_corners=False)
    assert torch.allclose(edges[:, 2:], torch.tensor([[-1.0, 1.0], [-1.0, 1.0]]))  # outer edges at +-1
    assert torch.allclose(edges[:, 0], torch.tensor([-0.9, -0.8]))  # centre 0: -1 + 1/W, -1 + 1/H
    for align in (True, False):
        back = from_normalised(to_normalised(points, 5, 10, align), 5, 10, align)
        assert torch.allclose(back, points, atol=1e-6)


def test_normalised_grid_holds_the_align_corners_false_centres():
    grid = normalised_grid(2, 4)
    assert torch.allclose(grid[0, 0], torch.tensor([-0.75, -0.25, 0.25, 0.75]))
    assert torch.allclose(grid[1, :, 0], torch.tensor([-0.5, 0.5]))


def test_sample_is_bilinear_at_pixel_centres_with_the_padding_asked_for():
    field = torch.tensor([[[0.0, 10.0], [20.0, 30.0]]])  # (1, 2, 2): value 10 x + 20 y
    points = torch.tensor([[0.25, 1.0, 0.5], [0.5, 0.0, 1.5]])  # (2, N)
    # bilinear reproduces the plane inside; at y = 1.5 the zero row beyond the border halves
    # the weight of row 1 (zeros) or repeats it (border)
    assert torch.allclose(sample(field, points, "zeros"), torch.tensor([[12.5, 10.0, 12.5]]))
    assert torch.allclose(sample(field, points, "border"), torch.tensor([[12.5, 10.0, 25.0]]))
    grid = torch.tensor([[[0.5]], [[0.5]]])  # (2, 1, 1): a grid of positions keeps its shape
    assert sample(field, grid).shape == (1, 1, 1) and sample(field, grid).item() == pytest.approx(15.0)
