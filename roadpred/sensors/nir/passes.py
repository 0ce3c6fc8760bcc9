"""The NIR renderer's own GL passes in the pyrender context: labels + depth, attributes, shading.

:class:`GlPasses` owns the GL objects of one :class:`roadpred.sensors.nir.renderer.NirRenderer` (``shading="gl"``):
all meshes (static chunks, then one box per agent) in one vertex and one index buffer, the ground
texture tiles, the per-pixel rays, and per frame

1. the **label pass**: multisampling disabled (each pixel is its centre's surface), back faces
   culled, pyrender's vertex transform, draw order, framebuffer (4x multisample storage, resolved;
   llvmpipe's depth differs in the last bit without it) and depth linearization, so labels and
   depth equal pyrender's ``SEG`` pass bit for bit; class code (R8) and depth (24 bit) are
   resolved into textures that stay on the GPU for pass 3, and read back;
2. the **attribute pass**: 4x multisampled, no culling, the vertex attributes as pyrender's ``FLAT``
   pass writes them, resolved into an RGBA8 texture (not read back);
3. the **shading pass**: one full-screen triangle (scissored to the rows where the label pass hit
   something), :data:`glsl.SHADE` once per pixel (the photometry of the numpy path on the same
   inputs), read back as float32 luminance;
4. the **particle pass** (falling snow and rain, :data:`glsl.PARTICLE_VERTEX`): the particles' start
   offsets sit in static buffers; per frame a vertex shader moves, lights and projects each one, a
   geometry shader depth-tests its streak samples against the label pass's depth, and transform
   feedback hands the visible samples (pixel, luminance) back for numpy to add (nothing is rasterized:
   on llvmpipe a point primitive per sample costs more than the ``bincount``);
5. the **fog pass** (:data:`glsl.FOG_VEIL`): the fog's backscatter veil on the coarse grid.

:meth:`GlPasses.bare_pass` is the benchmark's floor: the same geometry, a constant colour.

The OpenGL context is the pyrender ``OffscreenRenderer``'s (made current before every pass). GL objects
are freed by :meth:`GlPasses.delete`; those of a garbage-collected one are freed the next time any
:class:`GlPasses` of the same context draws.
"""

from __future__ import annotations

import ctypes
import weakref
from dataclasses import dataclass

import numpy as np

from roadpred.sensors.nir import glsl

#: samples per pixel of the multisampled framebuffers (pyrender's)
SAMPLES = 4
#: cell of the smooth ground texture tile [m] and range over which the fine texture fades [m]
#: (the numpy path's values: nir.COARSE_TILE_CELL_M and the 15 m of NirRenderer._texture)
COARSE_TILE_CELL_M = 0.25
TEXTURE_FADE_M = 15.0
#: pixel step of the coarse grid the fog veil is computed on (then upsampled; nir.FOG_GRID_PX)
FOG_GRID_PX = 8
#: attribute of the pyrender OffscreenRenderer holding the GL objects of collected GlPasses (freed on next use)
_ORPHANS = "_roadpred_gl_orphans"


@dataclass(frozen=True)
class MeshRange:
    """One mesh: ``count`` indices from ``first`` in the shared index buffer, its class code (class id + 1),
    and whether pyrender would call it transparent (an alpha below 255: drawn after the opaque ones)."""

    first: int
    count: int
    class_code: int
    transparent: bool


def _compile(gl, vertex: str, fragment: str, geometry: str | None = None, capture: tuple[str, ...] = ()) -> int:
    """Compile and link a program; ``capture``: outputs recorded by transform feedback (interleaved)."""
    from OpenGL.GL import shaders

    stages = [shaders.compileShader(vertex, gl.GL_VERTEX_SHADER)]
    if geometry is not None:
        stages.append(shaders.compileShader(geometry, gl.GL_GEOMETRY_SHADER))
    stages.append(shaders.compileShader(fragment, gl.GL_FRAGMENT_SHADER))
    if not capture:
        return int(shaders.compileProgram(*stages, validate=False))
    program = gl.glCreateProgram()
    for stage in stages:
        gl.glAttachShader(program, stage)
    names = (ctypes.c_char_p * len(capture))(*(n.encode() for n in capture))
    gl.glTransformFeedbackVaryings(program, len(capture), ctypes.cast(names, ctypes.POINTER(ctypes.POINTER(
        ctypes.c_char))), gl.GL_INTERLEAVED_ATTRIBS)
    gl.glLinkProgram(program)
    if gl.glGetProgramiv(program, gl.GL_LINK_STATUS) != gl.GL_TRUE:
        raise RuntimeError(f"GL program link failed: {gl.glGetProgramInfoLog(program)!r}")
    for stage in stages:
        gl.glDeleteShader(stage)
    return int(program)


