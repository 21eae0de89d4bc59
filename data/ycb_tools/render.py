"""Off-screen rasterizer for synthetic frames: colour, exact depth and class labels in one pass.

Headless and CPU-only: an OpenGL 3.3 context through EGL (moderngl), which Mesa's llvmpipe
provides without a display or a GPU.

Conventions (as in :mod:`ycb_tools.camera`):
- camera frame x right, y down, z forward (OpenCV); metres;
- pose ``x_cam = R x + t`` as a (4, 4) matrix from the object's frame to the camera frame;
- pixel ``(u, v) = (column, row)``, centre of the top-left pixel at ``(0, 0)``, image row 0 at
  the top; ``K = [[fx, s, cx], [0, fy, cy], [0, 0, 1]]``;
- depth is camera z in metres, 0 where no surface; label 0 means no surface (or a surface drawn
  with label 0, such as a table the caller labels as background).

Accuracy: the depth image is the camera-frame z of the visible surface, interpolated
(perspective-correct) from the camera-space vertex positions and written to a float32 target;
it is not reconstructed from the depth buffer, which only decides the z-test. The projection
maps pixel centre ``(u, v)`` to GL window coordinates ``(u + 0.5, H - v - 0.5)``, where GL
samples, so depth at pixel ``(u, v)`` is the surface on the ray through ``K^-1 (u, v, 1)``.
No anti-aliasing: each pixel shows the one surface hit at its centre.

Speed (llvmpipe): triangle setup dominates, so closed meshes are drawn with back faces culled
(see :meth:`Renderer.add_mesh`), which leaves the images unchanged.
"""

from __future__ import annotations

import logging
import operator
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ycb_tools.camera import check_intrinsics

if TYPE_CHECKING:
    import moderngl

logger = logging.getLogger(__name__)

__all__ = [
    "RenderOutput",
    "Renderer",
    "RendererUnavailable",
    "is_closed_outward",
    "projection_from_K",
    "vertex_normals",
]

_INSTALL_GL = (
    "offscreen rendering needs OpenGL 3.3 through EGL (Mesa's llvmpipe works without a GPU): "
    "apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri"
)
_INSTALL_MODERNGL = "offscreen rendering needs the Python package moderngl: pip install moderngl"

_VERTEX_SHADER = """
#version 330
uniform mat4 model_view;    // object -> camera
uniform mat3 normal_matrix; // inverse transpose of model_view's 3x3 block
uniform mat4 projection;    // camera -> clip, w = camera z
in vec3 in_position;
in vec3 in_normal;
in vec3 in_color;
in vec2 in_uv;  // bound for textured meshes only
out vec3 v_position;
out vec3 v_normal;
out vec3 v_color;
out vec2 v_uv;
void main() {
    vec4 p = model_view * vec4(in_position, 1.0);
    v_position = p.xyz;
    v_normal = normal_matrix * in_normal;
    v_color = in_color;
    v_uv = in_uv;
    gl_Position = projection * p;
}
"""

_SHADE_FRAGMENT_SHADER = """
#version 330
uniform vec3 light_dir;  // camera frame, unit, towards the light
uniform float ambient;
uniform vec3 light_color;  // RGB scale of all light, ambient included
uniform float label;     // label / 255
uniform bool textured;   // colour = texture(uv) * vertex colour
uniform sampler2D texture_map;
uniform float specular;  // Blinn-Phong highlight strength (0: Lambert only)
uniform float shininess;
uniform bool shadows;    // light hidden where the shadow map holds a nearer surface
uniform mat4 light_matrix;  // camera -> the shadow map's clip space
uniform float shadow_bias;  // in the shadow map's depth units
uniform sampler2DShadow shadow_map;
in vec3 v_position;
in vec3 v_normal;
in vec3 v_color;
in vec2 v_uv;
layout(location = 0) out vec4 out_color;
layout(location = 1) out float out_depth;
layout(location = 2) out float out_label;
layout(location = 3) out vec4 out_albedo;  // the unlit surface colour
void main() {
    float len = length(v_normal);
    // two-sided: a normal facing away from the camera (the camera sits at the origin) is
    // flipped, so the inside of an open mesh is lit like its outside
    vec3 n = len > 0.0 ? v_normal / len : -normalize(v_position);
    if (dot(n, v_position) > 0.0) n = -n;
    float lit = 1.0;
    if (shadows) {
        vec4 q = light_matrix * vec4(v_position, 1.0);
        vec3 s = q.xyz * 0.5 + 0.5;
        // steeper to the light, more bias (against self-shadowing stripes)
        float slope = 1.0 + 4.0 * (1.0 - abs(dot(n, light_dir)));
        lit = texture(shadow_map, vec3(s.xy, s.z - shadow_bias * slope));
    }
    float shade = ambient + (1.0 - ambient) * max(dot(n, light_dir), 0.0) * lit;
    vec3 albedo = textured ? texture(texture_map, v_uv).rgb * v_color : v_color;
    vec3 color = albedo * shade * light_color;
    if (specular > 0.0 && dot(n, light_dir) > 0.0) {
        vec3 h = normalize(light_dir - normalize(v_position));  // the viewer is at the origin
        color += specular * pow(max(dot(n, h), 0.0), shininess) * light_color * lit;
    }
    out_color = vec4(color, 1.0);
    out_depth = v_position.z;
    out_label = label;
    out_albedo = vec4(albedo, 1.0);
}
"""

