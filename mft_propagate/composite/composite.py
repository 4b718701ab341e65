"""Alpha arithmetic: the edit over the plate, and the straight/premultiplied conversions."""
from __future__ import annotations

import torch

# Below this alpha a premultiplied colour carries no recoverable straight colour.
_ALPHA_EPS = 1e-6


def over(edit: torch.Tensor, plate: torch.Tensor) -> torch.Tensor:
    """The edit composited over the plate.

    edit: (4, H, W) float32 premultiplied RGBA; plate: (3, H, W) float32 RGB in the same
    encoding and range as the edit's colour. Returns (3, H, W) float32:
    rgb = edit.rgb + plate * (1 - edit.a). Where the edit's alpha is 0 the plate is untouched.
    """
    if edit.shape[1:] != plate.shape[1:]:
        raise ValueError(f"edit {tuple(edit.shape)} and plate {tuple(plate.shape)} differ in size")
    return edit[:3] + plate * (1.0 - edit[3:4])


def unpremultiply(rgba: torch.Tensor) -> torch.Tensor:
    """(4, H, W) premultiplied -> (4, H, W) straight RGBA; colour 0 where alpha is 0."""
    alpha = rgba[3:4]
    colour = torch.where(alpha > _ALPHA_EPS, rgba[:3] / alpha.clamp_min(_ALPHA_EPS), torch.zeros_like(rgba[:3]))
    return torch.cat([colour, alpha])

