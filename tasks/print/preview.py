"""Preview renders (PNG) of papermeshes: offscreen pyrender on EGL (Mesa llvmpipe on the CPU).

One renderer per process, behind a lock: concurrent OffscreenRenderers in two threads break EGL
(shared/notes/stack.md). Enclosing levels are cut away (`cutaway`) so the inner ones show.
"""

from __future__ import annotations

import os
import threading
from dataclasses import dataclass

import numpy as np

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

_LOCK = threading.Lock()
_RENDERER: dict[tuple[int, tuple[int, int]], object] = {}
_LOST: list = []  # renderers whose EGL context was lost


@dataclass(frozen=True)
class PreviewMesh:
    """One mesh to draw: geometry, RGB colour in 0..1, opacity."""

    vertices: np.ndarray  # (V, 3) float64
    faces: np.ndarray  # (F, 3) int64
    colour: tuple[float, float, float]
    alpha: float = 1.0
    open_shell: bool = False  # drawn from both sides (a cut-away surface shows its inside)
    face_colours: np.ndarray | None = None  # (F, 3) uint8 RGB per face, multiplied by `colour`


def hex_rgb(colour: str) -> tuple[float, float, float]:
    """'#rrggbb' to (r, g, b) in 0..1."""
    c = colour.lstrip("#")
    return tuple(int(c[i:i + 2], 16) / 255.0 for i in (0, 2, 4))


def camera_pose(centre: np.ndarray, distance: float, azimuth_deg: float, elevation_deg: float) -> np.ndarray:
    """(4, 4) camera-to-world pose looking at `centre` from the given direction (z up)."""
    az, el = np.radians(azimuth_deg), np.radians(elevation_deg)
    eye = centre + distance * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    forward = centre - eye
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right = right / np.linalg.norm(right) if np.linalg.norm(right) > 1e-9 else np.array([1.0, 0.0, 0.0])
    up = np.cross(right, forward)
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = right, up, -forward, eye
    return pose


def cutaway(meshes: list[PreviewMesh], azimuth_deg: float = 50.0) -> list[PreviewMesh]:
    """Drop the faces of every `open_shell` mesh that lie on the camera's side of a vertical plane through
    the centre of all meshes, so what they enclose is visible."""
    pts = np.concatenate([m.vertices for m in meshes])
    centre = (pts.min(axis=0) + pts.max(axis=0)) / 2
    az = np.radians(azimuth_deg)
    normal = np.array([np.cos(az), np.sin(az), 0.0])
    out = []
    for m in meshes:
        if m.open_shell:
            keep = (m.vertices[m.faces].mean(axis=1) - centre) @ normal < 0
            fc = None if m.face_colours is None else m.face_colours[keep]
            m = PreviewMesh(m.vertices, m.faces[keep], m.colour, m.alpha, True, fc)
        out.append(m)
    return out


def merged(meshes: list[PreviewMesh]) -> PreviewMesh:
    """One opaque PreviewMesh of several, their colours as per-face colours, faces in the given order (drawn
    from both sides if any was).

    pyrender draws a scene's meshes in the order of a set of nodes (object ids) with GL_LESS, so where two
    meshes tie in depth the one drawn first would win by chance; one mesh is one draw call, drawn in face
    order, so a tie goes to the earlier mesh every time.
    """
    offsets = np.cumsum([0] + [len(m.vertices) for m in meshes])
    vertices = np.concatenate([np.asarray(m.vertices, float) for m in meshes])
    faces = np.concatenate([np.asarray(m.faces, np.int64) + o for m, o in zip(meshes, offsets, strict=False)])
    colours = []
    for m in meshes:
        tint = np.asarray(m.colour, float)
        own = np.ones((len(m.faces), 3)) if m.face_colours is None else np.asarray(m.face_colours, float) / 255.0
        colours.append(np.round(255 * own * tint))
    return PreviewMesh(vertices, faces, (1.0, 1.0, 1.0), open_shell=any(m.open_shell for m in meshes),
                       face_colours=np.concatenate(colours).astype(np.uint8))


