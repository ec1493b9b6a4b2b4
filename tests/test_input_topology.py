"""tasks/input/fast_topology.topology returns the same Topology as nestcraft.geometry.topology.topology."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from nestcraft.geometry import topology as reference
from nestcraft.tasks.input import fast_topology


def _cases() -> dict[str, tuple[np.ndarray, int]]:
    sphere = trimesh.creation.icosphere(3)
    torus = trimesh.creation.torus(major_radius=2.0, minor_radius=0.7, major_sections=24, minor_sections=12)
    box = trimesh.creation.box()
    two = np.concatenate([sphere.faces, torus.faces + len(sphere.vertices)])
    pinched = np.concatenate([box.faces, box.faces[:6] + 7])  # a second box shell sharing vertex 7
    return {
        "sphere": (sphere.faces, len(sphere.vertices)),
        "torus": (torus.faces, len(torus.vertices)),
        "two components": (two, len(sphere.vertices) + len(torus.vertices)),
        "open": (sphere.faces[:-5], len(sphere.vertices)),
        "flipped face": (np.concatenate([sphere.faces[:1, ::-1], sphere.faces[1:]]), len(sphere.vertices)),
        "unused vertices": (box.faces + 3, len(box.vertices) + 10),
        "pinched": (pinched, int(pinched.max()) + 1),
        "empty": (np.zeros((0, 3), np.int64), 0),
    }


@pytest.mark.parametrize("name", list(_cases()))
def test_fast_topology_matches_geometry_topology(name):
    faces, n = _cases()[name]
    assert fast_topology.topology(faces, n) == reference.topology(faces, n)


def test_fast_topology_genus_of_a_torus_is_one():
    faces, n = _cases()["torus"]
    topo = fast_topology.topology(faces, n)
    assert topo.manifold and topo.genus == 1 and topo.components == 1
