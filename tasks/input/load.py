"""Input step (paper step a): read a structure from a mesh file or a segmentation volume, check it, store it.

Meshes (STL, OBJ, PLY, OFF, GLB) are read with trimesh (plain OFF, PLY and binary STL files by
`geometry.mesh_io`, which gives trimesh's arrays without importing it), welded, and checked: components, holes,
non-manifold edges, genus, volume, self-intersections. Small holes are closed (and reported); a mesh with large holes,
non-manifold edges, NaN coordinates or no faces is refused with an error naming the file and the problem.
"""

from __future__ import annotations

import dataclasses
import hashlib
import warnings
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from nestcraft.caching import step_task
from nestcraft.errors import InputError, MeshError
from nestcraft.geometry.measure import face_cross, signed_volume
from nestcraft.geometry.mesh_io import MESH_SUFFIXES, mesh_suffix, read_plain_mesh
from nestcraft.geometry.topology import unique_edges, weld
from nestcraft.hashing import file_digest
from nestcraft.meshcheck import MeshReport, mesh_report
from nestcraft.store import Store, canonical_json
from nestcraft.tasks.input import known_reports
from nestcraft.tasks.input.sniff import check_binary_stl, check_not_other_format, check_off_counts
from nestcraft.tolerances import TOL
from nestcraft.workers import run_logger

if TYPE_CHECKING:  # trimesh and xarray load at first use: a plain mesh file needs no trimesh at all
    import xarray as xr

SMALL_HOLE_FRAC = 0.15  # a hole is "small" (closed automatically) if its perimeter is under 15 % of the diagonal
_BEM_SURFACE_NAMES = {1: "inner skull", 3: "outer skull", 4: "outer skin"}  # mne FIFFV_BEM_SURF_ID_* ids


