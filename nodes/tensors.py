"""ComfyUI's data types <-> the library's.

ComfyUI: IMAGE is a float32 tensor (B, H, W, C) in [0, 1], C = 3 (RGB); MASK is (B, H, W) in
[0, 1]. The library: paint is (4, H, W) premultiplied RGBA (frames: source.ImageBatchSource).
"""
from __future__ import annotations

import torch

from mft_propagate.errors import UsageError


def pick_reference(batch: torch.Tensor, reference: int, n_frames: int, what: str) -> torch.Tensor:
    """The entry of an IMAGE / MASK batch drawn on the reference frame: the only one of a
    batch of 1, or entry `reference` of a batch covering the whole shot."""
    if batch.shape[0] == 1:
        return batch[0]
    if batch.shape[0] == n_frames:
        return batch[reference]
    raise UsageError(
        f"the {what} batch has {batch.shape[0]} entries but the flows cover {n_frames} frames; "
        f"give one {what} drawn on the reference frame, or one per frame."
    )


def paint_from_comfy(image: torch.Tensor | None, mask: torch.Tensor | None, size: tuple[int, int]) -> torch.Tensor:
    """(4, H, W) premultiplied RGBA from one IMAGE entry (H, W, C) and/or one MASK entry (H, W).

    image alone: its colour, opaque (or with its 4th channel as straight alpha); mask alone:
    white with that alpha; both: the colour with the mask as its straight alpha. size is the flows' (H, W), which both must match.
    """
    height, width = size
    for what, value in (("image", image), ("mask", mask)):
        if value is not None and tuple(value.shape[:2]) != (height, width):
            raise UsageError(
                f"the {what} is {value.shape[1]}x{value.shape[0]} but the flows are {width}x{height}; "
                f"resize the {what} to the shot's size."
            )
    if image is None and mask is None:
        raise UsageError("the warp node needs an image, a mask, or both; connect at least one.")
    if mask is not None:
        alpha = mask.float()
    elif image.shape[-1] == 4:
        alpha = image[..., 3].float()
    else:
        alpha = torch.ones(height, width)
    if image is None:
        colour = torch.ones(3, height, width)
    else:
        colour = (image[..., :3] if image.shape[-1] >= 3 else image[..., :1].expand(height, width, 3)).float().permute(2, 0, 1)
    return torch.cat([colour * alpha, alpha.unsqueeze(0)]).clamp(0.0, 1.0)
