"""Headless multi-view rendering with ModernGL on EGL (Mesa llvmpipe on CPU, any GPU driver).

Per view: depth, camera-space normals, triangle id and barycentrics (geometry buffers for the
correspondence network and the unprojection), and a simple shaded RGB image for previews.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import OptionsError, RendererUnavailableError
from ..mesh import check_arrays
from .cameras import Cameras

_GEO_VS = """
#version 330
uniform mat4 mv;
uniform mat4 proj;
in vec3 in_pos;
out vec3 v_cam;
void main() {
    vec4 c = mv * vec4(in_pos, 1.0);
    v_cam = c.xyz;
    gl_Position = proj * c;
}
"""

# Flat normals from the triangle itself, so inconsistent winding (robots, scans) and
# duplicate two-sided sheets still give a normal that faces the viewer.
_GEO_GS = """
#version 330
layout(triangles) in;
layout(triangle_strip, max_vertices = 3) out;
uniform bool ortho;
in vec3 v_cam[];
out vec3 g_cam;
out vec3 g_bary;
flat out vec3 g_nrm;
flat out int g_prim;
void main() {
    vec3 n = cross(v_cam[1] - v_cam[0], v_cam[2] - v_cam[0]);
    float l = length(n);
    n = l > 0.0 ? n / l : vec3(0.0, 0.0, 1.0);
    vec3 to_eye = ortho ? vec3(0.0, 0.0, 1.0) : -(v_cam[0] + v_cam[1] + v_cam[2]) / 3.0;
    if (dot(n, to_eye) < 0.0) n = -n;
    for (int k = 0; k < 3; ++k) {
        gl_Position = gl_in[k].gl_Position;
        g_cam = v_cam[k];
        g_bary = vec3(k == 0, k == 1, k == 2);
        g_nrm = n;
        g_prim = gl_PrimitiveIDIn;
        EmitVertex();
    }
    EndPrimitive();
}
"""

_GEO_FS = """
#version 330
in vec3 g_cam;
in vec3 g_bary;
flat in vec3 g_nrm;
flat in int g_prim;
layout(location = 0) out vec4 o_nd;
layout(location = 1) out vec4 o_bary;
layout(location = 2) out int o_id;
void main() {
    o_nd = vec4(g_nrm, -g_cam.z);
    o_bary = vec4(g_bary, 1.0);
    o_id = g_prim + 1;
}
"""

_SHADE_VS = """
#version 330
uniform mat4 mv;
uniform mat4 proj;
in vec3 in_pos;
in vec3 in_rgb;
out vec3 v_cam;
out vec3 v_rgb;
void main() {
    vec4 c = mv * vec4(in_pos, 1.0);
    v_cam = c.xyz;
    v_rgb = in_rgb;
    gl_Position = proj * c;
}
"""

_SHADE_GS = """
#version 330
layout(triangles) in;
layout(triangle_strip, max_vertices = 3) out;
uniform bool ortho;
in vec3 v_cam[];
in vec3 v_rgb[];
out vec3 g_rgb;
flat out vec3 g_nrm;
void main() {
    vec3 n = normalize(cross(v_cam[1] - v_cam[0], v_cam[2] - v_cam[0]) + vec3(0.0, 0.0, 1e-12));
    vec3 to_eye = ortho ? vec3(0.0, 0.0, 1.0) : -(v_cam[0] + v_cam[1] + v_cam[2]) / 3.0;
    if (dot(n, to_eye) < 0.0) n = -n;
    for (int k = 0; k < 3; ++k) {
        gl_Position = gl_in[k].gl_Position;
        g_rgb = v_rgb[k];
        g_nrm = n;
        EmitVertex();
    }
    EndPrimitive();
}
"""

_SHADE_FS = """
#version 330
in vec3 g_rgb;
flat in vec3 g_nrm;
out vec4 o_rgb;
void main() {
    // headlight from the upper left plus ambient: readable shapes without a scene setup
    vec3 l = normalize(vec3(-0.35, 0.45, 1.0));
    float lam = 0.3 + 0.7 * max(dot(g_nrm, l), 0.0);
    o_rgb = vec4(g_rgb * lam, 1.0);
}
"""


@dataclass
class GeometryRender:
    """Geometry buffers of n views, image row 0 at the top.

    depth:   (n,H,W) f32 metres along the viewing axis, 0 on background.
    normals: (n,H,W,3) f32 unit camera-space flat normals facing the camera, 0 on background.
    tri_id:  (n,H,W) i32 face index, -1 on background.
    bary:    (n,H,W,3) f32 perspective-correct barycentrics of the pixel centre, 0 on background.
    """

    depth: np.ndarray
    normals: np.ndarray
    tri_id: np.ndarray
    bary: np.ndarray

    @property
    def mask(self) -> np.ndarray:
        """(n,H,W) bool foreground."""
        return self.tri_id >= 0


def _size_hw(size) -> tuple[int, int]:
    if np.isscalar(size):
        h = w = int(size)
    else:
        h, w = (int(s) for s in size)
    if h < 1 or w < 1 or h > 8192 or w > 8192:
        raise OptionsError(f"render size must be 1..8192 pixels per side, got {size!r}")
    return h, w


def _check_mesh(vertices, faces, what="mesh") -> tuple[np.ndarray, np.ndarray]:
    v, f = check_arrays(vertices, faces, what)
    return v.astype(np.float32), f.astype(np.int32)


def _gl_mat(m: np.ndarray) -> bytes:
    # GL uniforms are column-major
    return np.ascontiguousarray(m.T, dtype="f4").tobytes()


class Renderer:
    """One EGL context and its programs; reuse it for many renders (context creation ~50 ms).

    Raises RendererUnavailableError (naming the Debian packages) when EGL cannot start.
    """

    def __init__(self):
        try:
            import moderngl
        except ImportError as e:  # pragma: no cover - moderngl is a hard runtime dependency
            raise RendererUnavailableError(f"the moderngl package is not installed ({e})") from e
        self._mgl = moderngl
        try:
            self.ctx = moderngl.create_standalone_context(backend="egl")
        except Exception as e:  # glcontext raises a bare Exception naming the missing library
            raise RendererUnavailableError(str(e)) from e
        self._geo = self.ctx.program(vertex_shader=_GEO_VS, geometry_shader=_GEO_GS,
                                     fragment_shader=_GEO_FS)
        self._shade = self.ctx.program(vertex_shader=_SHADE_VS, geometry_shader=_SHADE_GS,
                                       fragment_shader=_SHADE_FS)
        self._fbos: dict = {}

    def release(self) -> None:
        for fbo, atts in self._fbos.values():
            fbo.release()
            for a in atts:
                a.release()
        self._fbos.clear()
        self.ctx.release()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()

    def _fbo(self, kind: str, h: int, w: int):
        key = (kind, h, w)
        if key not in self._fbos:
            ctx = self.ctx
            if kind == "geo":
                atts = [ctx.renderbuffer((w, h), components=4, dtype="f4"),
                        ctx.renderbuffer((w, h), components=4, dtype="f4"),
                        ctx.renderbuffer((w, h), components=1, dtype="i4")]
            else:
                atts = [ctx.renderbuffer((w, h), components=4, dtype="f1")]
            depth = ctx.depth_renderbuffer((w, h))
            fbo = ctx.framebuffer(color_attachments=atts, depth_attachment=depth)
            self._fbos[key] = (fbo, atts + [depth])
        return self._fbos[key][0]

    def render(self, vertices: np.ndarray, faces: np.ndarray, cams: Cameras, size) -> GeometryRender:
        """Geometry buffers of one mesh in every view of ``cams``.

        vertices (N,3) metres, faces (F,3) int; size: int (square) or (H, W).
        """
        v, f = _check_mesh(vertices, faces)
        h, w = _size_hw(size)
        n = len(cams)
        ctx = self.ctx
        vbo = ctx.buffer(v.tobytes())
        ibo = ctx.buffer(f.tobytes())
        vao = ctx.vertex_array(self._geo, [(vbo, "3f", "in_pos")], index_buffer=ibo, index_element_size=4)
        fbo = self._fbo("geo", h, w)
        nd = np.empty((n, h, w, 4), np.float32)
        bary = np.empty((n, h, w, 4), np.float32)
        ids = np.empty((n, h, w), np.int32)
        try:
            fbo.use()
            ctx.enable(self._mgl.DEPTH_TEST)
            ctx.disable(self._mgl.CULL_FACE)
            self._geo["ortho"].value = bool(cams.orthographic)
            for k in range(n):
                fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
                self._geo["mv"].write(_gl_mat(cams.view[k]))
                self._geo["proj"].write(_gl_mat(cams.proj[k]))
                vao.render(self._mgl.TRIANGLES)
                # fbo.read rows are bottom-up
                nd[k] = np.frombuffer(fbo.read(components=4, dtype="f4", attachment=0),
                                      np.float32).reshape(h, w, 4)[::-1]
                bary[k] = np.frombuffer(fbo.read(components=4, dtype="f4", attachment=1),
                                        np.float32).reshape(h, w, 4)[::-1]
                ids[k] = np.frombuffer(fbo.read(components=1, dtype="i4", attachment=2),
                                       np.int32).reshape(h, w)[::-1]
        finally:
            vao.release()
            vbo.release()
            ibo.release()
        return GeometryRender(depth=np.ascontiguousarray(nd[..., 3]),
                              normals=np.ascontiguousarray(nd[..., :3]),
                              tri_id=ids - 1,
                              bary=np.ascontiguousarray(bary[..., :3]))

    def render_shaded(self, meshes, cams: Cameras, size, background=(255, 255, 255),
                      supersample: int = 2) -> np.ndarray:
        """Lambert-shaded RGB previews: meshes = [(vertices (N,3), faces (F,3), rgb (3,))].

        rgb in 0..1 floats or 0..255 ints. Returns (n,H,W,3) uint8, row 0 at the top;
        ``supersample``² samples per pixel smooth the edges.
        """
        h, w = _size_hw(size)
        ss = max(int(supersample), 1)
        vs, cs, fs, off = [], [], [], 0
        for i, item in enumerate(meshes):
            if len(item) != 3:
                raise OptionsError("render_shaded: each mesh must be (vertices, faces, rgb)")
            v, f = _check_mesh(item[0], item[1], what=f"render_shaded mesh {i}")
            rgb = np.asarray(item[2], np.float64).reshape(-1)[:3]
            if rgb.max() > 1.0:
                rgb = rgb / 255.0
            vs.append(v)
            cs.append(np.broadcast_to(rgb.astype(np.float32), v.shape))
            fs.append(f + off)
            off += len(v)
        if not vs:
            raise OptionsError("render_shaded: no meshes given")
        data = np.concatenate([np.concatenate(vs), np.concatenate(cs)], axis=1).astype(np.float32)
        ctx = self.ctx
        vbo = ctx.buffer(data.tobytes())
        ibo = ctx.buffer(np.concatenate(fs).astype(np.int32).tobytes())
        vao = ctx.vertex_array(self._shade, [(vbo, "3f 3f", "in_pos", "in_rgb")], index_buffer=ibo,
                               index_element_size=4)
        H, W = h * ss, w * ss
        fbo = self._fbo("rgb", H, W)
        out = np.empty((len(cams), h, w, 3), np.uint8)
        bg = np.asarray(background, np.float64) / 255.0
        try:
            fbo.use()
            ctx.enable(self._mgl.DEPTH_TEST)
            ctx.disable(self._mgl.CULL_FACE)
            self._shade["ortho"].value = bool(cams.orthographic)
            for k in range(len(cams)):
                fbo.clear(*bg, 1.0, depth=1.0)
                self._shade["mv"].write(_gl_mat(cams.view[k]))
                self._shade["proj"].write(_gl_mat(cams.proj[k]))
                vao.render(self._mgl.TRIANGLES)
                img = np.frombuffer(fbo.read(components=3, dtype="f1"), np.uint8).reshape(H, W, 3)[::-1]
                img = img.reshape(h, ss, w, ss, 3).astype(np.float32).mean(axis=(1, 3))
                out[k] = np.clip(np.rint(img), 0, 255).astype(np.uint8)
        finally:
            vao.release()
            vbo.release()
            ibo.release()
        return out


def render_views(vertices, faces, cams: Cameras, size, renderer: Renderer | None = None) -> GeometryRender:
    """Geometry buffers of one mesh in every view (creates a short-lived context if none given)."""
    if renderer is not None:
        return renderer.render(vertices, faces, cams, size)
    with Renderer() as r:
        return r.render(vertices, faces, cams, size)


def render_shaded(meshes, views: Cameras, size, renderer: Renderer | None = None, **kw) -> np.ndarray:
    """(n,H,W,3) uint8 Lambert previews of meshes = [(verts, faces, rgb)] in every view."""
    if renderer is not None:
        return renderer.render_shaded(meshes, views, size, **kw)
    with Renderer() as r:
        return r.render_shaded(meshes, views, size, **kw)
