"""Carrying edits through the shot: paint drawn on the reference frame, warped to every frame
with occlusion-aware alpha, composited over the plate.

- paint.py: `load_paint` (RGBA layer, mask, or RGB texture + matte -> premultiplied RGBA)
- warp.py: `warp_forward` (splat along MFT's flow), `warp_stmap` (lookup through an STMap),
  `occlusion_alpha`
- composite.py: `over`, `unpremultiply`; images.py: per-frame EXR / PNG files
- preview.py: `PreviewWriter` (H.264); the flows are read through output.flows.FlowsFolder
- shot.py: `warp_shot(flows_dir, paint, out_dir, plate=None, preview=None, options=WarpOptions())`
"""
