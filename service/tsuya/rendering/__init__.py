"""Everything between a resolved scene (`scene.build_scene`) and written files.

- `frame`: the frame step, `frame_inputs(job, scene, angles)`: the camera, the light and
  each layer's placement of one frame; the batch, previews, the key editor and the bench
  all call it;
- `camera`: the camera from the job, the framing and the frame's angles;
- `gpu`: `upload(scene, engine)`, the scene on the GPU (`gl.shade.FrameRenderer`) under
  its render settings (`quality.auto`);
- `batch`: `render_job`, the frame loop, its writer threads and the manifest;
- `live`: single frames on the same step, warm (previews, the key editor);
- `engine`: the one owner of the process's GL context; calls take turns on it.

(Not `render/`: the package would shadow the Python API's `tsuya.render` function.)
"""
