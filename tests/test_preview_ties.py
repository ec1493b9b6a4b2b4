"""Previews of several meshes are drawn as one mesh in list order, so depth ties never depend on pyrender's
node order: the same meshes give the same picture."""

from __future__ import annotations

import numpy as np

from nestcraft.tasks.print.preview import PreviewMesh, merged, png, render

SQUARE = np.array([[-10.0, -10.0, 0.0], [10.0, -10.0, 0.0], [10.0, 10.0, 0.0], [-10.0, 10.0, 0.0]])
TRIANGLES = np.array([[0, 1, 2], [0, 2, 3]])
RED, BLUE = (0.9, 0.1, 0.1), (0.1, 0.1, 0.9)


def _squares(first, second) -> list[PreviewMesh]:
    return [PreviewMesh(SQUARE, TRIANGLES, first, open_shell=True),
            PreviewMesh(SQUARE + [5.0, 0.0, 0.0], TRIANGLES, second, open_shell=True)]


def test_overlapping_meshes_give_the_same_bytes_every_time():
    """Coplanar overlapping faces z-fight: which wins depends on the draw order, which for separate pyrender
    meshes follows their object ids (memory addresses): drawn as one mesh, every render is the same."""
    pictures = set()
    for k in range(8):
        _ballast = [object() for _ in range(37 * k)]  # other allocations: other ids for the scene's objects
        pictures.add(png(render(_squares(RED, BLUE), size=(160, 120), elevation_deg=60.0, fill=1.0)))
    assert len(pictures) == 1


def test_merged_keeps_face_order_and_colours():
    m = merged(_squares(RED, BLUE))
    assert m.faces.tolist() == [[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]] and m.open_shell
    assert m.face_colours.tolist() == [[230, 26, 26]] * 2 + [[26, 26, 230]] * 2