_COVER_VERTEX_SHADER = """
#version 330
uniform mat4 model_view;
uniform mat4 projection;
in vec3 in_position;
void main() {
    gl_Position = projection * (model_view * vec4(in_position, 1.0));
}
"""

_COVER_FRAGMENT_SHADER = """
#version 330
layout(location = 0) out float out_cover;
void main() {
    out_cover = 1.0;
}
"""


@dataclass(frozen=True)
class RenderOutput:
    """One rendered image.

    Attributes:
        rgb: (H, W, 3) uint8, shaded vertex colours; the background colour where no surface.
        depth: (H, W) float32, camera z in metres of the front-most surface, 0 where none.
        label: (H, W) uint8, label of the front-most surface, 0 where none.
        albedo: (H, W, 3) uint8, the front-most surface's unlit colour (vertex colour times
            texture, no shading or highlight); the background colour where no surface. Only
            when asked for (``render(..., albedo=True)``), else None.
    """

    rgb: np.ndarray
    depth: np.ndarray
    label: np.ndarray
    albedo: np.ndarray | None = None


class RendererUnavailable(RuntimeError):
    """No OpenGL 3.3 context through EGL could be made; the message says what to install."""


def _import_moderngl():
    try:
        import moderngl
    except ImportError as e:
        raise RendererUnavailable(_INSTALL_MODERNGL) from e
    return moderngl


def projection_from_K(K: np.ndarray, width: int, height: int, near: float, far: float):
    """(4, 4) float64 camera-to-clip matrix of intrinsics K for a ``width`` x ``height`` image.

    Clip w is camera z. A camera point projecting to pixel ``(u, v)`` lands at GL window
    coordinates ``(u + 0.5, height - v - 0.5)``; z = near maps to NDC -1 and z = far to +1.
    """
    K = check_intrinsics(K)
    fx, s, cx = K[0]
    fy, cy = K[1, 1], K[1, 2]
    W, H = float(width), float(height)
    # x_ndc = 2 (u + 0.5) / W - 1 with u = (fx x + s y) / z + cx, times w = z
    # y_ndc = 2 (H - v - 0.5) / H - 1 with v = fy y / z + cy, times w = z
    return np.array(
        [
            [2 * fx / W, 2 * s / W, (2 * cx + 1) / W - 1, 0.0],
            [0.0, -2 * fy / H, 1 - (2 * cy + 1) / H, 0.0],
            [0.0, 0.0, (far + near) / (far - near), -2 * far * near / (far - near)],
            [0.0, 0.0, 1.0, 0.0],
        ]
    )


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(V, 3) float64 area-weighted unit vertex normals (zero for vertices of no face)."""
    tris = vertices[faces]
    # the cross product's length is twice the face area, hence area weighting
    face_normals = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    normals = np.zeros_like(vertices, dtype=np.float64)
    for corner in range(3):
        np.add.at(normals, faces[:, corner], face_normals)
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    return np.divide(normals, length, out=np.zeros_like(normals), where=length > 0)


def is_closed_outward(vertices: np.ndarray, faces: np.ndarray) -> bool:
    """Whether a mesh of vertices (V, 3) and faces (F, 3) is closed, consistently wound, with
    positive volume (outward normals by the right-hand rule): every directed edge occurs once
    and its reverse once."""
    n = len(vertices)
    edges = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2).astype(np.int64)
    codes = np.unique(edges[:, 0] * n + edges[:, 1])
    if len(codes) != len(edges) or not np.isin(edges[:, 1] * n + edges[:, 0], codes).all():
        return False
    tris = vertices[faces]
    volume = np.einsum("ij,ij->", tris[:, 0], np.cross(tris[:, 1], tris[:, 2])) / 6
    return bool(volume > 0)


SHADOW_MAP_SIZE = 2048
"""Pixels a side of the shadow map (a 2 m table: 1 mm a texel)."""

SHADOW_BIAS = 0.002
"""Metres a surface must lie behind the light's nearest one to be in its shadow."""


