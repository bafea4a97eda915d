"""Draw the studio with moderngl (EGL): room, cast shadow, Lambertian body; then distort and add noise.

One process-wide context (the renderer's shared EGL context when available); every draw starts
by activating it, so other renderers in the same process cannot steal it. The ideal image is
drawn with the camera's K on a padded canvas (:func:`scapecap.synth.rig.distortion_warp`), read
back (GL rows bottom-up, flipped), and resampled into the distorted image. The alpha channel of
the render marks body pixels, so the truth silhouette is exactly the rendered one.
"""

from __future__ import annotations

import numpy as np

from scapecap.synth.rig import DistortionWarp, distort_image
from scapecap.synth.scene import ROOM_HALF_M, ROOM_HEIGHT_M, SHADOW_STRENGTH, SHADOW_TEXELS, Light, Room

_CTX = None

_ROOM_VS = """
#version 330
uniform mat4 mvp;
in vec3 in_pos; in vec3 in_normal; in vec2 in_uv;
out vec3 v_pos; out vec3 v_normal; out vec2 v_uv;
void main() { v_pos = in_pos; v_normal = in_normal; v_uv = in_uv; gl_Position = mvp * vec4(in_pos, 1.0); }
"""
_ROOM_FS = """
#version 330
uniform sampler2D tex; uniform sampler2D shadow_tex;
uniform vec3 light_dir; uniform float ambient; uniform float diffuse; uniform float fill;
uniform float use_shadow; uniform float shadow_strength; uniform float half_m;
in vec3 v_pos; in vec3 v_normal; in vec2 v_uv;
out vec4 color;
void main() {
    vec3 n = normalize(v_normal);
    float shade = ambient + diffuse * max(dot(n, light_dir), 0.0) + fill * max(-dot(n, light_dir), 0.0);
    vec3 albedo = texture(tex, v_uv).rgb;
    float s = use_shadow * texture(shadow_tex, (v_pos.xy + half_m) / (2.0 * half_m)).r;
    color = vec4(albedo * shade * (1.0 - shadow_strength * s), 0.0);
}
"""
_BODY_VS = """
#version 330
uniform mat4 mvp;
in vec3 in_pos; in vec3 in_normal; in vec3 in_color;
out vec3 v_normal; out vec3 v_color;
void main() { v_normal = in_normal; v_color = in_color; gl_Position = mvp * vec4(in_pos, 1.0); }
"""
_BODY_FS = """
#version 330
uniform vec3 light_dir; uniform float ambient; uniform float diffuse; uniform float fill;
in vec3 v_normal; in vec3 v_color;
out vec4 color;
void main() {
    vec3 n = normalize(v_normal);
    float d = dot(n, light_dir);
    float shade = ambient + diffuse * max(d, 0.0) + fill * max(-d, 0.0);
    color = vec4(v_color * shade, 1.0);
}
"""
_SHADOW_VS = """
#version 330
uniform vec3 light_dir; uniform float half_m;
in vec3 in_pos;
void main() {
    vec3 p = in_pos - light_dir * (max(in_pos.z, 0.0) / light_dir.z);  // along the light ray to z = 0
    gl_Position = vec4(p.xy / half_m, 0.0, 1.0);
}
"""
_SHADOW_FS = """
#version 330
out vec4 color;
void main() { color = vec4(1.0); }
"""