def render(meshes: list[PreviewMesh], size: tuple[int, int] = (800, 600), azimuth_deg: float = 50.0,
           elevation_deg: float = 15.0, fill: float = 1.25) -> np.ndarray:
    """(H, W, 3) uint8 image of the meshes, flat-shaded, opaque ones first; per-face colours when given.

    Default view: front-right and a little above, for RAS (x right, y anterior, z up) anatomy. `fill`: how
    much the bounding sphere's diameter exceeds the view height (> 1 crops its empty corners).
    """
    import pyrender
    import trimesh
    from OpenGL.error import GLError

    if len(meshes) > 1 and all(m.alpha >= 1.0 for m in meshes):
        meshes = [merged(meshes)]  # one draw call, in list order: the same meshes give the same picture
    pts = np.concatenate([m.vertices for m in meshes])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre, radius = (lo + hi) / 2, float(np.linalg.norm(hi - lo)) / 2
    scene = pyrender.Scene(bg_color=[1.0, 1.0, 1.0, 1.0], ambient_light=[0.3, 0.3, 0.3])
    for m in sorted(meshes, key=lambda m: -m.alpha):
        tm = trimesh.Trimesh(m.vertices, m.faces, process=False)
        material = pyrender.MetallicRoughnessMaterial(
            baseColorFactor=[*m.colour, m.alpha], metallicFactor=0.0, roughnessFactor=0.8,
            alphaMode="BLEND" if m.alpha < 1 else "OPAQUE", doubleSided=m.alpha < 1 or m.open_shell)
        if m.face_colours is None:
            scene.add(pyrender.Mesh.from_trimesh(tm, material=material, smooth=False))
            continue
        # per-face colours (times the base colour): from_trimesh drops them when given a material
        rgb = np.asarray(m.face_colours, np.float32).reshape(len(m.faces), 3) / 255.0
        primitive = pyrender.Primitive(
            positions=np.asarray(m.vertices, np.float32)[np.asarray(m.faces)].reshape(-1, 3),
            normals=np.repeat(np.asarray(tm.face_normals, np.float32), 3, axis=0),
            color_0=np.repeat(np.column_stack([rgb, np.ones(len(rgb), np.float32)]), 3, axis=0),
            material=material, mode=pyrender.constants.GLTF.TRIANGLES)
        scene.add(pyrender.Mesh([primitive]))
    yfov = np.radians(35.0)
    pose = camera_pose(centre, radius / np.sin(yfov / 2) / fill, azimuth_deg, elevation_deg)
    scene.add(pyrender.PerspectiveCamera(yfov=yfov, aspectRatio=size[0] / size[1]), pose=pose)
    scene.add(pyrender.DirectionalLight(color=np.ones(3), intensity=1.5), pose=pose)
    with _LOCK:
        key = (threading.get_ident(), size)  # an EGL context is current in the thread that made it
        renderer = _RENDERER.get(key)
        if renderer is None:
            renderer = _RENDERER[key] = pyrender.OffscreenRenderer(*size)
        try:
            colour, _ = renderer.render(scene)
        except GLError:  # its context was lost: deleting any pyrender renderer terminates the process's display
            _LOST.append(_RENDERER.pop(key))  # kept, never deleted (that would terminate the new display too)
            renderer = _RENDERER[key] = pyrender.OffscreenRenderer(*size)
            colour, _ = renderer.render(scene)  # the failed call stopped at making its context current
    return np.asarray(colour[..., :3], dtype=np.uint8)


def png(image: np.ndarray) -> bytes:
    """PNG bytes of an image, without timestamps (same pixels, same bytes)."""
    import io

    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(image).save(buf, format="PNG", optimize=False)
    return buf.getvalue()
