"""Binary silhouettes of a triangle mesh in calibrated camera views (moderngl on EGL).

Lens distortion: the renderer draws the *ideal pinhole* image of each camera (its K, R, t,
``Camera.opengl_projection``; distortion is ignored). Observed masks are compared in the same
ideal image: they are undistorted once per frame with ``Camera.undistort_mask`` (see
:class:`scapecap.render.cost.ObservedSilhouettes`). Straight lines in 3D stay straight in the
ideal image, so rasterizing triangles there is exact; distorting the rendering instead would
need a per-pixel remap per hypothesis.

Layout: one tall R8 framebuffer, the views of one hypothesis stacked top to bottom (view c in
rows ``offset[c] : offset[c] + H_c``), hypotheses of a batch stacked below each other, one
``glViewport`` per (hypothesis, view) and one readback per batch chunk. The projection is
flipped in y (``diag(1, -1, 1, 1) @ P``) so that framebuffer row r *is* image row r after
``glReadPixels`` (no copy), and the fragment writes 1/255 so the bytes read back are 0/1 and are
viewed as bool without conversion. No depth buffer: a silhouette is the union of all triangles.

Back-face culling: for a closed mesh the silhouette is the union of its front faces alone, so
back faces are culled (about half the geometry work on llvmpipe). The winding is checked from
the signed volume of the first mesh drawn (``winding='auto'``): outward counter-clockwise faces
(trimesh's convention; positive volume) or clockwise ones are both handled. Pass
``winding=None`` for open meshes (no culling).

Pixel coverage follows OpenGL (pixel centres, top-left rule); :mod:`scapecap.render.raster` is
the CPU reference with the same rule and the fallback when no EGL context exists.
"""

from __future__ import annotations

import numpy as np

from scapecap.geometry.camera import camera_scales, scaled_cameras
from scapecap.render import context as _context
from scapecap.render.raster import render_silhouette_cpu

#: Near and far clipping planes (meters) for the GL projection; depth itself is not used.
NEAR_M = 0.05
FAR_M = 200.0
#: Largest framebuffer side (GL_MAX_RENDERBUFFER_SIZE of llvmpipe; queried when smaller).
MAX_FBO_SIDE = 16384
#: Most hypotheses rendered per readback (bounded also by MAX_FBO_SIDE).
MAX_BATCH = 16

_VERT = """
#version 330
uniform mat4 mvp;
in vec3 in_pos;
void main() { gl_Position = mvp * vec4(in_pos, 1.0); }
"""
_FRAG = """
#version 330
out float f;
void main() { f = 1.0 / 255.0; }
"""


def signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Signed volume of a closed mesh (m^3): positive for outward counter-clockwise faces."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    return float(np.einsum("ij,ij->", a, np.cross(b, c)) / 6.0)  # sum a . (b x c) / 6


