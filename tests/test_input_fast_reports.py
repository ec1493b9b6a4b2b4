"""The load step takes the input report once: `volume.genus0_report` in place of the genus check, and
`known_reports` handing that report to `prepare_surface`. Checked against what they replace: `topology`'s
verdict and a fresh `mesh_report` of the same arrays."""

from __future__ import annotations

import dataclasses

import nibabel as nib
import numpy as np
import pytest
import trimesh

from nestcraft.geometry.topology import face_components, topology
from nestcraft.meshcheck import mesh_report
from nestcraft.tasks.input import known_reports
from nestcraft.tasks.input.load import prepare_surface, read_structure
from nestcraft.tasks.input.volume import Volume, VolumeSelection, genus0_report, volume_surface


def _cases() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    sphere = trimesh.creation.icosphere(3)
    torus = trimesh.creation.torus(major_radius=2.0, minor_radius=0.7, major_sections=24, minor_sections=12)
    box = trimesh.creation.box()
    V, F = np.asarray(sphere.vertices, float), np.asarray(sphere.faces, np.int64)
    Vt, Ft = np.asarray(torus.vertices, float), np.asarray(torus.faces, np.int64)
    Vb, Fb = np.asarray(box.vertices, float), np.asarray(box.faces, np.int64)
    far = V + (5.0, 0.0, 0.0)
    return {
        "sphere": (V, F),
        "inward sphere": (V, F[:, ::-1]),  # closed genus 0, consistently wound: its report says volume < 0
        "torus": (Vt, Ft),
        "two spheres": (np.concatenate([V, far]), np.concatenate([F, F + len(V)])),
        "sphere and torus": (np.concatenate([V, Vt + 6.0]), np.concatenate([F, Ft + len(V)])),
        "open": (V, F[:-5]),
        "one face flipped": (V, np.concatenate([F[:1, ::-1], F[1:]])),  # passes the vertex/face count
        "unused vertices": (np.concatenate([np.zeros((3, 3)), Vb]), Fb + 3),
        "pinched": (np.concatenate([Vb, Vb[:7] + 1.0]), np.concatenate([Fb, Fb[:6] + 7])),
        "doubled face": (V, np.concatenate([F, F[:1]])),
    }


@pytest.mark.parametrize("name", list(_cases()))
def test_genus0_report_agrees_with_topology_and_is_mesh_report(name):
    V, F = _cases()[name]
    topo = topology(F, len(V))
    report = genus0_report(V, F)
    assert (report is not None) == (topo.manifold and topo.genus == 0), name
    if report is not None:
        assert dataclasses.asdict(report) == dataclasses.asdict(mesh_report(V, F))
    count = face_components(F, len(V))[0]
    assert genus0_report(V, F, components=count) == report  # the count given, as _mesh may know it


def test_known_reports_match_only_the_same_bytes():
    V, F = _cases()["sphere"]
    report = mesh_report(V, F)
    known_reports.remember(V, F, report)
    assert known_reports.recall(V.copy(), F.copy()) == report  # the same bytes, other arrays
    moved = V.copy()
    moved[7, 2] = np.nextafter(moved[7, 2], np.inf)  # one coordinate one ulp away
    assert known_reports.recall(moved, F) is None
    assert known_reports.recall(V, F[:, [0, 2, 1]]) is None
    assert known_reports.recall(V[:-1], F[F.max(axis=1) < len(V) - 1]) is None
    for k in range(known_reports.MAX_KEPT):  # only the latest few are kept
        known_reports.remember(V + k + 1.0, F, report)
    assert known_reports.recall(V, F) is None


