"""Small procedural catalog entries for flow, deployment and cluster tests: seconds per cold build."""

from __future__ import annotations

from pathlib import Path

TINY = """
name: tiny
title: Tiny nesting
provenance: procedural test entry
licence: CC0
procedural: true
options: {faces: 60, size_mm: 70, clearance_mm: 1.0, seed: 0, cut_attempts: 64}
structures:
  - name: outer
    source: {procedural: superellipsoid, radii_mm: [40, 34, 30], power: [2.5, 4]}
    colour: "#e8c3a0"
  - name: inner
    source: {procedural: ellipsoid, radii_mm: [14, 12, 12], centre_mm: [0, 0, -4]}
    colour: "#6a8fd0"
groups:
  inner: {faces: 40}
"""

PEBBLE = """
name: {name}
title: One pebble
provenance: procedural test entry
licence: CC0
procedural: true
options: {{faces: 32, size_mm: 60, seed: 0}}
structures:
  - name: pebble
    source: {{procedural: ellipsoid, radii_mm: [{rx}, 16, 12], subdivisions: 2}}
    colour: "#a0b0c0"
"""


def write_tiny(folder: Path) -> Path:
    """The two-level entry `tiny` (a cut, a stability test, three pieces)."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "tiny.yaml"
    path.write_text(TINY)
    return path


def write_pebble(folder: Path, rx: float = 20.0, name: str = "pebble") -> Path:
    """The one-level entry `name` (no cut): `rx` changes its shape, hence its fingerprint."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{name}.yaml"
    path.write_text(PEBBLE.format(rx=rx, name=name))
    return path


MESH_PEBBLE = """
name: {name}
title: A pebble from a mesh file
provenance: procedural test mesh (an icosphere)
licence: CC0
options: {{faces: 32, size_mm: 60, seed: 0}}
structures:
  - name: pebble
    source: {{mesh: {name}.stl}}
    colour: "#a0b0c0"
"""


def write_mesh_pebble(folder: Path, name: str, scale: tuple[float, float, float] = (20.0, 16.0, 12.0)) -> Path:
    """An entry whose source is a small STL file next to it: rewriting the file with another `scale` is an
    edit of the source (its bytes change, the YAML does not)."""
    import numpy as np
    import trimesh

    folder.mkdir(parents=True, exist_ok=True)
    mesh = trimesh.creation.icosphere(subdivisions=2)
    mesh.vertices = np.asarray(mesh.vertices) * np.asarray(scale)
    mesh.export(folder / f"{name}.stl")
    path = folder / f"{name}.yaml"
    path.write_text(MESH_PEBBLE.format(name=name))
    return path