class SilhouetteRenderer:
    """Renders binary silhouettes of one mesh topology into all camera views.

    Create once (context, buffers and framebuffer are reused) and call :meth:`render` or
    :meth:`render_batch` many times; :meth:`release` frees the GL objects.

    Parameters
    ----------
    cameras : sequence of Camera
        The calibrated views (distortion ignored: ideal pinhole image, see module docstring).
    faces : (F, 3) int
        Triangles (vertex indices), the same for every call.
    scale : float or sequence of float (one per camera)
        Image scale for coarse-to-fine: the cameras are replaced by ``camera.scaled(scale)``
        (e.g. 0.5 gives 320x240 silhouettes of 640x480 cameras). ``self.cameras`` are the scaled
        ones; ``self.scales`` the per-camera factors.
    backend : {'auto', 'gl', 'cpu'}
        'auto' uses EGL and falls back (one warning) to the CPU rasterizer; 'gl' raises if EGL
        fails; 'cpu' always uses the reference rasterizer.
    winding : {'auto', 'ccw', 'cw', None}
        Orientation of the closed mesh's outward faces, for back-face culling; None: no culling.
    max_batch : int
        Most hypotheses per readback in :meth:`render_batch`.
    ctx : moderngl.Context, optional
        A context to use instead of the shared one (it is not released by :meth:`release`).
    vertex_index : (V',) int, optional
        Render the sub-mesh on these vertices only (``faces`` then index into ``vertex_index``):
        callers pass full meshes and ``vertices[..., vertex_index, :]`` is drawn (a low-resolution
        mesh from :func:`scapecap.render.lowres.low_resolution`).
    """

    def __init__(self, cameras, faces, scale: float = 1.0, backend: str = "auto", winding="auto",
                 max_batch: int = MAX_BATCH, ctx=None, vertex_index=None):
        if backend not in ("auto", "gl", "cpu"):
            raise ValueError(f"backend must be 'auto', 'gl' or 'cpu'; got {backend!r}")
        if winding not in ("auto", "ccw", "cw", None):
            raise ValueError(f"winding must be 'auto', 'ccw', 'cw' or None; got {winding!r}")
        cams = list(cameras)
        if not cams:
            raise ValueError("need at least one camera")
        self.scales = camera_scales(scale, len(cams))
        self.cameras = scaled_cameras(cams, self.scales)
        f = np.asarray(faces)
        if f.ndim != 2 or f.shape[1] != 3 or not np.issubdtype(f.dtype, np.integer):
            raise ValueError(f"faces must be (F, 3) integers; got {f.shape} {f.dtype}")
        if f.size and f.min() < 0:
            raise ValueError("faces contain negative vertex indices")
        self.faces = np.ascontiguousarray(f, dtype=np.int32)
        self.n_vertices = int(self.faces.max()) + 1 if self.faces.size else 0
        self.vertex_index = None
        self._need = self.n_vertices
        if vertex_index is not None:
            vi = np.asarray(vertex_index)
            if vi.ndim != 1 or not np.issubdtype(vi.dtype, np.integer) or (vi.size and vi.min() < 0):
                raise ValueError(f"vertex_index must be (V',) non-negative integers; got {vi.shape} {vi.dtype}")
            if self.n_vertices > len(vi):
                raise ValueError(f"faces use {self.n_vertices} vertices but vertex_index has {len(vi)}")
            self.vertex_index = vi.astype(np.int64)
            self.n_vertices = len(vi)
            self._need = int(vi.max()) + 1 if vi.size else 0
        self._winding = winding
        self.sizes_hw = [(c.height, c.width) for c in self.cameras]
        self.offsets = np.concatenate([[0], np.cumsum([h for h, _ in self.sizes_hw])]).astype(int)
        self.slot_h = int(self.offsets[-1])
        self.width = max(w for _, w in self.sizes_hw)
        self.uniform = len(set(self.sizes_hw)) == 1
        self.ctx = None
        self.backend = "cpu"
        if backend != "cpu":
            self.ctx = ctx if ctx is not None else _context.shared_context()
            if self.ctx is None and backend == "gl":
                self.ctx = _context.create_context()  # raises the EGL error
            if self.ctx is not None:
                self.backend = "gl"
                self._init_gl(max_batch)

    # ------------------------------------------------------------------ GL setup
    def _init_gl(self, max_batch):
        import moderngl

        ctx = self.ctx
        _context.activate(ctx)
        side = min(MAX_FBO_SIDE, int(ctx.info.get("GL_MAX_RENDERBUFFER_SIZE", MAX_FBO_SIDE)))
        if self.width > side or self.slot_h > side:
            raise ValueError(f"views too large for one framebuffer ({self.width}x{self.slot_h} > {side})")
        self.chunk = max(1, min(int(max_batch), side // self.slot_h))
        self._prog = ctx.program(vertex_shader=_VERT, fragment_shader=_FRAG)
        self._mvp = self._prog["mvp"]
        flip = np.diag([1.0, -1.0, 1.0, 1.0])  # framebuffer row r == image row r
        self._mvps = [
            np.ascontiguousarray((flip @ c.opengl_projection(NEAR_M, FAR_M)).T, dtype=np.float32).tobytes()
            for c in self.cameras
        ]
        nv, nf = self.n_vertices, len(self.faces)
        self._vbo = ctx.buffer(reserve=max(1, self.chunk * nv * 12))
        # draw order does not change a silhouette; sorting faces by their smallest vertex index
        # keeps llvmpipe's vertex cache warm (about 20% faster on the MakeHuman body)
        f = self.faces[np.lexsort((self.faces.max(1), self.faces.min(1)))]
        idx = (f[None] + (np.arange(self.chunk, dtype=np.int32) * nv)[:, None, None]).astype(np.int32)
        self._ibo = ctx.buffer(idx.tobytes())
        self._vao = ctx.vertex_array(self._prog, [(self._vbo, "3f", "in_pos")], index_buffer=self._ibo,
                                     index_element_size=4)
        self._rb = ctx.renderbuffer((self.width, self.slot_h * self.chunk), components=1, dtype="f1")
        self._fbo = ctx.framebuffer(color_attachments=[self._rb])
        self._n_index = nf * 3
        self._exact = None  # readback bytes verified to be 0/1 (see _render_chunk)
        self._moderngl = moderngl

    def _cull_setup(self, vertices):
        """Front-face orientation in the (y-flipped) framebuffer for this mesh's winding."""
        w = self._winding
        if w == "auto":
            w = "ccw" if signed_volume(vertices, self.faces) >= 0 else "cw"
            self._winding = w
        if w is None:
            return None
        # an outward CCW face seen from outside is clockwise on the y-down framebuffer
        return "cw" if w == "ccw" else "ccw"

    # ------------------------------------------------------------------ rendering
    def _check(self, vertices, batch):
        v = np.asarray(vertices)
        want = "(B, V, 3)" if batch else "(V, 3)"
        nd = 3 if batch else 2
        if v.ndim != nd or v.shape[-1] != 3 or v.shape[-2] < self._need:
            raise ValueError(f"vertices must be {want} with V >= {self._need}; got {v.shape}")
        return v

    def _views(self, views):
        if views is None:
            return list(range(len(self.cameras)))
        views = [int(i) for i in views]
        for i in views:
            if not 0 <= i < len(self.cameras):
                raise ValueError(f"view index {i} out of range 0..{len(self.cameras) - 1}")
        return views

    def render(self, vertices: np.ndarray, views=None):
        """Silhouettes of one mesh.

        Parameters
        ----------
        vertices : (V, 3) float, meters, world frame.
        views : sequence of int, optional
            Camera indices to draw (default: all, in camera order).

        Returns
        -------
        (C, H, W) bool when all views share one size, else a list of (H_c, W_c) bool.
        Read-only (a view of the readback bytes, not reused by later calls: safe to keep).
        """
        v = self._check(vertices, batch=False)
        out = self.render_batch(v[None], views=views)
        return out[0]

    def render_batch(self, vertices: np.ndarray, views=None):
        """Silhouettes of B meshes (same faces): (B, C, H, W) bool, or a list of per-mesh lists.

        vertices : (B, V, 3) float, meters, world frame. ``views`` as in :meth:`render`.
        """
        parts = list(self.render_parts(vertices, views))
        if self.backend == "cpu":
            return parts[0]  # one part: every mesh
        if self.uniform:
            if not parts:
                return np.zeros((0, len(self._views(views))) + self.sizes_hw[0], bool)
            return parts[0] if len(parts) == 1 else np.concatenate(parts, axis=0)
        return [m for p in parts for m in p]

    def render_parts(self, vertices: np.ndarray, views=None):
        """:meth:`render_batch` one readback at a time: yields each chunk's silhouettes, (n, C, H,
        W) bool (or per-mesh lists when the views differ in size), in mesh order, without the
        copy that joins the chunks (the CPU backend yields all meshes at once)."""
        v = self._check(vertices, batch=True)
        if self.vertex_index is not None:
            v = v[:, self.vertex_index]
        views = self._views(views)
        if self.backend == "cpu":
            res = []
            for vb in v:
                faces, cull = self._cpu_faces(vb)
                res.append([render_silhouette_cpu(self.cameras[c], vb, faces, cull=cull) for c in views])
            yield np.array(res, dtype=bool) if (self.uniform and len(v)) else res
            return
        for s in range(0, len(v), self.chunk):
            yield self._render_chunk(v[s : s + self.chunk], views)

    def _cpu_faces(self, vb):
        """Faces made outward-CCW for the CPU rasterizer's culling, and whether to cull."""
        w = self._winding
        if w == "auto":
            w = self._winding = "ccw" if signed_volume(vb, self.faces) >= 0 else "cw"
        if w == "cw":
            return self.faces[:, ::-1], True
        return self.faces, w == "ccw"

    def _render_chunk(self, v, views):
        mgl = self._moderngl
        ctx = self.ctx
        _context.activate(ctx)
        nb = len(v)
        nv = self.n_vertices
        self._vbo.write(np.ascontiguousarray(v[:, :nv], dtype=np.float32).tobytes())
        front = self._cull_setup(v[0])
        if front is None:
            ctx.disable(mgl.CULL_FACE)
        else:
            ctx.enable(mgl.CULL_FACE)
            ctx.cull_face = "back"
            ctx.front_face = front
        ctx.disable(mgl.DEPTH_TEST | mgl.BLEND)
        fbo = self._fbo
        fbo.use()
        rows = nb * self.slot_h
        fbo.clear(0.0, 0.0, 0.0, 0.0, viewport=(0, 0, self.width, rows))
        for b in range(nb):
            for c in views:
                h, w = self.sizes_hw[c]
                fbo.viewport = (0, b * self.slot_h + int(self.offsets[c]), w, h)
                self._mvp.write(self._mvps[c])
                self._vao.render(mgl.TRIANGLES, vertices=self._n_index, first=b * self._n_index)
        data = fbo.read(viewport=(0, 0, self.width, rows), components=1, dtype="f1", alignment=1)
        img = np.frombuffer(data, dtype=np.uint8)
        if self._exact is None:  # does the driver store 1/255 as byte 1? (decided on a non-empty image)
            top = int(img.max(initial=0))
            if top > 0:
                self._exact = top == 1
        img = (img != 0 if self._exact is False else img.view(bool)).reshape(nb, self.slot_h, self.width)
        if self.uniform:
            h, w = self.sizes_hw[0]
            full = img.reshape(nb, len(self.cameras), h, self.width)
            sel = full[:, views] if len(views) != len(self.cameras) or views != list(range(len(views))) else full
            return sel[..., :w] if w != self.width else sel
        return [[img[b, self.offsets[c] : self.offsets[c] + self.sizes_hw[c][0], : self.sizes_hw[c][1]]
                 for c in views] for b in range(nb)]

    def release(self) -> None:
        """Free the GL objects (the shared context stays). Safe to call twice."""
        if self.backend != "gl":
            return
        for name in ("_vao", "_vbo", "_ibo", "_fbo", "_rb", "_prog"):
            obj = getattr(self, name, None)
            if obj is not None:
                obj.release()
                setattr(self, name, None)
        self.backend = "released"

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()