def _light_rotation(light: np.ndarray) -> np.ndarray:
    """(3, 3) rotation whose rows are the axes of a view looking along ``-light`` (unit)."""
    z = -light
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z])


def _gl_matrix(m: np.ndarray) -> bytes:
    """A row-major numpy matrix as GLSL's column-major float32 bytes."""
    return np.ascontiguousarray(m.T, dtype=np.float32).tobytes()


def _check_colors(colors: np.ndarray, n_vertices: int) -> np.ndarray:
    colors = np.asarray(colors, dtype=np.float64)
    if colors.shape != (n_vertices, 3):
        raise ValueError(f"colors must be (V, 3) = ({n_vertices}, 3), got {colors.shape}")
    if not np.isfinite(colors).all() or colors.min() < 0 or colors.max() > 1:
        raise ValueError("colors must be RGB in [0, 1]")
    return colors


def _check_texture(uvs: np.ndarray, texture: np.ndarray, n_vertices: int):
    uvs = np.asarray(uvs, dtype=np.float64)
    if uvs.shape != (n_vertices, 2):
        raise ValueError(f"uvs must be (V, 2) = ({n_vertices}, 2), got {uvs.shape}")
    if not np.isfinite(uvs).all() or uvs.min() < 0 or uvs.max() > 1:
        raise ValueError("uvs must be finite and in [0, 1]")
    texture = np.asarray(texture)
    if texture.ndim != 3 or texture.shape[2] != 3 or texture.dtype != np.uint8:
        raise ValueError(
            f"texture must be an (H, W, 3) uint8 RGB image, got {texture.shape} {texture.dtype}"
        )
    if min(texture.shape[:2]) < 1:
        raise ValueError("texture is empty")
    return uvs, texture


@dataclass
class _Mesh:
    vertex_buffer: moderngl.Buffer  # positions and normals, interleaved
    color_buffer: moderngl.Buffer  # colours alone, so that set_colors rewrites only them
    index_buffer: moderngl.Buffer
    shade_vao: moderngl.VertexArray
    cover_vao: moderngl.VertexArray
    corners: np.ndarray  # (8, 3) bounding box corners, object frame
    cull: bool  # draw front faces only
    texture: moderngl.Texture | None = None  # with mipmaps; None: vertex colours only
    uv_buffer: moderngl.Buffer | None = None
    use_texture: bool = False  # colour = texture * vertex colour (set_colors switches it)