def _texture(gl, unit: int, internal, fmt, gl_type, width: int, height: int, data=None) -> int:
    """A 2D texture with nearest filtering on texture unit ``unit`` (``data`` None: storage only)."""
    tex = int(gl.glGenTextures(1))
    gl.glActiveTexture(gl.GL_TEXTURE0 + unit)
    gl.glBindTexture(gl.GL_TEXTURE_2D, tex)
    gl.glPixelStorei(gl.GL_UNPACK_ALIGNMENT, 1)
    gl.glTexImage2D(gl.GL_TEXTURE_2D, 0, internal, width, height, 0, fmt, gl_type, data)
    for p in (gl.GL_TEXTURE_MIN_FILTER, gl.GL_TEXTURE_MAG_FILTER):
        gl.glTexParameteri(gl.GL_TEXTURE_2D, p, gl.GL_NEAREST)
    return tex


class _Framebuffer:
    """A framebuffer; ``attachments``: (attachment, GL texture id) or (attachment, renderbuffer format)."""

    def __init__(self, gl, width: int, height: int, textures: dict, formats: dict, samples: int = 1) -> None:
        self.fbo = int(gl.glGenFramebuffers(1))
        gl.glBindFramebuffer(gl.GL_FRAMEBUFFER, self.fbo)
        self.renderbuffers = []
        for attachment, tex in textures.items():
            gl.glFramebufferTexture2D(gl.GL_FRAMEBUFFER, attachment, gl.GL_TEXTURE_2D, tex, 0)
        for attachment, fmt in formats.items():
            rb = int(gl.glGenRenderbuffers(1))
            gl.glBindRenderbuffer(gl.GL_RENDERBUFFER, rb)
            if samples > 1:
                gl.glRenderbufferStorageMultisample(gl.GL_RENDERBUFFER, samples, fmt, width, height)
            else:
                gl.glRenderbufferStorage(gl.GL_RENDERBUFFER, fmt, width, height)
            gl.glFramebufferRenderbuffer(gl.GL_FRAMEBUFFER, attachment, gl.GL_RENDERBUFFER, rb)
            self.renderbuffers.append(rb)
        status = gl.glCheckFramebufferStatus(gl.GL_FRAMEBUFFER)
        if status != gl.GL_FRAMEBUFFER_COMPLETE:
            raise RuntimeError(f"incomplete GL framebuffer (status {status:#x})")