def _blob_volume(seed: int, tmp_path) -> tuple[str, Volume]:
    """A label volume of smooth random blobs (tunnels, several pieces), written as NIfTI."""
    from scipy import ndimage as ndi

    rng = np.random.default_rng(seed)
    field = ndi.gaussian_filter(rng.random((34, 30, 26)), 2.2)
    data = np.pad(field > np.quantile(field, 0.8), 3).astype(np.uint8) * 3
    affine = np.diag([1.0, 1.0, 1.5, 1.0]) if seed % 2 else np.diag([-1.0, 1.0, 1.0, 1.0])
    path = tmp_path / f"blobs-{seed}.nii.gz"
    nib.Nifti1Image(data, affine).to_filename(path)
    return str(path), Volume(data, affine, tuple(float(v) for v in np.abs(np.diag(affine)[:3])), str(path))


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("largest", [True, False])
def test_loaded_blobs_get_the_report_a_fresh_check_gives(seed, largest, tmp_path):
    """Random blobs need closing tries (tunnels) and have several pieces: the kept surface's report, taken
    by volume_surface and handed to prepare_surface, is mesh_report's of the same arrays."""
    path, _ = _blob_volume(seed, tmp_path)
    source = {"volume": path, "labels": [3], "largest_component": largest, "closing_step_mm": 0.5}
    V, F, _ = read_structure(path, source)
    topo = topology(F, len(V))
    assert topo.manifold and topo.genus == 0
    remembered = known_reports.recall(V, F)
    assert remembered is not None
    fresh = mesh_report(V, F)
    assert dataclasses.asdict(remembered) == dataclasses.asdict(fresh)
    prepared = prepare_surface(V, F, path, meshed=True)
    assert dataclasses.asdict(prepared.report) == dataclasses.asdict(fresh)
    assert prepared.vertices is V or np.array_equal(prepared.vertices, V)


def test_a_surface_with_handles_after_every_try_still_names_its_genus(tmp_path):
    """The tries that fail go through topology as before: the error names the genus reached."""
    from nestcraft.errors import MeshError

    grid = np.stack(np.meshgrid(*(np.arange(n) for n in (40, 40, 24)), indexing="ij"), axis=-1) - (19.5, 19.5, 11.5)
    ring = np.hypot(np.hypot(grid[..., 0], grid[..., 1]) - 9.0, grid[..., 2]) <= 3.0
    volume = Volume(ring.astype(np.uint8), np.eye(4), (1.0, 1.0, 1.0), "torus.nii.gz")
    with pytest.raises(MeshError, match="genus 1"):
        volume_surface(volume, VolumeSelection(labels=(1,), max_closing_mm=1.0))


@pytest.mark.parametrize("flat_base", [None, 4.0])
def test_a_load_takes_one_report(flat_base, tmp_path, monkeypatch):
    """read_structure + prepare_surface take the input report once: in volume_surface when the surface is
    prepared as it is, in prepare_surface when a flat base is cut first (volume_surface then checks the genus
    only); the prepared surface is the same as with the genus check."""
    import nestcraft.tasks.input.load as load
    import nestcraft.tasks.input.volume as volume

    path, _ = _blob_volume(1, tmp_path)
    source = {"volume": path, "labels": [3], "flat_base_mm": flat_base}
    calls = []
    for module in (load, volume):
        monkeypatch.setattr(module, "mesh_report", lambda V, F, f=mesh_report: calls.append(len(F)) or f(V, F))
    V, F, _ = read_structure(path, source)
    taken_in_volume = len(calls)
    prepared = prepare_surface(V, F, path, meshed=load.meshed_from_volume(source))
    assert len(calls) == 1 and taken_in_volume == (0 if flat_base else 1)
    monkeypatch.setattr(volume, "genus0_report", lambda *a, **k: None)  # the genus check only, as before
    known_reports._REPORTS.clear()
    V2, F2, _ = read_structure(path, source)
    again = prepare_surface(V2, F2, path, meshed=load.meshed_from_volume(source))
    assert np.array_equal(V, V2) and np.array_equal(F, F2)
    assert dataclasses.asdict(prepared.report) == dataclasses.asdict(again.report)
