"""The dynamic cube environment map: six faces of Env, rebuilt when the layer changes.

moderngl cannot attach a cube face to a framebuffer, so each face is rendered into a 2D
half-float target, copied into a GL buffer with `read_into` and from there into the face
with `cube.write` (the copy stays on the GPU). Then mipmaps, sampled seamlessly.
"""
from __future__ import annotations

import moderngl

from .programs import Programs


class LayerEnv:
    """One highlight layer's environment textures on the GPU (highlight, background)."""

    def __init__(self, hl_tex: moderngl.Texture, pad: tuple, bg_tex: moderngl.Texture,
                 footprint: tuple[float, float], bg_scale: float):
        self.hl_tex, self.pad, self.bg_tex = hl_tex, pad, bg_tex
        self.footprint = footprint
        self.bg_scale = bg_scale

    def rect(self, position: tuple[float, float]) -> tuple[float, float, float, float]:
        return (position[0], position[1], self.footprint[0], self.footprint[1])

    def release(self):
        self.hl_tex.release()
        self.bg_tex.release()


class CubeBuilder:
    """Renders Env into a cube map per layer; skips layers whose position did not change."""

    def __init__(self, ctx: moderngl.Context, programs: Programs, size: int, layers: int):
        self.ctx = ctx
        self.size = size
        self.prog = programs.get("fullscreen.vert", "cube_face.frag")
        self.vao = ctx.vertex_array(self.prog, [])
        self.face_tex = ctx.texture((size, size), 4, dtype="f2")
        self.fbo = ctx.framebuffer(color_attachments=[self.face_tex])
        self.buffer = ctx.buffer(reserve=size * size * 4 * 2)
        self.cubes = []
        for _ in range(layers):
            cube = ctx.texture_cube((size, size), 4, dtype="f2")
            cube.filter = (moderngl.LINEAR_MIPMAP_LINEAR, moderngl.LINEAR)
            self.cubes.append(cube)
        self._built: list[tuple | None] = [None] * layers
        self.rebuilds = 0

    def update(self, i: int, env: LayerEnv, position: tuple[float, float]) -> bool:
        """Make cube i show `env` at `position`; False if it already did."""
        key = (id(env), float(position[0]), float(position[1]))
        if self._built[i] == key:
            return False
        p = self.prog
        env.hl_tex.use(0)
        env.bg_tex.use(1)
        p["u_hl"] = 0
        p["u_bg"] = 1
        p["u_size"] = float(self.size)
        p["u_rect"] = env.rect(position)
        p["u_pad"] = env.pad
        p["u_bg_scale"] = env.bg_scale
        self.fbo.use()
        self.ctx.viewport = (0, 0, self.size, self.size)
        for face in range(6):
            p["u_face"] = face
            self.vao.render(moderngl.TRIANGLES, vertices=3)
            self.fbo.read_into(self.buffer, components=4, dtype="f2")
            self.cubes[i].write(face, self.buffer)
        self.cubes[i].build_mipmaps()
        self.cubes[i].filter = (moderngl.LINEAR_MIPMAP_LINEAR, moderngl.LINEAR)
        self._built[i] = key
        self.rebuilds += 1
        return True

    def release(self):
        self.ctx.detect_framebuffer(0).use()   # see FrameRenderer.release
        for obj in [self.vao, self.fbo, self.face_tex, self.buffer, *self.cubes]:
            obj.release()
