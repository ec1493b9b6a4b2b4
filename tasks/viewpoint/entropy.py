"""Viewpoint step (paper step d): viewpoint entropy (Vázquez et al. 2001) ranks views of an inner level.

H(v) = -sum_i (A_i / A_t) log2(A_i / A_t) over the projected areas A_i of the faces visible from v, with the
background as one more "face" and A_t the whole image (normalised by the total, not by an L2 norm as the
paper's code did). Areas come from an offscreen face-id render: each face is drawn flat in a colour that
encodes its index, so pixel counts are projected visible areas. One renderer per process, behind a lock.
"""

from __future__ import annotations

import os
import threading
import time
from dataclasses import dataclass

import numpy as np
import xarray as xr

from nestcraft.caching import step_task
from nestcraft.geometry.measure import face_areas
from nestcraft.geometry.topology import join_meshes
from nestcraft.store import Store
from nestcraft.workers import run_logger

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

_LOCK = threading.Lock()
_RENDERERS: dict[tuple[int, int], object] = {}
FOV_DEG = 30.0


def fibonacci_sphere(n: int) -> np.ndarray:
    """(n, 3) unit directions spread evenly over the sphere (golden-angle spiral)."""
    i = np.arange(n, dtype=np.float64) + 0.5
    z = 1.0 - 2.0 * i / n
    r = np.sqrt(np.clip(1.0 - z * z, 0.0, None))
    phi = i * np.pi * (3.0 - np.sqrt(5.0))
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def area_centroid(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(3,) area-weighted centre of a triangle surface."""
    area = face_areas(vertices, faces)
    return (np.asarray(vertices, np.float64)[faces].mean(axis=1) * area[:, None]).sum(axis=0) / area.sum()


def look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """(4, 4) camera-to-world pose at `eye` looking at `target` (OpenGL: camera looks down -z)."""
    forward = target - eye
    forward = forward / np.linalg.norm(forward)
    helper = np.array([0.0, 0.0, 1.0]) if abs(forward[2]) < 0.9 else np.array([0.0, 1.0, 0.0])
    right = np.cross(forward, helper)
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = right, up, -forward, eye
    return pose


_PERM = np.random.default_rng(20010901).permutation(256)  # fixed: a non-linear check survives no blend


def _check_byte(r: np.ndarray, g: np.ndarray) -> np.ndarray:
    return _PERM[(r + _PERM[g]) & 255]


def encode_ids(ids: np.ndarray) -> np.ndarray:
    """(N, 4) uint8 RGBA codes of face ids 1..65535: id in R and G, a check byte in B.

    pyrender renders offscreen with 4x multisampling, so silhouette pixels are blends of two codes; the
    check byte rejects (almost all) of those instead of miscounting them as some other face.
    """
    r, g = ids & 255, (ids >> 8) & 255
    return np.stack([r, g, _check_byte(r, g), np.full_like(ids, 255)], axis=1).astype(np.uint8)


def decode_ids(image: np.ndarray) -> np.ndarray:
    """(H, W) face ids from a rendered code image: 0 background, -1 blended (rejected) pixels."""
    r, g, b = (image[..., k].astype(np.int64) for k in range(3))
    ids = r | (g << 8)
    valid = _check_byte(r, g) == b
    background = (r == 0) & (g == 0) & (b == 0)
    return np.where(background, 0, np.where(valid & (ids > 0), ids, -1))


_RG = np.arange(1 << 16)
_CODE_B = _check_byte(_RG & 255, _RG >> 8).astype(np.uint8)  # per R | G << 8: the blue byte of a valid code
_CODE_B[0] = 0  # R = G = 0 is the background only when B is 0 too (black, as cleared)


def count_ids(images: np.ndarray, n_faces: int) -> np.ndarray:
    """(N, n_faces + 1) int64 pixels per face id (column 0: background) of code images (N, H, W, 3) uint8.

    The counts of `decode_ids` (blended pixels and ids past `n_faces` left out), from two 64 K-entry tables
    indexed by R | G << 8 (the valid blue byte; the bin) instead of per-pixel int64 arithmetic, all images in
    one `bincount`.
    """
    n = len(images)
    flat = np.ascontiguousarray(images).reshape(n, -1, 3)
    rg = flat[..., 0].astype(np.uint16)
    rg |= flat[..., 1].astype(np.uint16) << 8
    bins = np.minimum(_RG, n_faces + 1)  # id -> its column; ids past n_faces -> the dropped column n_faces + 1
    column = bins[rg]
    column[_CODE_B[rg] != flat[..., 2]] = n_faces + 1  # blended (or unknown) codes
    column += (np.arange(n) * (n_faces + 2))[:, None]
    counts = np.bincount(column.ravel(), minlength=n * (n_faces + 2)).reshape(n, n_faces + 2)
    return counts[:, :-1]


def _face_id_scene(vertices: np.ndarray, faces: np.ndarray):
    import pyrender
    import trimesh

    n = len(faces)
    if n > 65535:
        raise ValueError(f"face-id render supports up to 65535 faces, got {n}")
    colours = encode_ids(np.repeat(np.arange(1, n + 1), 3))
    mesh = trimesh.Trimesh(vertices[faces].reshape(-1, 3), np.arange(3 * n).reshape(-1, 3),
                           vertex_colors=colours, process=False)
    scene = pyrender.Scene(bg_color=[0, 0, 0, 0], ambient_light=[1.0, 1.0, 1.0])
    scene.add(pyrender.Mesh.from_trimesh(mesh, smooth=False))
    return scene


def _read_colour(renderer) -> tuple[np.ndarray, None]:
    """pyrender's `Renderer._read_main_framebuffer` (0.1.45) for an RGB render, without the depth buffer
    (its resolve, read-back and linearisation: a fifth of a face-id render's CPU): the same colour pixels."""
    from OpenGL import GL

    width, height = renderer._main_fb_dims
    GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, renderer._main_fb_ms)
    GL.glBindFramebuffer(GL.GL_DRAW_FRAMEBUFFER, renderer._main_fb)
    GL.glBlitFramebuffer(0, 0, width, height, 0, 0, width, height, GL.GL_COLOR_BUFFER_BIT, GL.GL_LINEAR)
    GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, renderer._main_fb)
    buf = GL.glReadPixels(0, 0, width, height, GL.GL_RGB, GL.GL_UNSIGNED_BYTE)
    return np.flip(np.frombuffer(buf, dtype=np.uint8).reshape((height, width, 3)), axis=0), None