class GlPasses:
    """GL buffers, programs, textures and framebuffers of one NIR scene (see the module docstring).

    Parameters
    ----------
    context : pyrender.OffscreenRenderer
        Its GL context is used (made current before every pass).
    meshes : list of (vertices (N, 3) float [m], faces (M, 3) int, colours (N, 4) uint8, class id)
        Static meshes (world coordinates), then one box per agent (in the box's own frame).
    size : (width, height) [px]
    rays : (3, 3) float
        Columns ``ray_0, ray_u, ray_v``: each pixel's ray in ego axes at unit camera depth is
        ``ray_0 + column * ray_u + row * ray_v`` (rows top down; :func:`~roadpred.sensors.nir.uniforms.pixel_ray_basis`).
    tiles : dict name -> (512, 512) float32
        ``tex_fine``, ``tex_coarse``, ``tex_snow``.
    weather : weather.Weather
        Which weather features the shading program compiles in (:func:`glsl.shade_source`).
    attribute_samples : {4, 1}
        Samples per pixel of the attribute pass: 4 as pyrender (anti-aliased edges), 1 faster
        (aliased edges: a look change, measured by ``benchmarks/perf_nir.py --attribute-samples 1``).
    particles : dict name -> (M, 3) float, optional
        Start offsets in [0, 1) of each kind of falling particle (:func:`~roadpred.sensors.nir.weather.particle_positions`),
        uploaded once; :meth:`particle_pass` draws the first ``n`` of a kind.
    """

    def __init__(self, context, meshes: list, size: tuple[int, int], rays: np.ndarray, tiles: dict,
                 weather, attribute_samples: int = SAMPLES, particles: dict | None = None) -> None:
        from OpenGL import GL as gl

        from roadpred.sensors.nir import weather as nw

        self.gl = gl
        self._context = context
        self.width, self.height = w, h = size
        if not hasattr(context, _ORPHANS):
            setattr(context, _ORPHANS, [])
        self._make_current()
        self._upload_meshes(meshes)
        self.programs = {name: _compile(gl, vertex, fragment) for name, vertex, fragment in (
            ("label", glsl.VERTEX, glsl.LABEL), ("attributes", glsl.VERTEX, glsl.ATTRIBUTES),
            ("bare", glsl.VERTEX, glsl.BARE), ("shade", glsl.FULLSCREEN, glsl.shade_source(
                wet=weather.wetness > 0.0, film=nw.has_film(weather.wetness, weather.rain),
                snow_cover=weather.snow_cover > 0.0, fog=weather.fog_density_per_m > 0.0)))}
        vertex, geometry, fragment = glsl.particle_sources(nw.STREAK_SAMPLES)
        self.programs["particles"] = _compile(gl, vertex, fragment, geometry, glsl.PARTICLE_CAPTURE)
        self.fog_grid = (len(range(FOG_GRID_PX // 2, w, FOG_GRID_PX)), len(range(FOG_GRID_PX // 2, h, FOG_GRID_PX)))
        if weather.fog_density_per_m > 0.0:
            self.programs["fog"] = _compile(gl, glsl.FULLSCREEN, glsl.fog_veil_source())
        self._upload_particles(particles or {})
        self._locations: dict[tuple[int, str], int] = {}
        t = {"depth_tex": _texture(gl, 0, gl.GL_DEPTH_COMPONENT24, gl.GL_DEPTH_COMPONENT, gl.GL_FLOAT, w, h),
             "label_tex": _texture(gl, 1, gl.GL_R8, gl.GL_RED, gl.GL_UNSIGNED_BYTE, w, h),
             "attrib_tex": _texture(gl, 2, gl.GL_RGBA8, gl.GL_RGBA, gl.GL_UNSIGNED_BYTE, w, h)}
        for unit, name in enumerate(("tex_fine", "tex_coarse", "tex_snow"), start=3):
            tile = np.ascontiguousarray(tiles[name], np.float32)
            t[name] = _texture(gl, unit, gl.GL_R32F, gl.GL_RED, gl.GL_FLOAT, tile.shape[1], tile.shape[0], tile)
        self.textures = t
        c0, depth = gl.GL_COLOR_ATTACHMENT0, gl.GL_DEPTH_ATTACHMENT
        self.label_fb = _Framebuffer(gl, w, h, {c0: t["label_tex"], depth: t["depth_tex"]}, {})
        self.label_ms_fb = _Framebuffer(gl, w, h, {}, {c0: gl.GL_R8, depth: gl.GL_DEPTH_COMPONENT24}, SAMPLES)
        self.attrib_fb = _Framebuffer(gl, w, h, {c0: t["attrib_tex"]}, {} if attribute_samples > 1 else {
            depth: gl.GL_DEPTH_COMPONENT24})
        self.attrib_ms_fb = self.attrib_fb if attribute_samples == 1 else _Framebuffer(
            gl, w, h, {}, {c0: gl.GL_RGBA8, depth: gl.GL_DEPTH_COMPONENT24}, attribute_samples)
        self.shade_fb = _Framebuffer(gl, w, h, {}, {c0: gl.GL_R32F})
        self.fog_fb = _Framebuffer(gl, *self.fog_grid, {}, {c0: gl.GL_R32F})
        gl.glBindFramebuffer(gl.GL_FRAMEBUFFER, 0)
        self.set_uniforms("shade", {name: unit for unit, name in enumerate(t)})
        self.set_uniforms("shade", {"ray_0": rays[:, 0], "ray_u": rays[:, 1], "ray_v": rays[:, 2], "rows": float(h)})
        if "fog" in self.programs:
            self.set_uniforms("fog", {"depth_tex": 0, "ray_0": rays[:, 0], "ray_u": rays[:, 1], "ray_v": rays[:, 2],
                                      "rows": float(h), "grid_step": FOG_GRID_PX, "grid_rows": float(self.fog_grid[1]),
                                      "veil_k": (16.0, 0.3, nw.FOG_SKY_RANGE_M, nw.FOG_BACKSCATTER_PER_SR)})
        fbs = tuple({id(f): f for f in (self.label_fb, self.label_ms_fb, self.attrib_ms_fb, self.attrib_fb,
                                        self.shade_fb, self.fog_fb)}.values())
        self.set_uniforms("particles", {"depth_tex": 0, "size": (float(w), float(h))})
        self._resources = {"programs": list(self.programs.values()),
                           "buffers": [self.vbo, self.cbo, self.ibo, self._capture,
                                       *(b for b, _, _ in self._particles.values())], "queries": [self._query],
                           "vaos": [self.vao, *(a for _, a, _ in self._particles.values())], "textures": list(t.values()), "framebuffers": [f.fbo for f in fbs],
                           "renderbuffers": [b for f in fbs for b in f.renderbuffers]}
        self._finalizer = weakref.finalize(self, getattr(context, _ORPHANS).append, self._resources)

    def _upload_meshes(self, meshes: list) -> None:
        gl = self.gl
        self.ranges: list[MeshRange] = []
        indices, base, first = [], 0, 0
        for v, f, c, class_id in meshes:
            indices.append(np.asarray(f, np.uint32).ravel() + np.uint32(base))
            self.ranges.append(MeshRange(first, len(indices[-1]), int(class_id) + 1,
                                         bool((np.asarray(c)[:, 3] < 255).any())))
            base += len(v)
            first += len(indices[-1])
        vertices = np.concatenate([np.asarray(m[0], np.float32) for m in meshes] or [np.zeros((0, 3), np.float32)])
        colours = np.concatenate([np.asarray(m[2], np.uint8) for m in meshes] or [np.zeros((0, 4), np.uint8)])
        self.vao = int(gl.glGenVertexArrays(1))
        gl.glBindVertexArray(self.vao)
        self.vbo, self.cbo, self.ibo = (int(b) for b in gl.glGenBuffers(3))
        for loc, buf, data, size, gl_type, norm in ((0, self.vbo, vertices, 3, gl.GL_FLOAT, gl.GL_FALSE),
                                                     (1, self.cbo, colours, 4, gl.GL_UNSIGNED_BYTE, gl.GL_TRUE)):
            gl.glBindBuffer(gl.GL_ARRAY_BUFFER, buf)
            gl.glBufferData(gl.GL_ARRAY_BUFFER, np.ascontiguousarray(data), gl.GL_STATIC_DRAW)
            gl.glEnableVertexAttribArray(loc)
            gl.glVertexAttribPointer(loc, size, gl_type, norm, 0, ctypes.c_void_p(0))
        gl.glBindBuffer(gl.GL_ELEMENT_ARRAY_BUFFER, self.ibo)
        gl.glBufferData(gl.GL_ELEMENT_ARRAY_BUFFER, np.concatenate(indices or [np.zeros(0, np.uint32)]),
                        gl.GL_STATIC_DRAW)
        gl.glBindVertexArray(0)

    def _upload_particles(self, particles: dict) -> None:
        """One static buffer and vertex array per particle kind: (M, 3) float32 start offsets at location 0;
        the capture buffer of :meth:`particle_pass`, large enough for every streak sample."""
        from roadpred.sensors.nir import weather as nw

        gl = self.gl
        self._particles: dict[str, tuple[int, int, int]] = {}  # name -> (buffer, vertex array, count)
        most = max((len(b) for b in particles.values()), default=0) * nw.STREAK_SAMPLES
        self._capture = int(gl.glGenBuffers(1))  # (sample_index, sample_value) float32 of every streak sample
        gl.glBindBuffer(gl.GL_TRANSFORM_FEEDBACK_BUFFER, self._capture)
        gl.glBufferData(gl.GL_TRANSFORM_FEEDBACK_BUFFER, max(most, 1) * 8, None, gl.GL_STREAM_READ)
        gl.glBindBuffer(gl.GL_TRANSFORM_FEEDBACK_BUFFER, 0)
        self._query = int(np.ravel(gl.glGenQueries(1))[0])
        for name, base in particles.items():
            data = np.ascontiguousarray(base, np.float32).reshape(-1, 3)
            vao, vbo = int(gl.glGenVertexArrays(1)), int(gl.glGenBuffers(1))
            gl.glBindVertexArray(vao)
            gl.glBindBuffer(gl.GL_ARRAY_BUFFER, vbo)
            gl.glBufferData(gl.GL_ARRAY_BUFFER, data, gl.GL_STATIC_DRAW)
            gl.glEnableVertexAttribArray(0)
            gl.glVertexAttribPointer(0, 3, gl.GL_FLOAT, gl.GL_FALSE, 0, ctypes.c_void_p(0))
            gl.glBindVertexArray(0)
            self._particles[name] = (vbo, vao, len(data))

    # ------------------------------------------------------------------------------------ helpers
    def _free(self, res: dict) -> None:
        gl = self.gl
        for program in res["programs"]:
            gl.glDeleteProgram(program)
        gl.glDeleteBuffers(len(res["buffers"]), res["buffers"])
        gl.glDeleteQueries(len(res["queries"]), res["queries"])
        gl.glDeleteVertexArrays(len(res["vaos"]), res["vaos"])
        gl.glDeleteTextures(res["textures"])
        gl.glDeleteFramebuffers(len(res["framebuffers"]), res["framebuffers"])
        if res["renderbuffers"]:
            gl.glDeleteRenderbuffers(len(res["renderbuffers"]), res["renderbuffers"])

    def _make_current(self) -> None:
        self._context._platform.make_current()
        orphans = getattr(self._context, _ORPHANS)
        while orphans:
            self._free(orphans.pop())

    def delete(self) -> None:
        """Free this scene's GL objects (a no-op once done or when the context is gone)."""
        if not self._finalizer.alive:
            return
        self._finalizer.detach()
        if getattr(self._context, "_platform", None) is not None:
            self._make_current()
            self._free(self._resources)

    def _loc(self, program: int, name: str) -> int:
        key = (program, name)
        if key not in self._locations:
            self._locations[key] = self.gl.glGetUniformLocation(program, name)
        return self._locations[key]

    def set_uniforms(self, program_name: str, values: dict) -> None:
        """Set uniforms of a program: ints, floats, (n,) float arrays (2 and 3: vectors), (n, 3) vec3 arrays
        (n != 3), (3, 3) and (4, 4) matrices."""
        gl = self.gl
        program = self.programs[program_name]
        gl.glUseProgram(program)
        for name, value in values.items():
            loc = self._loc(program, name)
            if loc < 0:
                continue
            if isinstance(value, bool | int | np.integer):
                gl.glUniform1i(loc, int(value))
                continue
            a = np.ascontiguousarray(value, np.float32)
            if a.ndim == 0:
                gl.glUniform1f(loc, float(a))
            elif a.ndim == 1 and len(a) in (2, 3):
                (gl.glUniform2fv if len(a) == 2 else gl.glUniform3fv)(loc, 1, a)
            elif a.ndim == 1:
                gl.glUniform1fv(loc, len(a), a)
            elif a.shape == (4, 4):
                gl.glUniformMatrix4fv(loc, 1, gl.GL_TRUE, a)
            elif a.shape == (3, 3):
                gl.glUniformMatrix3fv(loc, 1, gl.GL_TRUE, a)
            else:  # (n, 3) vec3 array
                gl.glUniform3fv(loc, len(a), a)

    # ------------------------------------------------------------------------------------ passes
    def _geometry(self, program_name: str, fb: _Framebuffer, items: list, matrices: dict, multisample: bool,
                  cull: bool, clear: tuple, seg: bool, rows: tuple[int, int] | None = None) -> None:
        """Draw ``items`` (mesh index, model pose (4, 4)) into ``fb`` with a geometry program (only image rows
        ``rows[0] <= row < rows[1]`` if given)."""
        gl = self.gl
        if rows is not None:
            gl.glEnable(gl.GL_SCISSOR_TEST)  # GL rows are bottom up
            gl.glScissor(0, self.height - rows[1], self.width, max(rows[1] - rows[0], 0))
        gl.glBindFramebuffer(gl.GL_DRAW_FRAMEBUFFER, fb.fbo)
        gl.glViewport(0, 0, self.width, self.height)
        gl.glEnable(gl.GL_DEPTH_TEST)
        gl.glDepthMask(gl.GL_TRUE)
        gl.glDepthFunc(gl.GL_LESS)
        gl.glDepthRange(0.0, 1.0)
        gl.glDisable(gl.GL_BLEND)
        gl.glPolygonMode(gl.GL_FRONT_AND_BACK, gl.GL_FILL)
        (gl.glEnable if multisample else gl.glDisable)(gl.GL_MULTISAMPLE)
        if cull:
            gl.glEnable(gl.GL_CULL_FACE)
            gl.glCullFace(gl.GL_BACK)
        else:
            gl.glDisable(gl.GL_CULL_FACE)
        gl.glClearColor(*clear)
        gl.glClear(gl.GL_COLOR_BUFFER_BIT | gl.GL_DEPTH_BUFFER_BIT)
        self.set_uniforms(program_name, matrices)
        program = self.programs[program_name]
        loc_m, loc_colour = self._loc(program, "M"), self._loc(program, "color")
        for i in range(4):  # inst_m: a constant identity attribute
            gl.glVertexAttrib4f(2 + i, *(1.0 if j == i else 0.0 for j in range(4)))
        gl.glBindVertexArray(self.vao)
        last_pose = None
        for i, pose in items:
            r = self.ranges[i]
            if pose is not last_pose:
                gl.glUniformMatrix4fv(loc_m, 1, gl.GL_TRUE, np.ascontiguousarray(pose, np.float32))
                last_pose = pose
            if seg:
                gl.glUniform3f(loc_colour, r.class_code / 255.0, 0.0, 0.0)
            gl.glDrawElements(gl.GL_TRIANGLES, r.count, gl.GL_UNSIGNED_INT, ctypes.c_void_p(4 * r.first))
        gl.glBindVertexArray(0)
        gl.glDisable(gl.GL_SCISSOR_TEST)

    def _read(self, fb: int, fmt, dtype, gl_type) -> np.ndarray:
        """(H, W) image of ``fb``'s colour attachment 0 (or depth), image rows top down (a view)."""
        gl = self.gl
        gl.glBindFramebuffer(gl.GL_READ_FRAMEBUFFER, fb)
        gl.glPixelStorei(gl.GL_PACK_ALIGNMENT, 1)
        buf = gl.glReadPixels(0, 0, self.width, self.height, fmt, gl_type)
        return np.frombuffer(buf, dtype=dtype).reshape(self.height, self.width)[::-1]

    def label_pass(self, items: list, matrices: dict, znear: float, zfar: float) -> tuple[np.ndarray, np.ndarray]:
        """Class code (H, W) uint8 (0 = nothing drawn) and depth (H, W) float32 [m] (0 = nothing hit).

        ``items`` (mesh index, pose) in pyrender's draw order; ``matrices``: ``V``, ``P`` (4, 4).
        """
        gl = self.gl
        self._make_current()
        self._geometry("label", self.label_ms_fb, items, matrices, False, True, (0.0, 0.0, 0.0, 1.0), True)
        gl.glBindFramebuffer(gl.GL_READ_FRAMEBUFFER, self.label_ms_fb.fbo)
        gl.glBindFramebuffer(gl.GL_DRAW_FRAMEBUFFER, self.label_fb.fbo)
        w, h = self.width, self.height
        gl.glBlitFramebuffer(0, 0, w, h, 0, 0, w, h, gl.GL_COLOR_BUFFER_BIT, gl.GL_LINEAR)
        gl.glBlitFramebuffer(0, 0, w, h, 0, 0, w, h, gl.GL_DEPTH_BUFFER_BIT, gl.GL_NEAREST)
        code = np.ascontiguousarray(self._read(self.label_fb.fbo, gl.GL_RED, np.uint8, gl.GL_UNSIGNED_BYTE))
        z = self._read(self.label_fb.fbo, gl.GL_DEPTH_COMPONENT, np.float32, gl.GL_FLOAT)
        # pyrender's linearization (Renderer._read_main_framebuffer): elementwise the same float32 operations
        far = z == 1.0
        depth = 2.0 * z  # in place: (2 zn zf) / (zf + zn - (2 z - 1) (zf - zn)), operation by operation
        depth -= 1.0
        depth *= zfar - znear
        np.subtract(zfar + znear, depth, out=depth)
        np.divide(2.0 * znear * zfar, depth, out=depth)
        depth[far] = 0.0
        return code, depth

    def attribute_pass(self, items: list, matrices: dict, rows: tuple[int, int]) -> None:
        """Draw the multisampled attribute pass of image rows ``rows[0] <= row < rows[1]`` (those where the label
        pass hit something; ``items`` in any order, best front to back) and resolve it into the attribute
        texture (stays on the GPU; waits for the GL to finish, so it can be timed)."""
        gl = self.gl
        self._make_current()
        self._geometry("attributes", self.attrib_ms_fb, items, matrices, True, False, (0.0, 0.0, 0.0, 0.0), False,
                       rows)
        if self.attrib_ms_fb is not self.attrib_fb:
            gl.glBindFramebuffer(gl.GL_READ_FRAMEBUFFER, self.attrib_ms_fb.fbo)
            gl.glBindFramebuffer(gl.GL_DRAW_FRAMEBUFFER, self.attrib_fb.fbo)
            w, y0, y1 = self.width, self.height - rows[1], self.height - rows[0]
            gl.glBlitFramebuffer(0, y0, w, y1, 0, y0, w, y1, gl.GL_COLOR_BUFFER_BIT, gl.GL_LINEAR)
        gl.glFinish()

    def shading_pass(self, uniforms: dict, rows: tuple[int, int]) -> None:
        """Shade the luminance [cd m^-2] after :meth:`label_pass` and :meth:`attribute_pass` of a frame into the
        shading target (read back by :meth:`read_radiance`; waits for the GL to finish, so it can be timed).

        Shades image rows ``rows[0] <= row < rows[1]`` (the rest, where nothing was hit, is 0);
        ``uniforms`` of :data:`glsl.SHADE` (:func:`~roadpred.sensors.nir.uniforms.radiance_uniforms`).
        """
        gl = self.gl
        self._make_current()
        w, h = self.width, self.height
        gl.glBindFramebuffer(gl.GL_DRAW_FRAMEBUFFER, self.shade_fb.fbo)
        gl.glClearColor(0.0, 0.0, 0.0, 0.0)
        gl.glClear(gl.GL_COLOR_BUFFER_BIT)
        gl.glEnable(gl.GL_SCISSOR_TEST)  # GL rows are bottom up
        gl.glScissor(0, h - rows[1], w, max(rows[1] - rows[0], 0))
        gl.glDisable(gl.GL_DEPTH_TEST)
        gl.glDisable(gl.GL_CULL_FACE)
        gl.glDisable(gl.GL_MULTISAMPLE)
        for unit, tex in enumerate(self.textures.values()):
            gl.glActiveTexture(gl.GL_TEXTURE0 + unit)
            gl.glBindTexture(gl.GL_TEXTURE_2D, tex)
        self.set_uniforms("shade", uniforms)
        gl.glBindVertexArray(self.vao)
        gl.glDrawArrays(gl.GL_TRIANGLES, 0, 3)
        gl.glBindVertexArray(0)
        gl.glDisable(gl.GL_SCISSOR_TEST)
        gl.glFinish()

    def particle_pass(self, draws: list[tuple[str, int, dict]]) -> list[tuple[np.ndarray, np.ndarray]]:
        """The visible streak samples of falling particles after :meth:`label_pass` (its depth hides them).

        ``draws``: (kind name, number of its particles, uniforms of :data:`glsl.PARTICLE_VERTEX`
        and :data:`glsl.PARTICLE_GEOMETRY`, :func:`~roadpred.sensors.nir.uniforms.particle_uniforms`). Returns per draw the samples
        in :func:`~roadpred.sensors.nir.weather.add_particles` order: flat pixel index (K,) int64 (``row * W + column``) and
        luminance (K,) float32 [cd m^-2] (captured by transform feedback; nothing is rasterized).
        """
        gl = self.gl
        self._make_current()
        gl.glBindFramebuffer(gl.GL_DRAW_FRAMEBUFFER, self.shade_fb.fbo)  # a complete one (none is drawn to)
        gl.glEnable(gl.GL_RASTERIZER_DISCARD)
        gl.glActiveTexture(gl.GL_TEXTURE0)
        gl.glBindTexture(gl.GL_TEXTURE_2D, self.textures["depth_tex"])
        gl.glBindBufferBase(gl.GL_TRANSFORM_FEEDBACK_BUFFER, 0, self._capture)
        out = []
        for name, count, uniforms in draws:
            _, vao, size = self._particles[name]
            self.set_uniforms("particles", uniforms)
            gl.glBindVertexArray(vao)
            gl.glBeginQuery(gl.GL_TRANSFORM_FEEDBACK_PRIMITIVES_WRITTEN, self._query)
            gl.glBeginTransformFeedback(gl.GL_POINTS)
            gl.glDrawArrays(gl.GL_POINTS, 0, min(int(count), size))
            gl.glEndTransformFeedback()
            gl.glEndQuery(gl.GL_TRANSFORM_FEEDBACK_PRIMITIVES_WRITTEN)
            written = int(gl.glGetQueryObjectuiv(self._query, gl.GL_QUERY_RESULT))
            data = np.empty((written, 2), np.float32)
            if written:
                gl.glGetBufferSubData(gl.GL_TRANSFORM_FEEDBACK_BUFFER, 0, data.nbytes, data.ctypes.data_as(ctypes.c_void_p))
            out.append((data[:, 0].astype(np.int64), np.ascontiguousarray(data[:, 1])))
        gl.glBindVertexArray(0)
        gl.glBindBufferBase(gl.GL_TRANSFORM_FEEDBACK_BUFFER, 0, 0)
        gl.glDisable(gl.GL_RASTERIZER_DISCARD)
        return out

    def fog_pass(self, uniforms: dict) -> np.ndarray:
        """The fog veil [cd m^-2] on the coarse grid, (H', W') float32 (:data:`glsl.FOG_VEIL`), after
        :meth:`label_pass`; ``uniforms``: those of the shading pass (:func:`~roadpred.sensors.nir.uniforms.radiance_uniforms`)."""
        gl = self.gl
        self._make_current()
        gw, gh = self.fog_grid
        gl.glBindFramebuffer(gl.GL_DRAW_FRAMEBUFFER, self.fog_fb.fbo)
        gl.glViewport(0, 0, gw, gh)
        gl.glDisable(gl.GL_SCISSOR_TEST)
        gl.glDisable(gl.GL_DEPTH_TEST)
        gl.glDisable(gl.GL_CULL_FACE)
        gl.glDisable(gl.GL_BLEND)
        gl.glActiveTexture(gl.GL_TEXTURE0)
        gl.glBindTexture(gl.GL_TEXTURE_2D, self.textures["depth_tex"])
        self.set_uniforms("fog", uniforms)
        gl.glBindVertexArray(self.vao)
        gl.glDrawArrays(gl.GL_TRIANGLES, 0, 3)
        gl.glBindVertexArray(0)
        gl.glViewport(0, 0, self.width, self.height)
        gl.glBindFramebuffer(gl.GL_READ_FRAMEBUFFER, self.fog_fb.fbo)
        gl.glPixelStorei(gl.GL_PACK_ALIGNMENT, 1)
        buf = gl.glReadPixels(0, 0, gw, gh, gl.GL_RED, gl.GL_FLOAT)
        return np.ascontiguousarray(np.frombuffer(buf, np.float32).reshape(gh, gw)[::-1])

    def read_radiance(self) -> np.ndarray:
        """Luminance (H, W) float32 [cd m^-2] of the last :meth:`shading_pass` (and :meth:`particle_pass`)."""
        gl = self.gl
        self._make_current()
        radiance = np.ascontiguousarray(self._read(self.shade_fb.fbo, gl.GL_RED, np.float32, gl.GL_FLOAT))
        gl.glBindFramebuffer(gl.GL_FRAMEBUFFER, 0)
        return radiance

    def attributes(self) -> np.ndarray:
        """(H, W, 4) uint8: the resolved attribute image of the last :meth:`attribute_pass` (diagnostics)."""
        gl = self.gl
        self._make_current()
        gl.glBindFramebuffer(gl.GL_READ_FRAMEBUFFER, self.attrib_fb.fbo)
        gl.glPixelStorei(gl.GL_PACK_ALIGNMENT, 1)
        buf = gl.glReadPixels(0, 0, self.width, self.height, gl.GL_RGBA, gl.GL_UNSIGNED_BYTE)
        return np.ascontiguousarray(np.frombuffer(buf, np.uint8).reshape(self.height, self.width, 4)[::-1])

    def bare_pass(self, items: list, matrices: dict) -> np.ndarray:
        """The floor: the same geometry, no multisampling, a constant colour; returns the (H, W) uint8 image."""
        gl = self.gl
        self._make_current()
        self._geometry("bare", self.label_fb, items, matrices, False, True, (0.0, 0.0, 0.0, 1.0), False)
        return np.ascontiguousarray(self._read(self.label_fb.fbo, gl.GL_RED, np.uint8, gl.GL_UNSIGNED_BYTE))

