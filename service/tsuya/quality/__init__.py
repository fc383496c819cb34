"""Error model and automatic settings: how far the GL output may stray from the float64
reference for a scene and a choice of env mode, cube face size and supersampling, and the
cheapest choice within a tolerance.

- `sharpness`: a texture's detail at every scale, measured from the texture (cached);
- `model`: the predicted error from that detail and the scene's footprints;
- `inputs`: the model's inputs from a job (textures, mesh curvature, frames, cameras);
- `cel`: the cel terminator's share of the error;
- `choose`: the candidates, their cost, the pick;
- `auto`: a resolved scene's render settings: the model read off the scene over the frame
  step's frames, and the pick.
"""
