"""nestcraft.geometry.topology.topology on surfaces whose facts are known (the load step's genus check)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from nestcraft.geometry.topology import topology


def _cases() -> dict[str, tuple[np.ndarray, int, dict]]:
    sphere = trimesh.creation.icosphere(3)
    torus = trimesh.creation.torus(major_radius=2.0, minor_radius=0.7, major_sections=24, minor_sections=12)
    box = trimesh.creation.box()
    two = np.concatenate([sphere.faces, torus.faces + len(sphere.vertices)])
    pinched = np.concatenate([box.faces, box.faces[:6] + 7])  # a second box shell sharing vertex 7
    closed = dict(closed=True, oriented=True, manifold=True)
    return {
        "sphere": (sphere.faces, len(sphere.vertices), dict(closed, components=1, genus=0, euler=2)),
        "torus": (torus.faces, len(torus.vertices), dict(closed, components=1, genus=1, euler=0)),
        "two components": (two, len(sphere.vertices) + len(torus.vertices), dict(closed, components=2, genus=1)),
        "open": (sphere.faces[:-5], len(sphere.vertices), dict(closed=False, manifold=False)),
        "flipped face": (np.concatenate([sphere.faces[:1, ::-1], sphere.faces[1:]]), len(sphere.vertices),
                         dict(closed=True, oriented=False, manifold=False)),
        "unused vertices": (box.faces + 3, len(box.vertices) + 10, dict(closed, components=1, genus=0, euler=2)),
        "pinched": (pinched, int(pinched.max()) + 1, dict(manifold=False)),
    }


@pytest.mark.parametrize("name", list(_cases()))
def test_topology_facts(name):
    faces, n, facts = _cases()[name]
    topo = topology(np.asarray(faces, np.int64), n)
    assert {k: getattr(topo, k) for k in facts} == facts


def test_empty_surface():
    topo = topology(np.zeros((0, 3), np.int64), 0)
    assert topo.components == 0 and topo.euler == 0