class Renderer:
    """Off-screen renderer of posed meshes at a fixed image size.

    Meshes are uploaded once with :meth:`add_mesh` and drawn by key with :meth:`render`;
    :meth:`set_colors` recolours one in place.
    Each renderer owns an EGL context and makes it current for each call, so several renderers
    can live in one process; a renderer is not shared across threads or forked processes
    (make one per DataLoader worker). Use it as a context manager or call :meth:`release`.

    Raises:
        RendererUnavailable: no OpenGL 3.3 context through EGL (or no moderngl).
    """

    _shadow_map: moderngl.Texture | None
    _shadow_fbo: moderngl.Framebuffer | None

    def __init__(self, width: int = 640, height: int = 480):
        if int(width) != width or int(height) != height or width < 1 or height < 1:
            raise ValueError(f"width and height must be positive integers, got {width}x{height}")
        self.width, self.height = int(width), int(height)
        moderngl = _import_moderngl()
        try:
            ctx = moderngl.create_standalone_context(backend="egl", require=330)
        except Exception as e:  # glcontext raises bare Exception / ValueError / OSError
            raise RendererUnavailable(f"{_INSTALL_GL} ({type(e).__name__}: {e})") from e
        self._ctx = ctx
        self._meshes: dict[int, _Mesh] = {}
        logger.debug("renderer: %s, %s", ctx.info["GL_RENDERER"], ctx.info["GL_VERSION"])
        with ctx:
            size = (self.width, self.height)
            self._shade = ctx.program(
                vertex_shader=_VERTEX_SHADER, fragment_shader=_SHADE_FRAGMENT_SHADER
            )
            self._cover = ctx.program(
                vertex_shader=_COVER_VERTEX_SHADER, fragment_shader=_COVER_FRAGMENT_SHADER
            )
            self._color = ctx.texture(size, 4, dtype="f1")
            self._depth = ctx.texture(size, 1, dtype="f4")
            self._label = ctx.texture(size, 1, dtype="f1")  # unorm: label / 255 is exact
            # moderngl makes this GL_DEPTH_COMPONENT24 (24-bit fixed point, not float32): for
            # the z-test alone that resolves ~1.2 um at 1 m with near = 0.05, and a float32
            # buffer under the same [-1, 1] depth mapping would resolve no finer
            self._zbuffer = ctx.depth_renderbuffer(size)
            self._albedo = ctx.texture(size, 4, dtype="f1")
            self._fbo = ctx.framebuffer(
                [self._color, self._depth, self._label, self._albedo], self._zbuffer
            )
            # one clear colour serves all attachments, so the background colour is cleared
            # through a framebuffer of the colour targets alone
            self._color_fbo = ctx.framebuffer([self._color, self._albedo])
            self._coverage = ctx.texture(size, 1, dtype="f1")
            self._cover_fbo = ctx.framebuffer([self._coverage])
            self._shadow_map = self._shadow_fbo = None  # made by the first shadowed render

    # -- meshes --------------------------------------------------------------------------------

    def add_mesh(
        self,
        key: int,
        vertices: np.ndarray,
        faces: np.ndarray,
        colors: np.ndarray,
        cull_back_faces: bool | None = None,
        normals: np.ndarray | None = None,
        uvs: np.ndarray | None = None,
        texture: np.ndarray | None = None,
    ) -> None:
        """Upload a mesh under ``key`` (replacing any mesh of that key).

        Args:
            key: any int, referred to by :meth:`render` items.
            vertices: (V, 3) metres, object frame.
            faces: (F, 3) vertex indices.
            colors: (V, 3) RGB in [0, 1], one per vertex.
            cull_back_faces: skip the triangles facing away from the camera, which are hidden
                by the mesh's own front faces when the mesh is closed and outward-wound and the
                camera is outside it (and the near plane does not cut it). About a third faster
                on llvmpipe; the images are the same. Default: cull iff
                :func:`is_closed_outward`.
            normals: (V, 3) the mesh's :func:`vertex_normals`, when already computed (they
                are the costly part of an upload); default: computed here.
            uvs: (V, 2) texture coordinates in [0, 1], origin at the texture's bottom-left
                (the OBJ convention), with ``texture``.
            texture: (H, W, 3) uint8 RGB image, row 0 at the top (as stored in a PNG). The
                mesh is then drawn with ``texture(uv) * colors`` (white ``colors`` show the
                texture as it is) until :meth:`set_colors` switches the texture off. It is
                mipmapped and sampled trilinearly, so that a small object does not alias;
                pre-shrink very large textures (a 4096 px atlas costs 64 MB a mesh).
        """
        try:
            key = operator.index(key)
        except TypeError as e:
            raise ValueError(f"key must be an int, got {key!r}") from e
        vertices = np.asarray(vertices, dtype=np.float64)
        if vertices.ndim != 2 or vertices.shape[1] != 3 or len(vertices) == 0:
            raise ValueError(f"vertices must be (V, 3) with V >= 1, got shape {vertices.shape}")
        if not np.isfinite(vertices).all():
            raise ValueError("vertices hold non-finite values")
        faces = np.asarray(faces)
        if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
            raise ValueError(f"faces must be (F, 3) with F >= 1, got shape {faces.shape}")
        if not np.issubdtype(faces.dtype, np.integer):
            raise ValueError(f"faces must hold integers, got {faces.dtype}")
        if faces.min() < 0 or faces.max() >= len(vertices):
            raise ValueError(
                f"faces index vertices {faces.min()}..{faces.max()}, "
                f"but there are {len(vertices)} vertices"
            )
        colors = _check_colors(colors, len(vertices))
        if (uvs is None) != (texture is None):
            raise ValueError("uvs and texture go together: give both or neither")
        if uvs is not None and texture is not None:
            uvs, texture = _check_texture(uvs, texture, len(vertices))

        if normals is None:
            normals = vertex_normals(vertices, faces)
        normals = np.asarray(normals, dtype=np.float64)
        if normals.shape != vertices.shape:
            raise ValueError(f"normals must be (V, 3) = {vertices.shape}, got {normals.shape}")
        interleaved = np.hstack([vertices, normals])
        corners = (
            np.array(
                np.meshgrid(*zip(vertices.min(0), vertices.max(0), strict=True), indexing="ij")
            )
            .reshape(3, -1)
            .T
        )
        if cull_back_faces is None:
            cull_back_faces = is_closed_outward(vertices, faces)
        with self._live():
            self._drop_mesh(key)
            vbo = self._ctx.buffer(interleaved.astype(np.float32).tobytes())
            cbo = self._ctx.buffer(colors.astype(np.float32).tobytes())
            ibo = self._ctx.buffer(faces.astype(np.uint32).tobytes())
            layout = [
                (vbo, "3f 3f", "in_position", "in_normal"),
                (cbo, "3f", "in_color"),
            ]
            tex = ubo = None
            if uvs is not None and texture is not None:
                ubo = self._ctx.buffer(uvs.astype(np.float32).tobytes())
                layout.append((ubo, "2f", "in_uv"))
                h, w = texture.shape[:2]
                # GL's first texture row is v = 0, the image's bottom row
                tex = self._ctx.texture((w, h), 3, np.ascontiguousarray(texture[::-1]).tobytes())
                tex.build_mipmaps()
                tex.filter = (self._ctx.LINEAR_MIPMAP_LINEAR, self._ctx.LINEAR)
                tex.repeat_x = tex.repeat_y = False
            shade_vao = self._ctx.vertex_array(self._shade, layout, index_buffer=ibo)
            # the coverage shader ignores normals and colours, so their attributes are gone
            cover_vao = self._ctx.vertex_array(
                self._cover, [(vbo, "3f 12x", "in_position")], index_buffer=ibo
            )
        self._meshes[key] = _Mesh(
            vbo, cbo, ibo, shade_vao, cover_vao, corners, cull_back_faces, tex, ubo,
            tex is not None,
        )  # fmt: skip

    def set_colors(self, key: int, colors: np.ndarray, use_texture: bool = False) -> None:
        """Replace the vertex colours of mesh ``key`` in place, keeping its geometry.

        Much cheaper than :meth:`add_mesh` with the same vertices and faces (no normals, no
        new buffers), and the images are the same as after that call.

        Args:
            key: a key given to :meth:`add_mesh`.
            colors: (V, 3) RGB in [0, 1], one per vertex of that mesh.
            use_texture: draw the mesh's texture times ``colors`` (the mesh must have been
                added with one); False: the colours alone.
        """
        try:
            mesh = self._meshes.get(operator.index(key))
        except TypeError as e:
            raise ValueError(f"key must be an int, got {key!r}") from e
        if mesh is None:
            raise ValueError(f"unknown mesh key {key!r} (add it with add_mesh)")
        colors = _check_colors(colors, mesh.color_buffer.size // 12)
        if use_texture and mesh.texture is None:
            raise ValueError(f"mesh {key!r} has no texture (add it with uvs and texture)")
        with self._live():
            mesh.color_buffer.write(colors.astype(np.float32).tobytes())
        mesh.use_texture = bool(use_texture)

    def has_texture(self, key: int) -> bool:
        """Whether mesh ``key`` was added with a texture."""
        mesh = self._meshes.get(key)
        if mesh is None:
            raise ValueError(f"unknown mesh key {key!r} (add it with add_mesh)")
        return mesh.texture is not None

    def _live(self):
        if self._ctx is None:
            raise RuntimeError("this Renderer has been released")
        return self._ctx

    def _drop_mesh(self, key: int) -> None:
        mesh = self._meshes.pop(key, None)
        if mesh is not None:
            buffers = (mesh.vertex_buffer, mesh.color_buffer, mesh.index_buffer)
            extra = [obj for obj in (mesh.texture, mesh.uv_buffer) if obj is not None]
            for obj in (mesh.shade_vao, mesh.cover_vao, *buffers, *extra):
                obj.release()

    # -- drawing -------------------------------------------------------------------------------

    def _check_items(self, items) -> list[tuple[_Mesh, np.ndarray, int]]:
        checked = []
        for i, item in enumerate(items):
            try:
                key, pose, label = item
                key, label = operator.index(key), operator.index(label)
            except (TypeError, ValueError) as e:
                raise ValueError(
                    f"items[{i}] must be (int mesh key, (4, 4) pose, int label), got {item!r}"
                ) from e
            if key not in self._meshes:
                raise ValueError(f"items[{i}]: unknown mesh key {key!r} (add it with add_mesh)")
            pose = np.asarray(pose, dtype=np.float64)
            if pose.shape != (4, 4) or not np.isfinite(pose).all():
                raise ValueError(f"items[{i}]: pose must be a finite (4, 4) matrix")
            if not np.allclose(pose[3], [0, 0, 0, 1]):
                raise ValueError(f"items[{i}]: pose's last row must be [0, 0, 0, 1]")
            if abs(np.linalg.det(pose[:3, :3])) < 1e-12:
                raise ValueError(f"items[{i}]: pose's 3x3 block is singular")
            if not 0 <= label <= 255:
                raise ValueError(f"items[{i}]: label must be in 0..255, got {label}")
            checked.append((self._meshes[key], pose, label))
        return checked

    def _projection(self, K, near: float, far: float) -> np.ndarray:
        if not 0 < near < far or not np.isfinite(far):
            raise ValueError(f"near and far must satisfy 0 < near < far, got {near}, {far}")
        return projection_from_K(K, self.width, self.height, near, far)

    def _draw(self, program, vao, mesh: _Mesh, pose: np.ndarray) -> None:
        """Draw one posed mesh with the current framebuffer and flags."""
        program["model_view"].write(_gl_matrix(pose))
        if program is self._shade:
            program["normal_matrix"].write(_gl_matrix(np.linalg.inv(pose[:3, :3]).T))
            textured = mesh.use_texture and mesh.texture is not None
            program["textured"].value = textured
            if mesh.texture is not None and textured:
                mesh.texture.use(location=0)
        ctx = self._ctx
        if mesh.cull:
            ctx.enable(ctx.CULL_FACE)
            # outward faces are counter-clockwise on screen under the y-flipping projection;
            # a mirroring pose reverses that
            ctx.front_face = "ccw" if np.linalg.det(pose[:3, :3]) > 0 else "cw"
        else:
            ctx.disable(ctx.CULL_FACE)
        vao.render()

    def render(
        self,
        K: np.ndarray,
        items: Sequence[tuple[int, np.ndarray, int]],
        light_dir: Sequence[float] | np.ndarray = (0, 0, -1),
        ambient: float = 0.35,
        background: Sequence[float] | np.ndarray = (0, 0, 0),
        near: float = 0.05,
        far: float = 20.0,
        light_color: Sequence[float] | np.ndarray = (1, 1, 1),
        specular: float = 0.0,
        shininess: float = 32.0,
        shadows: bool = False,
        albedo: bool = False,
    ) -> RenderOutput:
        """Draw posed meshes in one pass.

        Args:
            K: (3, 3) intrinsics.
            items: (mesh key, (4, 4) object-to-camera pose, label 0..255) per object.
            light_dir: (3,) camera-frame direction towards the light (normalized here); the
                default lights from the camera.
            ambient: in [0, 1]; ``rgb = color * (ambient + (1 - ambient) * max(0, n . l))
                * light_color`` with the normal ``n`` turned towards the camera.
            background: RGB in [0, 1] where no surface is drawn (not scaled by the light).
            near, far: clipping distances along z, metres.
            light_color: (3,) RGB scale in [0, 1] of the light, ambient included; the default
                white leaves the colours as they are.
            specular, shininess: a Blinn-Phong highlight ``specular * max(0, n . h) **
                shininess * light_color`` added where the surface faces the light (``h`` halfway
                between the light and the viewer); 0 (the default) draws Lambert shading alone.
            shadows: cast shadows: the light is a directional one along ``light_dir``, and a
                surface it cannot see past the items (a :data:`SHADOW_MAP_SIZE` shadow map over
                all of them, filtered 2 x 2) gets the ambient light alone.
            albedo: also return the surfaces' unlit colours (:attr:`RenderOutput.albedo`,
                drawn in the same pass).
        """
        projection = self._projection(K, near, far)
        checked = self._check_items(items)
        light = np.asarray(light_dir, dtype=np.float64)
        if light.shape != (3,) or not np.isfinite(light).all() or np.linalg.norm(light) == 0:
            raise ValueError(f"light_dir must be a non-zero (3,) vector, got {light_dir!r}")
        if not 0 <= ambient <= 1:
            raise ValueError(f"ambient must be in [0, 1], got {ambient}")
        background = np.asarray(background, dtype=np.float64)
        if background.shape != (3,) or not (0 <= background).all() or not (background <= 1).all():
            raise ValueError(f"background must be RGB in [0, 1], got {background!r}")
        light_color = np.asarray(light_color, dtype=np.float64)
        if light_color.shape != (3,) or not ((0 <= light_color) & (light_color <= 1)).all():
            raise ValueError(f"light_color must be RGB in [0, 1], got {light_color!r}")

        if not 0 <= specular <= 1 or not 1 <= shininess <= 1024:
            raise ValueError(
                f"specular must be in [0, 1] and shininess in [1, 1024], got {specular}, "
                f"{shininess}"
            )

        ctx, prog = self._live(), self._shade
        with ctx:
            prog["projection"].write(_gl_matrix(projection))
            prog["specular"].value = float(specular)
            prog["shininess"].value = float(shininess)
            prog["texture_map"].value = 0
            prog["shadow_map"].value = 1  # its own unit, sampled only with shadows
            prog["light_dir"].value = tuple(light / np.linalg.norm(light))
            prog["ambient"].value = float(ambient)
            prog["light_color"].value = tuple(float(c) for c in light_color)
            prog["shadows"].value = bool(shadows)
            if shadows:
                self._draw_shadow_map(checked, light / np.linalg.norm(light))
            self._fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
            if background.any():
                self._color_fbo.clear(*background, 0.0)
            self._fbo.use()
            ctx.enable_only(ctx.DEPTH_TEST)
            for mesh, pose, label in checked:
                prog["label"].value = label / 255.0
                self._draw(prog, mesh.shade_vao, mesh, pose)
            size = (self.height, self.width)
            rgb = np.frombuffer(self._fbo.read(components=3, attachment=0), np.uint8)
            depth = np.frombuffer(
                self._fbo.read(components=1, attachment=1, dtype="f4"), np.float32
            )
            labels = np.frombuffer(self._fbo.read(components=1, attachment=2), np.uint8)
            unlit = None
            if albedo:
                unlit = np.frombuffer(self._fbo.read(components=3, attachment=3), np.uint8)
        # GL rows run bottom-up; the copies also make the arrays writable
        return RenderOutput(
            rgb=rgb.reshape(*size, 3)[::-1].copy(),
            depth=depth.reshape(size)[::-1].copy(),
            label=labels.reshape(size)[::-1].copy(),
            albedo=None if unlit is None else unlit.reshape(*size, 3)[::-1].copy(),
        )

    def _draw_shadow_map(self, checked, light: np.ndarray) -> None:
        """Draw the items' depth as the light sees them (an orthographic view along -light
        bounding all their boxes) into the shadow map, and give the shading program the
        map, its camera-to-map matrix and bias. In a current context."""
        ctx, prog = self._ctx, self._cover
        if self._shadow_map is None or self._shadow_fbo is None:
            size = (SHADOW_MAP_SIZE, SHADOW_MAP_SIZE)
            shadow_map = ctx.depth_texture(size)
            shadow_map.compare_func = "<="
            shadow_map.filter = (ctx.LINEAR, ctx.LINEAR)
            shadow_map.repeat_x = shadow_map.repeat_y = False
            self._shadow_map = shadow_map
            self._shadow_fbo = ctx.framebuffer(depth_attachment=shadow_map)
        shadow_map, shadow_fbo = self._shadow_map, self._shadow_fbo
        view = np.eye(4)
        view[:3, :3] = _light_rotation(light)  # rows: the light's axes, z along -light
        corners = np.concatenate(
            [m.corners @ (view[:3, :3] @ pose[:3, :3]).T + view[:3, :3] @ pose[:3, 3]
             for m, pose, _ in checked]
        )  # fmt: skip
        lo, hi = corners.min(0) - 0.01, corners.max(0) + 0.01
        ortho = np.diag([2 / (hi[0] - lo[0]), 2 / (hi[1] - lo[1]), 2 / (hi[2] - lo[2]), 1.0])
        ortho[:3, 3] = -(hi + lo) / (hi - lo)
        light_matrix = ortho @ view
        shadow_fbo.clear(depth=1.0)
        shadow_fbo.use()
        ctx.enable_only(ctx.DEPTH_TEST)  # both faces: closed meshes need no culling here
        prog["projection"].write(_gl_matrix(ortho))
        for mesh, pose, _ in checked:
            prog["model_view"].write(_gl_matrix(view @ pose))
            mesh.cover_vao.render()
        shade = self._shade
        shadow_map.use(location=1)
        shade["light_matrix"].write(_gl_matrix(light_matrix))
        # depth runs over hi - lo metres in [0, 1]: SHADOW_BIAS metres in those units
        shade["shadow_bias"].value = float(SHADOW_BIAS / (hi[2] - lo[2]))

    def _box(self, mesh: _Mesh, pose: np.ndarray, K: np.ndarray, near: float):
        """GL viewport (x, y, w, h) holding the item's projection, or None if empty; the
        whole image if the item's bounding box reaches behind the near plane."""
        corners = mesh.corners @ pose[:3, :3].T + pose[:3, 3]
        if (corners[:, 2] <= near).any():
            return 0, 0, self.width, self.height
        uvw = corners @ K.T
        uv = uvw[:, :2] / uvw[:, 2:]
        # pixel u covers GL window x in [u, u + 1) around its centre u + 0.5
        x0 = max(int(np.floor(uv[:, 0].min())), 0)
        x1 = min(int(np.ceil(uv[:, 0].max())) + 1, self.width)
        y0 = max(int(np.floor(self.height - 1 - uv[:, 1].max())), 0)
        y1 = min(int(np.ceil(self.height - 1 - uv[:, 1].min())) + 1, self.height)
        if x1 <= x0 or y1 <= y0:
            return None
        return x0, y0, x1 - x0, y1 - y0

    def visible_alone(
        self,
        K: np.ndarray,
        items: Sequence[tuple[int, np.ndarray, int]],
        near: float = 0.05,
        far: float = 20.0,
    ) -> np.ndarray:
        """(len(items),) int64: pixels each item covers when drawn alone (nothing occluding it).

        Together with the label counts of :meth:`render` (same K, items, near, far) this gives
        each object's visible fraction. Labels are not used, so items labelled 0 count too.
        Each item is cleared, drawn and read back within the box its bounding box projects to.

        Args:
            K, items, near, far: as for :meth:`render`.
        """
        K = check_intrinsics(K)
        projection = self._projection(K, near, far)
        checked = self._check_items(items)
        counts = np.zeros(len(checked), dtype=np.int64)
        ctx, prog, fbo = self._live(), self._cover, self._cover_fbo
        with ctx:
            prog["projection"].write(_gl_matrix(projection))
            fbo.use()
            ctx.enable_only(ctx.NOTHING)  # coverage needs no z-test
            for i, (mesh, pose, _) in enumerate(checked):
                box = self._box(mesh, pose, K, near)
                if box is None:
                    continue
                fbo.clear(0.0, 0.0, 0.0, 0.0, viewport=box)
                self._draw(prog, mesh.cover_vao, mesh, pose)
                cover = np.frombuffer(fbo.read(viewport=box, components=1), np.uint8)
                counts[i] = np.count_nonzero(cover)
        return counts

    # -- lifetime ------------------------------------------------------------------------------

    def release(self) -> None:
        """Free the GL objects and the context (idempotent)."""
        ctx = getattr(self, "_ctx", None)
        if ctx is None:
            return
        with ctx:
            for key in list(self._meshes):
                self._drop_mesh(key)
            for obj in (self._shadow_fbo, self._shadow_map):
                if obj is not None:
                    obj.release()
        ctx.release()
        self._ctx = None

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *exc) -> None:
        self.release()
