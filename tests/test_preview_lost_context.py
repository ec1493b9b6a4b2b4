"""A preview renders after another pyrender renderer of the process was deleted (which terminates the EGL display
and so loses the cached renderer's context): the renderer is made again and draws the same image."""

from __future__ import annotations

import gc

import numpy as np

from nestcraft.geometry.creation import icosphere
from nestcraft.tasks.print import preview
from nestcraft.tasks.print.preview import PreviewMesh, render


def test_a_lost_context_is_made_again():
    V, F = icosphere(2)
    V = V * 30.0
    meshes = [PreviewMesh(V, F, (0.8, 0.3, 0.2))]
    first = render(meshes, size=(160, 120))
    assert (first != first[0, 0]).any(axis=2).sum() > 1000  # the sphere is drawn
    import pyrender

    other = pyrender.OffscreenRenderer(32, 32)
    other.delete()  # pyrender's delete terminates the process's EGL display
    del other
    gc.collect()
    lost = len(preview._LOST)
    again = render(meshes, size=(160, 120))
    assert np.array_equal(again, first)
    assert len(preview._LOST) == lost + 1  # the lost renderer was set aside (never deleted) and made again