def read_mesh(path: str | Path, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Read a triangle mesh file into (vertices (V,3) float64, faces (F,3) int64), unwelded.

    STL, OBJ, PLY, OFF, GLB/glTF are read with trimesh; GIFTI surfaces (`.gii`, gzipped `.gii.gz`) with nibabel,
    coordinates taken as millimetres (the GIFTI convention; a coordinate-system transform in the file is not
    applied); MNE BEM surface files (`.fif`) with `mne.read_bem_surfaces`, whose metres are converted to
    **millimetres inside the reader** (x 1000), so their catalog `scale` stays 1. A FIF must hold exactly one
    surface. `scale` multiplies the result for every format.

    Raises InputError naming the file for a missing, unreadable, truncated or empty file, a file with no
    surface (or, for FIF, several), or NaN coordinates.
    """
    path = Path(path)
    if not path.exists():
        raise InputError("file not found", str(path))
    if path.is_dir():
        raise InputError("is a folder, not a mesh file", str(path))
    suffix = mesh_suffix(path)
    if suffix not in MESH_SUFFIXES:
        raise InputError(
            f"unsupported mesh format {suffix!r} (expected one of {', '.join(sorted(MESH_SUFFIXES))})", str(path)
        )
    if path.stat().st_size == 0:
        raise InputError("file is empty", str(path))
    check_not_other_format(path, suffix)
    if suffix in (".gii", ".gii.gz"):
        vertices, faces = _read_gifti(path, gzipped=suffix == ".gii.gz")
    elif suffix == ".fif":
        vertices, faces = _read_bem_fif(path)
    else:
        vertices, faces = _read_trimesh(path, suffix)
    with np.errstate(all="ignore"):  # NaN or huge coordinates are reported below, not warned about
        vertices = vertices * scale
    if len(faces) == 0 or len(vertices) == 0:
        raise InputError(f"mesh is empty (no faces in this {suffix[1:].upper()} file: truncated, or not a "
                         "mesh?)", str(path))
    bad = ~np.isfinite(vertices).all(axis=1)
    if bad.any():
        raise InputError(
            f"{int(bad.sum())} vertices have NaN or infinite coordinates (first: vertex {int(np.flatnonzero(bad)[0])})",
            str(path),
        )
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise InputError("faces index vertices that do not exist (truncated file?)", str(path))
    return vertices, faces


def _read_trimesh(path: Path, suffix: str) -> tuple[np.ndarray, np.ndarray]:
    """STL/OBJ/PLY/OFF/GLB via trimesh, without processing (no welding, no reordering); a plain OFF, PLY or
    binary STL by `read_plain_mesh`, which gives the same arrays without importing trimesh."""
    if suffix == ".stl":
        check_binary_stl(path)
    if suffix == ".off":
        check_off_counts(path)
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # corrupt files make numpy and trimesh warn before they raise
        plain = read_plain_mesh(path, suffix)
    if plain is not None:
        return plain
    import trimesh

    try:
        with np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore")  # corrupt files make numpy and trimesh warn before they raise
            loaded = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many kinds for corrupt files
        raise InputError(f"unreadable {suffix[1:].upper()} file: {type(exc).__name__}: {exc}", str(path)) from None
    if not isinstance(loaded, trimesh.Trimesh):
        raise InputError("file holds no triangle mesh", str(path))
    return np.asarray(loaded.vertices, dtype=np.float64), np.asarray(loaded.faces, dtype=np.int64).reshape(-1, 3)


def _read_gifti(path: Path, gzipped: bool) -> tuple[np.ndarray, np.ndarray]:
    """The one POINTSET (mm) and TRIANGLE data array of a GIFTI surface file."""
    import gzip
    import zlib

    import nibabel as nib

    raw = path.read_bytes()
    if gzipped:
        try:
            raw = gzip.decompress(raw)
        except (OSError, EOFError, zlib.error) as exc:  # gzip.BadGzipFile is an OSError; EOFError: truncated
            raise InputError(f"unreadable gzipped GIFTI file: {type(exc).__name__}: {exc}", str(path)) from None
    try:
        image = nib.GiftiImage.from_bytes(raw)
    except Exception as exc:  # expat, nibabel and numpy errors for malformed XML or data arrays
        raise InputError(f"unreadable GIFTI file: {type(exc).__name__}: {exc}", str(path)) from None
    codes = nib.nifti1.intent_codes
    points = [d for d in image.darrays if d.intent == codes.code["pointset"]]
    triangles = [d for d in image.darrays if d.intent == codes.code["triangle"]]
    if len(points) != 1 or len(triangles) != 1:
        found = ", ".join(str(codes.niistring[d.intent]) for d in image.darrays) or "no data arrays"
        raise InputError(
            f"not a GIFTI surface: expected one NIFTI_INTENT_POINTSET and one NIFTI_INTENT_TRIANGLE "
            f"array, found {found}",
            str(path),
        )
    vertices, faces = np.asarray(points[0].data), np.asarray(triangles[0].data)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or faces.ndim != 2 or faces.shape[1] != 3:
        raise InputError(
            f"GIFTI arrays have shapes {vertices.shape} (points) and {faces.shape} (triangles); "
            "expected (V, 3) and (F, 3)",
            str(path),
        )
    return vertices.astype(np.float64), faces.astype(np.int64)


def _read_bem_fif(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """The single BEM surface of an MNE FIF file, converted from metres to millimetres."""
    import mne

    try:  # topology is checked by prepare_surface, with nestcraft's own messages
        surfaces = mne.read_bem_surfaces(path, on_defects="ignore", verbose="error")
    except Exception as exc:  # mne raises ValueError/KeyError/OSError for non-BEM, corrupt or truncated FIF
        raise InputError(
            f"no readable BEM surface in this FIF file (mne.read_bem_surfaces: {type(exc).__name__}: {exc})", str(path)
        ) from None
    if len(surfaces) != 1:
        names = [f"{_BEM_SURFACE_NAMES.get(int(s['id']), 'unknown')} (id {int(s['id'])})" for s in surfaces]
        raise InputError(
            f"FIF file holds {len(surfaces)} BEM surfaces, expected exactly one: {', '.join(names) or 'none'}; "
            "write each to its own file (mne.write_bem_surfaces)",
            str(path),
        )
    surface = surfaces[0]
    return np.asarray(surface["rr"], dtype=np.float64) * 1000.0, np.asarray(surface["tris"], dtype=np.int64)


def boundary_loops(faces: np.ndarray) -> list[np.ndarray]:
    """Vertex loops of the boundary edges (edges used by exactly one face), each in walking order.

    Edges are consumed one by one, so a vertex where two holes touch (a pinch) is handled correctly.
    """
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    key = np.sort(edges, axis=1)
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    boundary = edges[counts[inverse.ravel()] == 1]  # oriented as in their face
    outgoing: dict[int, list[int]] = {}
    for a, b in boundary.tolist():
        outgoing.setdefault(a, []).append(b)
    loops = []
    for start in sorted(outgoing):
        while outgoing.get(start):
            loop, v = [start], outgoing[start].pop(0)
            while v != start and outgoing.get(v):
                loop.append(v)
                v = outgoing[v].pop(0)
            loops.append(np.array(loop, dtype=np.int64))
    return loops


def close_small_holes(vertices: np.ndarray, faces: np.ndarray, max_perimeter: float
                      ) -> tuple[np.ndarray, np.ndarray, int, list[float]]:
    """Fan-fill boundary loops with perimeter <= max_perimeter around their centroid.

    Returns (vertices, faces, n_closed, perimeters of the loops left open).
    """
    loops = boundary_loops(faces)
    new_v, new_f, closed, left = [vertices], [faces], 0, []
    n = len(vertices)
    for loop in loops:
        ring = vertices[loop]
        perimeter = float(np.linalg.norm(ring - np.roll(ring, -1, axis=0), axis=1).sum())
        if perimeter > max_perimeter or len(loop) < 3:
            left.append(perimeter)
            continue
        centre = ring.mean(axis=0, keepdims=True)
        # Boundary edges run a->b in their face; the fill face must run b->a to keep orientation.
        a, b = loop, np.roll(loop, -1)
        new_f.append(np.stack([b, a, np.full_like(a, n)], axis=1))
        new_v.append(centre)
        n += 1
        closed += 1
    return np.concatenate(new_v), np.concatenate(new_f), closed, left


def read_structure(path: str | Path | None, source: dict) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Vertices, faces and notes of one catalog source: a mesh file, a selection from a volume, or a
    procedural shape (no file: `path` is unused, the parameters are all in `source`)."""
    if "procedural" in source:
        from nestcraft.tasks.input.procedural import source_surface

        vertices, faces = source_surface(source)
        return vertices, faces, []
    if "volume" not in source:
        vertices, faces = read_mesh(path, scale=float(source.get("scale", 1.0)))
        notes = []
        if source.get("closing_mm") or source.get("grow_mm"):
            vertices, faces, note = remesh_by_volume(vertices, faces, source, str(path))
            notes.append(note)
    else:
        from nestcraft.tasks.input.volume import VolumeSelection, read_volume, volume_surface

        selection = {k: v for k, v in source.items() if k != "flat_base_mm"}
        vertices, faces, report = volume_surface(read_volume(path), _selection(selection, VolumeSelection),
                                                 keep_report=meshed_from_volume(source))
        notes = [f"closing raised to {report.closing_mm:g} mm to reach genus 0"] if report.closing_tries > 1 else []
    if source.get("flat_base_mm"):
        vertices, faces = flat_base(vertices, faces, float(source["flat_base_mm"]), str(path))
        notes.append(f"cut flat {float(source['flat_base_mm']):g} mm above its lowest point")
    return vertices, faces, notes


def remesh_by_volume(vertices: np.ndarray, faces: np.ndarray, source: dict, where: str
                     ) -> tuple[np.ndarray, np.ndarray, str]:
    """A mesh source's `closing_mm` and `grow_mm` through the volume pipeline: the mesh is first welded and
    checked like any input (`prepare_surface`: an STL's triangle soup, small holes), then voxelized at
    `voxel_mm`, closed (folds such as sulci filled), offset, and meshed again at genus 0."""
    from nestcraft.tasks.input.volume import VolumeSelection, volume_surface
    from nestcraft.tasks.input.voxelize import voxelize

    closing, grow = float(source.get("closing_mm") or 0.0), float(source.get("grow_mm") or 0.0)
    pitch = float(source.get("voxel_mm") or 1.0)
    surface = prepare_surface(vertices, faces, where)
    volume = voxelize(surface.vertices, surface.faces, pitch, margin_mm=max(grow, 0.0) + closing, source=where)
    selection = VolumeSelection(above=0.5, fill="3d", closing_mm=closing, max_closing_mm=max(closing, 12.0),
                                grow_mm=grow)
    V, F, report = volume_surface(volume, selection, keep_report=meshed_from_volume(source))
    note = (f"voxelized at {pitch:g} mm, closed by {report.closing_mm:g} mm, grown by {grow:g} mm: "
            f"{report.volume_ml:.1f} ml")
    return V, F, note


def flat_base(vertices: np.ndarray, faces: np.ndarray, height_mm: float, source: str = "mesh"
              ) -> tuple[np.ndarray, np.ndarray]:
    """The closed surface cut by the horizontal plane `height_mm` above its lowest point, the part above
    kept and capped flat (manifold3d, double precision): a base for the model to stand on, e.g. for a
    head that ends in a rounded neck."""
    from nestcraft.geometry.solids import to_manifold  # manifold3d: only for a flat base

    V, F = np.asarray(vertices, float), np.asarray(faces, np.int64)
    solid = to_manifold(V, F, f"{source} (flat base)", double=True)
    z0 = float(V[:, 2].min()) + height_mm
    if z0 >= float(V[:, 2].max()):
        raise MeshError(f"flat_base_mm {height_mm:g} is not below the top of the surface "
                        f"({float(np.ptp(V[:, 2])):.4g} mm high)", source)
    parts = solid.trim_by_plane((0.0, 0.0, 1.0), z0).decompose()
    kept = max(parts, key=lambda m: m.volume())  # a cut through two legs keeps the larger part
    mesh = kept.to_mesh64()
    return np.asarray(mesh.vert_properties, float)[:, :3], np.asarray(mesh.tri_verts, np.int64)


def _selection(options: dict, cls):
    """A tasks.volume.VolumeSelection from the catalog's (JSON) form of a selection."""
    kw = {k: (tuple(v) if isinstance(v, list) else v) for k, v in options.items() if k != "volume"}
    if kw.get("inside") is not None:
        kw["inside"] = _selection(kw["inside"], cls)
    return cls(**kw)


def _point(p: np.ndarray) -> str:
    return "(" + ", ".join(f"{x:.4g}" for x in p) + ")"


@dataclasses.dataclass(frozen=True)
class LoadedSurface:
    """A checked structure surface in millimetres and what was done to it."""

    vertices: np.ndarray  # (V, 3) float64, mm
    faces: np.ndarray  # (F, 3) int64, outward
    report: MeshReport
    repairs: tuple[str, ...]


def prepare_surface(vertices: np.ndarray, faces: np.ndarray, source: str, allow_open: bool = False,
                    meshed: bool = False) -> LoadedSurface:
    """Weld, close small holes, orient outward and check: the mesh must end up closed and 2-manifold
    (or, with `allow_open`, 2-manifold with its large holes left open).

    `meshed`: the surface is `volume_surface`'s as it returned it (welded at the default tolerance of a box
    at least as large, closed, oriented, 2-manifold, positive volume), so the weld and the winding repairs,
    which would leave it unchanged, are skipped (0.35 + 0.37 CPU s on Colin27's 372 k-face head); the checks
    and the report are the same, and it is the one `volume_surface` already took of these very bytes when
    there is one (`known_reports`: 1.9 CPU s on the head). A surface that turns out not closed, consistently
    wound and outward is prepared in full after all, so a wrong `meshed` costs time, never a wrong surface."""
    vertices = np.asarray(vertices, np.float64)
    faces = np.asarray(faces, np.int64)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or faces.ndim != 2 or faces.shape[1] != 3:
        raise InputError(f"expected (V, 3) vertices and (F, 3) triangles, got {vertices.shape} and {faces.shape}",
                         source)
    if len(faces) == 0:
        raise InputError("mesh is empty (no faces)", source)
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise InputError(f"faces index vertices that do not exist (0 to {len(vertices) - 1} exist)", source)
    if not np.isfinite(vertices).all():
        raise InputError("vertices have NaN or infinite coordinates", source)
    with np.errstate(all="ignore"):  # a degenerate mesh is refused below in words, without numpy's warnings
        return _prepare(vertices, faces, source, allow_open, meshed)


def meshed_from_volume(source: dict) -> bool:
    """Whether `read_structure` returns this source's surface as `volume_surface` made it (a volume, or a mesh
    remeshed through one for its closing or growing, with no flat base cut afterwards)."""
    if "procedural" in source or source.get("flat_base_mm"):
        return False
    return "volume" in source or bool(source.get("closing_mm") or source.get("grow_mm"))


def _prepare(vertices: np.ndarray, faces: np.ndarray, source: str, allow_open: bool, meshed: bool = False
             ) -> LoadedSurface:
    given = (vertices, faces)
    diag = float(np.linalg.norm(np.ptp(vertices, axis=0)))
    if not diag > 0:
        raise MeshError("mesh is degenerate (all vertices coincide)", source)
    area2 = np.linalg.norm(face_cross(vertices, faces), axis=1)  # geometry's cross: np.cross's bits, faster
    degenerate = np.flatnonzero(area2 <= (TOL.weld_frac * diag) ** 2)
    if len(degenerate) == len(faces):
        raise MeshError(f"mesh is degenerate: all {len(faces)} faces have zero area (collinear or coincident "
                        "vertices)", source)
    if not meshed:  # a meshed volume's vertices are already further apart than this tolerance
        vertices, faces = weld(vertices, faces, TOL.weld_frac * diag)
    if len(faces) == 0:
        raise InputError("mesh is empty after removing degenerate faces", source)
    repairs: list[str] = []
    if len(degenerate):
        repairs.append(f"dropped {len(degenerate)} degenerate (zero-area) faces: "
                       + ", ".join(f"face {i}" for i in degenerate[:5]) + (" ..." if len(degenerate) > 5 else ""))
    if meshed:  # the report first: if it confirms the promise, the edge checks below would change nothing
        report = known_reports.recall(vertices, faces) or mesh_report(vertices, faces)  # volume_surface took it
        if report.closed_manifold and report.consistently_oriented and report.volume > 0:
            return LoadedSurface(vertices, faces, report, tuple(repairs))
    edges, _, counts = unique_edges(faces)  # topology first; the full report (self-intersections) once, at the end
    if (counts > 2).any():
        shown = "; ".join(f"{_point(vertices[a])}-{_point(vertices[b])}" for a, b in edges[counts > 2][:3])
        raise MeshError(f"non-manifold mesh: {int((counts > 2).sum())} edges are shared by more than two faces, "
                        f"e.g. {shown}", source)
    if (counts == 1).any():
        holes = len(boundary_loops(faces))
        vertices, faces, closed, left = close_small_holes(vertices, faces, SMALL_HOLE_FRAC * diag)
        if left and not allow_open:
            raise MeshError(f"mesh has {holes} holes; {len(left)} too large to close "
                            f"(largest perimeter {max(left):.4g}, limit {SMALL_HOLE_FRAC * diag:.4g})", source)
        if closed:
            repairs.append(f"closed {closed} small holes")
        if left:
            repairs.append(f"left {len(left)} holes open (allow_open)")
    if not meshed:  # a meshed volume is oriented, closed and wound outward already
        vertices, faces = _orient_outward(vertices, faces, repairs)
    report = known_reports.recall(vertices, faces) or mesh_report(vertices, faces)
    if meshed and not (report.closed_manifold and report.consistently_oriented and report.volume > 0):
        return _prepare(*given, source, allow_open)  # not as `meshed` promised: weld and orient after all
    if (report.boundary_edges and not allow_open) or report.non_manifold_edges:
        raise MeshError(f"mesh is not closed and 2-manifold after repair ({report.boundary_edges} boundary, "
                        f"{report.non_manifold_edges} non-manifold edges)", source)
    return LoadedSurface(vertices, faces, report, tuple(repairs))


def _orient_outward(vertices: np.ndarray, faces: np.ndarray, repairs: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """Consistent winding (trimesh's repair), then outward if closed; what was done goes into `repairs`.

    A mesh that needs neither (`_needs_no_orienting`: the usual case) is returned as it is without building
    a trimesh.Trimesh, which is what trimesh would return for it."""
    if _needs_no_orienting(vertices, faces):
        return np.array(vertices, float), np.array(faces, np.int64)
    import trimesh

    mesh = trimesh.Trimesh(vertices, faces, process=False)
    if not mesh.is_winding_consistent:
        trimesh.repair.fix_winding(mesh)
        repairs.append("made face winding consistent")
    if mesh.is_watertight and mesh.volume < 0:
        mesh.invert()
        repairs.append("flipped faces outward")
    vertices, faces = np.array(mesh.vertices, float), np.array(mesh.faces, np.int64)
    mesh._cache.clear()  # trimesh's edge/adjacency caches (0.64 GB at 3 M faces); mesh_report builds its own
    del mesh
    return vertices, faces


def _needs_no_orienting(vertices: np.ndarray, faces: np.ndarray) -> bool:
    """Whether trimesh would find the mesh consistently wound and, if watertight, of positive volume (so
    `_orient_outward` changes nothing); False when unsure, and trimesh decides.

    trimesh's tests (`graph.is_watertight`): watertight when every edge is used by exactly two faces; the
    winding consistent when every edge used by exactly two faces runs one way in one and the other way in
    the other. A volume within rounding of zero, or an edge from a vertex to itself, is left to trimesh."""
    if len(faces) == 0:
        return False
    edges = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    if (edges[:, 0] == edges[:, 1]).any():
        return False
    forward = edges[:, 0] < edges[:, 1]
    key = np.where(forward, edges[:, 0], edges[:, 1]) * np.int64(len(vertices)) + np.where(
        forward, edges[:, 1], edges[:, 0])
    order = np.argsort(key, kind="stable")
    key, forward = key[order], forward[order]
    first = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
    counts = np.diff(np.r_[first, len(key)])
    pairs = first[counts == 2]
    if (forward[pairs] == forward[pairs + 1]).any():  # an edge run the same way by both its faces
        return False
    if not (counts == 2).all():  # not watertight: trimesh leaves a consistent open mesh as it is
        return True
    volume = signed_volume(vertices, faces)
    scale = float(np.ptp(vertices, axis=0).max()) ** 3
    return bool(volume > 1e-9 * scale)


def surface_dataset(surface: LoadedSurface, name: str, source_sha256: str) -> xr.Dataset:
    """The `surface` artifact: vertices, faces and the check report as attributes.

    Content-addressed: the source is recorded by its bytes' hash, not its path, so moving a catalog
    folder changes nothing downstream.
    """
    import xarray as xr

    return xr.Dataset(
        {
            "vertices": (("vertex", "xyz"), surface.vertices.astype(np.float64)),
            "faces": (("face", "corner"), surface.faces.astype(np.int64)),
        },
        attrs={
            "name": name,
            "source_sha256": source_sha256,
            "report": dataclasses.asdict(surface.report),
            "repairs": list(surface.repairs),
        },
    )


# -- Prefect task ---------------------------------------------------------------------------------------------


@step_task("load", version="1", file_params=("path",))
def load_structure(name: str, path: str | None, source: dict, store_url: str, allow_open: bool = False) -> dict:
    """Read one catalog structure (mesh file, volume selection or procedural shape) and store its checked
    surface. A procedural source has no file: `path` is None (not hashed; the cache key covers `source`)."""
    logger = run_logger()
    vertices, faces, notes = read_structure(path, source)
    label = path or f"{name} (procedural {source.get('procedural')})"
    surface = prepare_surface(vertices, faces, source=label, allow_open=allow_open, meshed=meshed_from_volume(source))
    digest = file_digest(path) if path else hashlib.sha256(canonical_json(source).encode()).hexdigest()
    ref, created = Store(store_url).put("surface", surface_dataset(surface, name, digest))
    r = surface.report
    logger.info("%s: %d faces, %d components, genus %s, volume %.4g, %d self-intersecting faces%s",
                name, r.n_faces, r.components, r.genus, r.volume, r.self_intersections,
                "; " + "; ".join(surface.repairs + tuple(notes)) if surface.repairs or notes else "")
    return {"ref": ref, "created": [ref] if created else [], "report": dataclasses.asdict(r),
            "extent": float(np.ptp(surface.vertices, axis=0).max()),
            "bounds": [surface.vertices.min(axis=0).tolist(), surface.vertices.max(axis=0).tolist()],
            "repairs": list(surface.repairs) + notes}