def colour_renderer(size: int):
    """A pyrender offscreen renderer of `size` x `size` RGB images whose renders return (colour, None): the
    depth buffer is never read (only this module's renderers are changed, not pyrender's class)."""
    import pyrender

    renderer = pyrender.OffscreenRenderer(size, size)
    inner = renderer._renderer
    inner._read_main_framebuffer = lambda scene, flags: _read_colour(inner)
    return renderer


def face_areas_per_view(vertices: np.ndarray, faces: np.ndarray, directions: np.ndarray, size: int = 256
                        ) -> np.ndarray:
    """(N, F + 1) visible projected area (pixels) of each face from each direction; column 0 = background.

    Blended silhouette pixels (multisampling) are left out of every count.

    The camera sits on the ray from the area centroid along each direction, far enough that the bounding
    sphere fills the view, and looks back at the centroid.
    """
    import pyrender

    centre = area_centroid(vertices, faces)
    radius = float(np.linalg.norm(vertices - centre, axis=1).max())
    distance = radius / np.sin(np.radians(FOV_DEG) / 2) * 1.05
    scene = _face_id_scene(vertices, faces)
    camera = scene.add(pyrender.PerspectiveCamera(yfov=np.radians(FOV_DEG), znear=distance * 0.01,
                                                  zfar=distance * 4))
    counts = np.zeros((len(directions), len(faces) + 1), dtype=np.int64)
    with _LOCK:
        key = (threading.get_ident(), size)  # an EGL context is current in the thread that made it
        renderer = _RENDERERS.get(key)
        if renderer is None:
            renderer = _RENDERERS[key] = colour_renderer(size)
        for k, d in enumerate(np.asarray(directions, float)):
            scene.set_pose(camera, look_at(centre + distance * d, centre))
            colour, _ = renderer.render(scene, flags=pyrender.RenderFlags.FLAT)
            counts[k] = count_ids(colour[None], len(faces))[0]
    return counts


def viewpoint_entropy(areas: np.ndarray) -> np.ndarray:
    """Entropy (bits) of each row of projected areas, normalised by the row total (background included)."""
    a = np.atleast_2d(np.asarray(areas, dtype=np.float64))
    p = a / a.sum(axis=1, keepdims=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = np.where(p > 0, -p * np.log2(p), 0.0)
    return terms.sum(axis=1)


@dataclass(frozen=True)
class ViewRanking:
    """Candidate view directions, best first, with their entropies."""

    directions: np.ndarray  # (N, 3) unit vectors from the level's centre towards the camera
    entropy: np.ndarray  # (N,) bits
    centre: np.ndarray  # (3,) area centroid of the level


def rank_views(vertices: np.ndarray, faces: np.ndarray, n_views: int = 256, size: int = 256) -> ViewRanking:
    """All `n_views` Fibonacci directions ranked by viewpoint entropy (stable order on ties)."""
    directions = fibonacci_sphere(n_views)
    entropy = viewpoint_entropy(face_areas_per_view(vertices, faces, directions, size))
    order = np.lexsort((np.arange(n_views), -np.round(entropy, 9)))
    return ViewRanking(directions[order], entropy[order], area_centroid(vertices, faces))


# -- Prefect task ---------------------------------------------------------------------------------------------


@step_task("viewpoint", version="1")
def rank_level_views(name: str, child_refs: list[str], n_views: int, store_url: str, size: int = 256) -> dict:
    """Rank the views of a level's children (together) by viewpoint entropy; store the ranking."""
    logger = run_logger()
    store = Store(store_url)
    V, F = join_meshes(map(store.get_mesh, child_refs))
    t0 = time.perf_counter()
    ranking = rank_views(V, F, n_views, size)
    seconds = time.perf_counter() - t0
    ds = xr.Dataset({"direction": (("view", "xyz"), ranking.directions), "entropy": (("view",), ranking.entropy),
                     "centre": (("xyz",), ranking.centre)}, attrs={"step": "viewpoint", "level": name})
    ref, created = store.put("viewpoint", ds)
    logger.info("%s: %d views ranked in %.2f s; best %s (%.3f bits), worst %.3f bits", name, n_views, seconds,
                np.round(ranking.directions[0], 3).tolist(), ranking.entropy[0], ranking.entropy[-1])
    return {"ref": ref, "created": [ref] if created else [], "seconds": seconds,
            "best": ranking.directions[0].tolist(), "entropy": float(ranking.entropy[0])}
