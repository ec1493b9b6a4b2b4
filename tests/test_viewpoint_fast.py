"""The faster face-id counting gives the former counts: `count_ids` equals per-image `decode_ids` + bincount
(kept here as the reference) on images with blends, unknown codes, ids past the mesh and black with a blue
byte; the colour-only renderer gives pyrender's colour pixels bit for bit; `face_areas_per_view` equals the
former loop (pyrender's own renderer, the reference decode) on a sphere and a box seen from many sides."""

from __future__ import annotations

import threading

import numpy as np
import pyrender
import pytest
import trimesh

from nestcraft.tasks.viewpoint import entropy
from nestcraft.tasks.viewpoint.entropy import (
    colour_renderer,
    count_ids,
    decode_ids,
    encode_ids,
    face_areas_per_view,
    fibonacci_sphere,
    look_at,
)
from tests.conftest import icosphere


def ref_counts(image: np.ndarray, n_faces: int) -> np.ndarray:
    """The former per-view count: decoded ids, the valid ones up to `n_faces`, one bincount."""
    ids = decode_ids(image)
    ids = ids[(ids >= 0) & (ids <= n_faces)]
    return np.bincount(ids, minlength=n_faces + 1)


_PYRENDER: dict[int, pyrender.OffscreenRenderer] = {}  # never deleted: pyrender's EGL delete ends the display
_KEPT: list = []  # the test's own colour renderers, kept alive for the same reason (later tests render in this process)


def pyrender_renderer(size: int) -> pyrender.OffscreenRenderer:
    """pyrender's own offscreen renderer of `size` x `size` (one per size for the module's tests)."""
    if size not in _PYRENDER:
        _PYRENDER[size] = pyrender.OffscreenRenderer(size, size)
    return _PYRENDER[size]


def ref_areas(vertices: np.ndarray, faces: np.ndarray, directions: np.ndarray, size: int) -> np.ndarray:
    """The former `face_areas_per_view`: pyrender's renderer (colour and depth read), `ref_counts`."""
    centre = entropy.area_centroid(vertices, faces)
    radius = float(np.linalg.norm(vertices - centre, axis=1).max())
    distance = radius / np.sin(np.radians(entropy.FOV_DEG) / 2) * 1.05
    scene = entropy._face_id_scene(vertices, faces)
    camera = scene.add(pyrender.PerspectiveCamera(yfov=np.radians(entropy.FOV_DEG), znear=distance * 0.01,
                                                  zfar=distance * 4))
    renderer = pyrender_renderer(size)
    out = []
    for d in directions:
        scene.set_pose(camera, look_at(centre + distance * d, centre))
        colour, depth = renderer.render(scene, flags=pyrender.RenderFlags.FLAT)
        assert depth is not None  # pyrender's own read, depth included
        out.append(ref_counts(colour, len(faces)))
    return np.array(out)


@pytest.mark.parametrize("n_faces", [1, 150, 300, 70000])
def test_count_ids_equals_decode(n_faces):
    rng = np.random.default_rng(n_faces)
    codes = encode_ids(np.arange(1, 600))[:, :3]
    images = codes[rng.integers(0, len(codes), (12, 40, 30))]
    noise = rng.integers(0, 256, images.shape, dtype=np.uint8)
    blend = rng.random(images.shape[:3]) < 0.2
    images[blend] = noise[blend]  # blends and unknown codes
    images[rng.random(images.shape[:3]) < 0.3] = 0  # background
    images[:, :2, :2] = [0, 0, 7]  # black with a blue byte: rejected, not background
    images[:, -1, -1] = [0, 0, entropy._check_byte(np.array(0), np.array(0))]  # "valid" id 0: rejected too
    got = count_ids(images, n_faces)
    want = np.array([ref_counts(im, n_faces) for im in images])
    assert got.dtype == np.int64 and got.shape == (12, n_faces + 1)
    assert np.array_equal(got, want)
    assert want[:, 0].sum() > 0 and want[:, 1:].sum() > 0  # both background and faces counted
    flipped = np.flip(images, axis=1)  # a non-contiguous view, as pyrender returns
    assert np.array_equal(count_ids(flipped, n_faces), want)


def test_colour_renderer_gives_pyrenders_pixels():
    V, F = icosphere(2, 5.0)
    ours, theirs = colour_renderer(96), pyrender_renderer(96)
    _KEPT.append(ours)  # never deleted: deleting a pyrender renderer terminates the process's EGL display
    scenes, cameras = [], []
    for _ in range(2):  # a scene's meshes are bound to one context: one scene per renderer
        scenes.append(entropy._face_id_scene(V, F))
        cameras.append(scenes[-1].add(pyrender.PerspectiveCamera(yfov=np.radians(30.0), znear=0.2, zfar=80.0)))
    for d in fibonacci_sphere(6):
        for scene, camera in zip(scenes, cameras, strict=True):
            scene.set_pose(camera, look_at(20.0 * d, np.zeros(3)))
        colour, depth = ours.render(scenes[0], flags=pyrender.RenderFlags.FLAT)
        want, _ = theirs.render(scenes[1], flags=pyrender.RenderFlags.FLAT)
        assert depth is None
        assert colour.shape == want.shape == (96, 96, 3) and np.array_equal(colour, want)
        assert len(np.unique(decode_ids(colour))) > 10  # many faces seen, not a blank image


@pytest.mark.parametrize("shape", ["sphere", "box"])
def test_face_areas_per_view_equals_former(shape):
    if shape == "sphere":
        V, F = icosphere(2, 3.0, (1.0, -2.0, 0.5))
    else:
        box = trimesh.creation.box(extents=(2.0, 1.0, 3.0))
        V, F = np.asarray(box.vertices), np.asarray(box.faces)
    directions = fibonacci_sphere(24)
    got = face_areas_per_view(V, F, directions, 64)
    want = ref_areas(V, F, directions, 64)
    assert got.dtype == want.dtype and np.array_equal(got, want)
    assert (got[:, 1:] > 0).sum(axis=1).min() >= 2  # every view sees faces


def test_renderers_are_per_thread():
    V, F = icosphere(1, 2.0)
    face_areas_per_view(V, F, fibonacci_sphere(2), 32)
    assert (threading.get_ident(), 32) in entropy._RENDERERS