def _context():
    """The process-wide moderngl context (the render stage's shared one when it exists)."""
    global _CTX
    try:
        from scapecap.render.context import activate, shared_context
    except ImportError:  # the render stage is not installed: own context
        import moderngl

        if _CTX is None:
            _CTX = moderngl.create_context(standalone=True, backend="egl", require=330)
        _CTX.mglo.__enter__()
        return _CTX
    ctx = shared_context()
    if ctx is None:
        raise RuntimeError("scapecap synth needs an OpenGL (EGL) context: install libegl1 and libgl1")
    activate(ctx)
    return ctx


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals.

    vertices : (V, 3) float, faces : (F, 3) int (counter-clockwise seen from outside) -> (V, 3) unit float32.
    """
    v = np.asarray(vertices, np.float64)
    fn = np.cross(v[faces[:, 1]] - v[faces[:, 0]], v[faces[:, 2]] - v[faces[:, 0]])  # 2 * area * normal
    n = np.zeros_like(v)
    for k in range(3):
        np.add.at(n, faces[:, k], fn)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    return n.astype(np.float32)


def _room_quads():
    """(name, (4, 3) corners counter-clockwise seen from inside, normal, uv scale) of floor, walls, ceiling."""
    a, hgt = ROOM_HALF_M, ROOM_HEIGHT_M
    return [
        ("floor", np.array([[-a, -a, 0], [a, -a, 0], [a, a, 0], [-a, a, 0]]), (0, 0, 1)),
        ("wall0", np.array([[-a, -a, 0], [a, -a, 0], [a, -a, hgt], [-a, -a, hgt]]), (0, 1, 0)),
        ("wall1", np.array([[a, -a, 0], [a, a, 0], [a, a, hgt], [a, -a, hgt]]), (-1, 0, 0)),
        ("wall2", np.array([[a, a, 0], [-a, a, 0], [-a, a, hgt], [a, a, hgt]]), (0, -1, 0)),
        ("wall3", np.array([[-a, a, 0], [-a, -a, 0], [-a, -a, hgt], [-a, a, hgt]]), (1, 0, 0)),
        ("ceiling", np.array([[-a, -a, hgt], [a, -a, hgt], [a, a, hgt], [-a, a, hgt]]), (0, 0, -1)),
    ]


class StudioRenderer:
    """Renders the room, the cast shadow and a posed body for a set of cameras.

    Parameters
    ----------
    room : Room
    light : Light
    warps : list of DistortionWarp
        One per camera (its padded ideal render camera and remap maps).
    """

    def __init__(self, room: Room, light: Light, warps: list[DistortionWarp]):
        import moderngl

        self.ctx = ctx = _context()
        self.light = light
        self.warps = list(warps)
        self._room_prog = ctx.program(vertex_shader=_ROOM_VS, fragment_shader=_ROOM_FS)
        self._body_prog = ctx.program(vertex_shader=_BODY_VS, fragment_shader=_BODY_FS)
        self._shadow_prog = ctx.program(vertex_shader=_SHADOW_VS, fragment_shader=_SHADOW_FS)
        for prog in (self._room_prog, self._body_prog):
            prog["light_dir"].value = tuple(float(x) for x in light.direction)
            prog["ambient"].value = light.ambient
            prog["diffuse"].value = light.diffuse
            prog["fill"].value = light.fill
        self._room_prog["shadow_strength"].value = SHADOW_STRENGTH
        self._room_prog["half_m"].value = ROOM_HALF_M
        self._room_prog["tex"].value = 0
        self._room_prog["shadow_tex"].value = 1
        self._shadow_prog["light_dir"].value = tuple(float(x) for x in light.direction)
        self._shadow_prog["half_m"].value = ROOM_HALF_M

        textures = {"floor": room.floor, "ceiling": np.full((4, 4, 3), np.uint8(np.array(room.ceiling_rgb) * 255))}
        for i, w in enumerate(room.walls):
            textures[f"wall{i}"] = w
        self._room = []
        for name, corners, normal in _room_quads():
            tex_img = textures[name]
            tex = ctx.texture((tex_img.shape[1], tex_img.shape[0]), 3, np.ascontiguousarray(tex_img).tobytes())
            tex.build_mipmaps()
            tex.filter = (moderngl.LINEAR_MIPMAP_LINEAR, moderngl.LINEAR)
            tex.anisotropy = 8.0
            tex.repeat_x = tex.repeat_y = False
            if name == "floor":  # texture v = world y, u = world x (texture row 0 at y = -half)
                uv = (corners[:, :2] + ROOM_HALF_M) / (2 * ROOM_HALF_M)
            else:
                uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
            data = np.concatenate([corners, np.tile(normal, (4, 1)), uv], axis=1).astype(np.float32)
            tri = data[[0, 1, 2, 0, 2, 3]]
            vbo = ctx.buffer(tri.tobytes())
            vao = ctx.vertex_array(self._room_prog, [(vbo, "3f 3f 2f", "in_pos", "in_normal", "in_uv")])
            self._room.append((vao, tex, vbo))
        self._shadow_tex = ctx.texture((SHADOW_TEXELS, SHADOW_TEXELS), 1, dtype="f1")
        self._shadow_tex.filter = (moderngl.LINEAR, moderngl.LINEAR)
        self._shadow_tex.repeat_x = self._shadow_tex.repeat_y = False
        self._shadow_rb = ctx.renderbuffer((SHADOW_TEXELS, SHADOW_TEXELS), 1)
        self._shadow_fbo = ctx.framebuffer([self._shadow_rb])
        self._fbos = {}
        self._body = None  # (vao, vbo, ibo, n_vertices)

    # ------------------------------------------------------------------ buffers
    def _fbo(self, size_wh):
        if size_wh not in self._fbos:
            color = self.ctx.renderbuffer(size_wh, 4)
            depth = self.ctx.depth_renderbuffer(size_wh)
            self._fbos[size_wh] = (self.ctx.framebuffer([color], depth), color, depth)
        return self._fbos[size_wh][0]

    def set_body(self, vertices: np.ndarray, faces: np.ndarray, colours: np.ndarray) -> None:
        """Upload a posed body: vertices (V, 3) meters world, faces (F, 3) int, colours (V, 3) RGB [0, 1]."""
        ctx = self.ctx = _context()
        normals = vertex_normals(vertices, faces)
        data = np.concatenate([np.asarray(vertices, np.float32), normals, np.asarray(colours, np.float32)], axis=1)
        if self._body is not None and self._body[3] == len(vertices):
            self._body[1].write(np.ascontiguousarray(data).tobytes())
        else:
            if self._body is not None:
                for obj in self._body[:3]:
                    obj.release()
            vbo = ctx.buffer(np.ascontiguousarray(data).tobytes())
            ibo = ctx.buffer(np.ascontiguousarray(faces, dtype=np.int32).tobytes())
            vao = ctx.vertex_array(self._body_prog, [(vbo, "3f 3f 3f", "in_pos", "in_normal", "in_color")], ibo)
            self._body = (vao, vbo, ibo, len(vertices))
        self._vertices = np.asarray(vertices, np.float32)
        self._faces = np.asarray(faces, np.int32)

    def shadow_map(self, vertices: np.ndarray, faces: np.ndarray, blur_m: float = 0.04) -> np.ndarray:
        """The soft floor shadow of a mesh: (SHADOW_TEXELS, SHADOW_TEXELS) float32 in [0, 1].

        Row i covers world y = -ROOM_HALF_M + (i + 0.5) * texel; column j covers x likewise.
        """
        import cv2

        ctx = self.ctx = _context()
        vbo = ctx.buffer(np.ascontiguousarray(vertices, np.float32).tobytes())
        ibo = ctx.buffer(np.ascontiguousarray(faces, np.int32).tobytes())
        vao = ctx.vertex_array(self._shadow_prog, [(vbo, "3f", "in_pos")], ibo)
        self._shadow_fbo.use()
        ctx.disable(ctx.DEPTH_TEST | ctx.CULL_FACE)
        self._shadow_fbo.clear(0.0, 0.0, 0.0, 0.0)
        vao.render()
        raw = np.frombuffer(self._shadow_fbo.read(components=1), np.uint8).reshape(SHADOW_TEXELS, SHADOW_TEXELS)
        vao.release()
        vbo.release()
        ibo.release()
        sigma = blur_m / (2 * ROOM_HALF_M / SHADOW_TEXELS)
        return cv2.GaussianBlur(raw.astype(np.float32) / 255.0, (0, 0), sigma)

    # ------------------------------------------------------------------ drawing
    def render(self, camera_index: int, with_body: bool, shadow: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """Draw one camera's distorted view.

        Parameters
        ----------
        camera_index : int
            Index into ``warps``.
        with_body : bool
            Draw the body uploaded by :meth:`set_body`.
        shadow : (S, S) float32 or None
            Floor shadow map from :meth:`shadow_map`; None draws no shadow.

        Returns
        -------
        rgb : (H, W, 3) float32, linear-ish values in [0, 255] (before exposure and noise).
        coverage : (H, W) float32 in [0, 1], fraction of body at each distorted pixel.
        """
        ctx = self.ctx = _context()
        warp = self.warps[camera_index]
        cam = warp.render_camera
        fbo = self._fbo(tuple(cam.size_wh))
        fbo.use()
        ctx.viewport = (0, 0, *cam.size_wh)
        fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        ctx.enable(ctx.DEPTH_TEST)
        ctx.disable(ctx.CULL_FACE)
        mvp = tuple(cam.opengl_projection(0.05, 30.0).T.ravel().astype(np.float32))  # column-major for GL
        self._room_prog["mvp"].write(np.asarray(mvp, np.float32).tobytes())
        self._room_prog["use_shadow"].value = 0.0 if shadow is None else 1.0
        if shadow is not None:
            self._shadow_tex.write(np.ascontiguousarray(np.clip(shadow * 255, 0, 255).astype(np.uint8)).tobytes())
        self._shadow_tex.use(location=1)
        for vao, tex, _ in self._room:
            tex.use(location=0)
            vao.render()
        if with_body and self._body is not None:
            self._body_prog["mvp"].write(np.asarray(mvp, np.float32).tobytes())
            self._body[0].render()
        w, h = cam.size_wh
        img = np.frombuffer(fbo.read(components=4), np.uint8).reshape(h, w, 4)[::-1]
        out = distort_image(np.ascontiguousarray(img).astype(np.float32), warp)
        return out[..., :3], out[..., 3] / 255.0


def expose(rgb: np.ndarray, gain: float, noise_rng: np.random.Generator, sigma_luma: float = 2.0, sigma_chroma: float = 0.0) -> np.ndarray:
    """Exposure gain and sensor noise, then 8-bit quantization.

    rgb : (H, W, 3) float32 in [0, 255] -> (H, W, 3) uint8. The noise is Gaussian, mostly common
    to the three channels (``sigma_luma`` DN; demosaicing correlates it, and it keeps the PNGs small) plus independent
    ``sigma_chroma`` DN per channel (default none).
    """
    h, w = rgb.shape[:2]
    noise = sigma_luma * noise_rng.standard_normal((h, w, 1), dtype=np.float32)
    if sigma_chroma > 0:
        noise = noise + sigma_chroma * noise_rng.standard_normal((h, w, 3), dtype=np.float32)
    return np.clip(np.rint(rgb * gain + noise), 0, 255).astype(np.uint8)
