"""Segmentation volumes (NIfTI label maps or intensity images) to closed genus-0 surfaces in millimetres.

Anatomy often comes as voxels, not meshes. A declarative `VolumeSelection` says which voxels form a
structure (label ids or intensity thresholds) and how to clean them (opening, hole filling, ball
closing, all in mm); `volume_surface` turns that mask into a closed, oriented, 2-manifold genus-0
surface in world millimetres: mask -> morphology -> pad -> Gaussian smoothing -> marching cubes at 0.5
-> affine -> weld -> largest component -> outward winding -> topology check. If the surface has handles,
the closing radius grows step by step up to a limit; the report says what it took.
"""

from __future__ import annotations

import hashlib
import math
import time
import weakref
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import nibabel as nib
import numpy as np
from nibabel.filebasedimages import ImageFileError
from scipy import ndimage as ndi
from scipy.spatial import cKDTree
from skimage import measure

from nestcraft.errors import CatalogError, InputError, MeshError
from nestcraft.geometry.measure import face_volumes, signed_volume
from nestcraft.geometry.topology import face_components, topology, weld
from nestcraft.meshcheck import MeshReport, mesh_report
from nestcraft.resources import check_memory
from nestcraft.tasks.input import known_reports
from nestcraft.tasks.input import morphology as morph
from nestcraft.tolerances import TOL

NIFTI_SUFFIXES = (".nii", ".nii.gz")
LEVEL_NUDGE = 1e-5  # fraction of the field's range by which samples at the iso-level are lifted
# Peak bytes per voxel of `volume_surface` besides the data itself (masks, crops, distance transforms, blurred
# fields, marching cubes): measured 44 (closing) and 53 (closing + grow_mm) on a 200^3 ball, with imports.
WORK_BYTES_PER_VOXEL = 48


@dataclass(frozen=True, eq=False)
class Volume:
    """A 3-D image on a voxel grid: data[i, j, k] sits at world point affine @ (i, j, k, 1), in mm.

    data : (I, J, K) array, read-only; affine : (4, 4) float64; voxel_mm : voxel edge lengths (the
    norms of the affine's columns); path : the file it came from (names the source in errors).
    """

    data: np.ndarray
    affine: np.ndarray
    voxel_mm: tuple[float, float, float]
    path: str


@dataclass(frozen=True)
class VolumeSelection:
    """Which voxels form a structure, and how to clean them before meshing (lengths in mm).

    Exactly one of `labels` (label-map ids) or `above`/`below` (strict intensity thresholds; both give
    a band) selects the voxels. `inside` restricts them to another selection's cleaned mask eroded by
    `inside_margin_mm` (e.g. dark CSF voxels well inside the brain). Cleaning, in order: ball opening
    `opening_mm`; keep one component (the largest, or the one nearest `component_at_mm`, a world
    point), unless `largest_component` is False; hole filling (`fill`: "none", "slices" or "3d"); ball
    closing `closing_mm`, raised by `closing_step_mm` up to `max_closing_mm` while the surface has
    genus > 0. `grow_mm` then offsets the surface along its normal (> 0 outward, < 0 inward; e.g. -0.5
    keeps touching atlas labels apart). `smooth_sigma_vox` is the Gaussian blur, in voxels, of the mask
    (or of its signed distance, with `grow_mm`) before marching cubes.
    """

    labels: tuple[int, ...] | None = None
    above: float | None = None
    below: float | None = None
    fill: str = "none"
    opening_mm: float = 0.0
    closing_mm: float = 0.0
    max_closing_mm: float = 12.0
    closing_step_mm: float = 1.0
    grow_mm: float = 0.0
    largest_component: bool = True
    component_at_mm: tuple[float, float, float] | None = None
    inside: VolumeSelection | None = None
    inside_margin_mm: float = 0.0
    smooth_sigma_vox: float = 1.0

    def __post_init__(self):
        where = "VolumeSelection"
        if self.labels is not None:
            object.__setattr__(self, "labels", tuple(int(v) for v in np.atleast_1d(self.labels)))
            if not self.labels:
                raise CatalogError("labels is empty", f"{where}.labels")
            if self.above is not None or self.below is not None:
                raise CatalogError("give either labels or above/below thresholds, not both", where)
        elif self.above is None and self.below is None:
            raise CatalogError("nothing selected: give labels, above or below", where)
        if self.fill not in morph.FILL_MODES:
            raise CatalogError(f"fill must be one of {morph.FILL_MODES}, got {self.fill!r}", f"{where}.fill")
        for name in ("opening_mm", "closing_mm", "max_closing_mm", "inside_margin_mm", "smooth_sigma_vox"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise CatalogError(f"must be a finite number >= 0, got {value!r}", f"{where}.{name}")
        if not (math.isfinite(self.closing_step_mm) and self.closing_step_mm > 0):
            raise CatalogError(f"must be > 0, got {self.closing_step_mm!r}", f"{where}.closing_step_mm")
        if not math.isfinite(self.grow_mm):
            raise CatalogError(f"must be finite, got {self.grow_mm!r}", f"{where}.grow_mm")
        if self.component_at_mm is not None:
            point = tuple(float(v) for v in self.component_at_mm)
            if len(point) != 3:
                raise CatalogError(f"expected (x, y, z) in mm, got {point!r}", f"{where}.component_at_mm")
            object.__setattr__(self, "component_at_mm", point)

    def describe(self) -> str:
        """Short text for messages: `labels=77,78` or `15<value` or `0<value<35`."""
        if self.labels is not None:
            return "labels=" + ",".join(str(v) for v in self.labels)
        low = f"{self.above:g}<" if self.above is not None else ""
        high = f"<{self.below:g}" if self.below is not None else ""
        return f"{low}value{high}"


@dataclass(frozen=True)
class SurfaceReport:
    """What `volume_surface` did: the genus reached, the closing it took, sizes, and the time (ms)."""

    source: str
    genus: int
    closing_mm: float
    closing_tries: int
    voxels_selected: int
    voxels: int
    vertices: int
    faces: int
    volume_ml: float
    ms: float = field(compare=False)


def read_volume(path: str | Path) -> Volume:
    """Read a 3-D NIfTI image (.nii or .nii.gz), or an InVesalius project (.inv3, see `read_inv3`), fully.

    Trailing axes of length 1 (a 3-D image stored as 4-D) are dropped. Raises `InputError` naming the
    file when it is missing, empty, not NIfTI, unreadable or truncated, not 3-D, or has a singular affine.
    """
    path = Path(path)
    source = str(path)
    if path.name.lower().endswith(".inv3"):  # an InVesalius project (tasks/input/invesalius.py)
        from nestcraft.tasks.input.invesalius import read_inv3

        return read_inv3(path)
    if not path.is_file():
        raise InputError("file not found", source)
    if not path.name.lower().endswith(NIFTI_SUFFIXES):
        raise InputError(f"expected a NIfTI file ({' or '.join(NIFTI_SUFFIXES)})", source)
    if path.stat().st_size == 0:
        raise InputError("empty file (0 bytes)", source)
    image = read_volume_header(source)  # the voxels are read below, once their size is checked
    key = (source, hashlib.blake2b(path.read_bytes(), digest_size=16).hexdigest())
    if key in _READ:
        return _READ[key]
    try:
        data = np.asarray(image.dataobj)
    except (ImageFileError, OSError, EOFError, ValueError, zlib.error, MemoryError) as exc:
        raise InputError(f"unreadable or truncated NIfTI ({type(exc).__name__}: {_line(exc)})", source) from None
    while data.ndim > 3 and data.shape[-1] == 1:
        data = data[..., 0]
    if data.ndim != 3:
        raise InputError(f"expected a 3-D volume, got shape {tuple(data.shape)}", source)
    if min(data.shape) < 1:
        raise InputError(f"empty volume, shape {tuple(data.shape)}", source)
    affine = np.asarray(image.affine, np.float64)
    if not np.isfinite(affine).all() or abs(np.linalg.det(affine[:3, :3])) < 1e-12:
        raise InputError("the voxel-to-world affine is singular or not finite", source)
    if data.dtype.kind in "fc":
        bad = ~np.isfinite(data)
        if bad.any():
            first = tuple(int(i) for i in np.argwhere(bad)[0])
            raise InputError(f"{int(bad.sum())} voxels are NaN or infinite (first at voxel {first}); nestcraft "
                             "cannot tell inside from outside there: replace them (e.g. by 0)", source)
    data = np.ascontiguousarray(data)
    data.flags.writeable = False
    affine.flags.writeable = False
    voxel_mm = tuple(float(v) for v in np.linalg.norm(affine[:3, :3], axis=0))
    volume = Volume(data=data, affine=affine, voxel_mm=voxel_mm, path=source)
    if data.nbytes <= READ_MEMO_BYTES:
        _READ.clear()  # one volume kept: the atlas that several structures are selected from
        _READ[key] = volume
    return volume


# The last NIfTI read, by its path and a digest of its file's bytes (hashing the file costs a tenth of
# decompressing it and making it C-ordered): Colin27 selects ten structures from one atlas, each read anew.
# The header (and its memory check) is read every time; only the voxels are reused, read-only like the affine.
_READ: dict[tuple[str, str], Volume] = {}
READ_MEMO_BYTES = 64 * 2**20


def _line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text if len(text) <= 200 else text[:190] + " ..."


def read_volume_header(source: str):
    """The nibabel image of a NIfTI file with its header checked (`check_volume_header`); no voxel read."""
    try:
        image = nib.load(source, mmap=False)
    except (ImageFileError, OSError, EOFError, ValueError, zlib.error) as exc:
        raise InputError(f"unreadable NIfTI header ({type(exc).__name__}: {_line(exc)})", source) from None
    check_volume_header(image, source)
    return image


def check_volume_header(image, source: str) -> None:
    """Refuse, before any voxel is read, a header whose dimensions are not positive or whose voxels would
    not fit in memory through the pipeline (data as read, scaled to float64 if the header scales it, plus
    WORK_BYTES_PER_VOXEL), with the figures."""
    shape = tuple(int(d) for d in image.shape)
    if not shape or min(shape) < 1:
        raise InputError(f"empty volume, shape {shape}", source)
    voxels = math.prod(shape)
    dtype = np.dtype(image.get_data_dtype())
    slope, inter = getattr(image.dataobj, "slope", 1.0), getattr(image.dataobj, "inter", 0.0)
    scaled = dtype.kind in "iub" and not (slope in (1.0, None) and inter in (0.0, None))
    itemsize = 8 if scaled else dtype.itemsize
    dims = " x ".join(str(d) for d in shape)
    check_memory(voxels * (itemsize + WORK_BYTES_PER_VOXEL),
                 f"the header declares {dims} voxels ({voxels:,}, {dtype.name}); reading and meshing them", source)


def resample_like(volume: Volume, reference: Volume, order: int = 0) -> Volume:
    """`volume` on the voxel grid of `reference`, through both affines (order 0 = nearest, for labels)."""
    if volume.data.shape == reference.data.shape and np.allclose(volume.affine, reference.affine):
        return volume
    to_source = np.linalg.inv(volume.affine) @ reference.affine
    data = ndi.affine_transform(volume.data, to_source[:3, :3], offset=to_source[:3, 3],
                                output_shape=reference.data.shape, order=order, mode="constant", cval=0)
    data.flags.writeable = False
    return Volume(data=data, affine=reference.affine, voxel_mm=reference.voxel_mm, path=volume.path)


def selection_mask(volume: Volume, selection: VolumeSelection) -> np.ndarray:
    """The selected voxels before cleaning: (I, J, K) bool."""
    data = volume.data
    if selection.labels is not None:
        mask = np.isin(data, selection.labels)
    else:
        mask = np.ones(data.shape, bool)
        if selection.above is not None:
            mask &= data > selection.above
        if selection.below is not None:
            mask &= data < selection.below
    if selection.inside is not None:
        container, origin = _cleaned(volume, selection.inside, selection.inside.closing_mm)
        container = morph.erode_mm(container, selection.inside_margin_mm, volume.voxel_mm)
        mask &= _uncrop(container, origin, data.shape)
    return mask


def volume_surface(volume: Volume, selection: VolumeSelection, keep_report: bool = False
                   ) -> tuple[np.ndarray, np.ndarray, SurfaceReport]:
    """Closed, outward-oriented, 2-manifold genus-0 surface of the selected voxels.

    `keep_report`: the caller prepares the surface as it is (`prepare_surface`, meshed), so the kept try is
    checked by its full input report (`genus0_report`), remembered for that (`known_reports`), in place of
    the genus check; the surface is the same either way.

    Returns
    -------
    vertices : (V, 3) float64, world mm (through the affine)
    faces : (F, 3) int64, counter-clockwise seen from outside (positive volume)
    report : genus, closing radius used and tries, voxel counts, sizes, volume (ml), time (ms)

    Raises `InputError` when no voxel is selected, `MeshError` when the surface still has handles at
    `max_closing_mm` or is not a closed 2-manifold; both name the file and the selection.
    """
    start = time.perf_counter()
    source = f"{volume.path} [{selection.describe()}]"
    last = max(selection.max_closing_mm, selection.closing_mm)
    tries = 1 + max(0, math.floor((last - selection.closing_mm) / selection.closing_step_mm + 1e-9))
    genus = -1
    for attempt in range(tries):
        radius = selection.closing_mm + attempt * selection.closing_step_mm
        mask, shifted = _cleaned(volume, selection, radius)  # shared with selections inside this one
        vertices, faces, components = _mesh(mask, shifted, volume.affine, selection, source)
        checked = genus0_report(vertices, faces, components) if keep_report else None
        if checked is None:  # not closed genus 0: which of the two, as the topology tells
            topo = topology(faces, len(vertices))
            if not topo.manifold:
                raise MeshError(f"marching cubes gave a surface that is not a closed oriented 2-manifold "
                                f"(closed={topo.closed}, oriented={topo.oriented})", source)
            genus = topo.genus
        else:
            genus = 0
            known_reports.remember(vertices, faces, checked)  # for prepare_surface, a moment later
        if genus == 0:
            volume_ml = (checked.volume if checked is not None else signed_volume(vertices, faces)) / 1000.0
            report = SurfaceReport(
                source=source, genus=0, closing_mm=float(radius), closing_tries=attempt + 1,
                voxels_selected=_prepared_once(volume, selection)[2], voxels=int(mask.sum()), vertices=len(vertices),
                faces=len(faces), volume_ml=volume_ml, ms=1000.0 * (time.perf_counter() - start))
            return vertices, faces, report
    raise MeshError(f"surface has genus {genus} even after a {radius:g} mm ball closing "
                    f"(max_closing_mm={selection.max_closing_mm:g}); raise max_closing_mm or fill holes",
                    source)


def genus0_report(vertices: np.ndarray, faces: np.ndarray, components: int | None = None) -> MeshReport | None:
    """`mesh_report` of a surface that is closed, 2-manifold, consistently oriented and of genus 0, else None.

    Why: the load step needs both the genus check of each closing try and, for the surface it keeps, the full
    input report (`prepare_surface`), which finds the same facts again (closed and 2-manifold: no boundary or
    non-manifold edge or vertex; consistently oriented; genus from the same components and Euler
    characteristic). Taking the report in place of `topology` for the kept surface saves one pass (0.3 CPU s
    on Colin27's head). A try that is not genus 0 usually shows it for the price of its components: a
    closed 2-manifold has E = 3F/2, so genus 0 over c components means 2 V - F = 4 c; only a surface that
    passes that count gets the report (a try that fails it goes to `topology`, as does one whose report
    says otherwise). `components`: `face_components`' count of this surface when the caller has it."""
    faces = np.asarray(faces, np.int64)
    twice_chi = 2 * int(np.count_nonzero(np.bincount(faces.ravel(), minlength=len(vertices)))) - len(faces)
    if twice_chi <= 0 or twice_chi % 4:  # 4 c for no c >= 1 (a handle on one piece: <= 0), so not counted
        return None
    count = face_components(faces, len(vertices))[0] if components is None else components
    if twice_chi != 4 * count:
        return None
    report = mesh_report(vertices, faces)
    if report.closed_manifold and report.consistently_oriented and report.genus == 0:
        return report
    return None


def label_surfaces(volume: Volume, selections: dict[str, VolumeSelection]
                   ) -> dict[str, tuple[np.ndarray, np.ndarray, SurfaceReport]]:
    """`volume_surface` for several named structures of one volume, in the order given."""
    return {name: volume_surface(volume, selection) for name, selection in selections.items()}


_CLEANED: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}
_PREPARED: dict[tuple, tuple[np.ndarray, np.ndarray, int]] = {}
_MEMO_MAX = 8


_DIGESTS: weakref.WeakKeyDictionary[Volume, str] = weakref.WeakKeyDictionary()


def _volume_key(volume: Volume) -> tuple:
    """What a mask of this volume depends on: a digest of its voxels, their shape and type, the affine.

    The digest is kept per Volume object when its voxels are read-only (as `read_volume` gives them): one
    structure's cleaning and closing tries ask for it several times."""
    data = np.ascontiguousarray(volume.data)
    digest = _DIGESTS.get(volume)
    if digest is None:
        digest = hashlib.blake2b(data.view(np.uint8), digest_size=16).hexdigest()
        if not volume.data.flags.writeable:
            _DIGESTS[volume] = digest
    return (digest, data.shape, data.dtype.str, volume.affine.tobytes())


def _remember(memo: dict, key: tuple, value: tuple) -> tuple:
    for a in value:
        if isinstance(a, np.ndarray):
            a.flags.writeable = False
    if len(memo) >= _MEMO_MAX:
        memo.pop(next(iter(memo)))
    memo[key] = value
    return value


def _prepared_once(volume: Volume, selection: VolumeSelection) -> tuple[np.ndarray, np.ndarray, int]:
    """`_prepared` of the selection's voxels, its origin and the count of selected voxels (read-only).

    Memoised per process on the volume (`_volume_key`) and the fields the selection and its opening,
    component and filling read (not the closing, growing or smoothing): a structure and a container that
    repeats its selection with another closing (a CT's skull, and the skull inside which its brain lies)
    share them.
    """
    key = (_volume_key(volume), selection.labels, selection.above, selection.below, selection.inside,
           selection.inside_margin_mm, selection.opening_mm, selection.largest_component, selection.component_at_mm,
           selection.fill)
    if key not in _PREPARED:
        raw = selection_mask(volume, selection)
        _remember(_PREPARED, key, (*_prepared(raw, volume, selection), int(raw.sum())))
    return _PREPARED[key]


def _cleaned(volume: Volume, selection: VolumeSelection, closing_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """The selection's mask after all cleaning steps with the given closing radius, cropped.

    Memoised per process on (the volume (`_volume_key`), selection, closing): nested selections repeat their
    containers (a CT's skull inside its skin), so the structures of one model clean each container once.
    Returned arrays are read-only.
    """
    key = (_volume_key(volume), selection, closing_mm)
    if key not in _CLEANED:
        prepared, origin, _ = _prepared_once(volume, selection)
        _remember(_CLEANED, key, _closed(prepared, origin, volume, selection, closing_mm))
    return _CLEANED[key]


def _prepared(raw: np.ndarray, volume: Volume, selection: VolumeSelection) -> tuple[np.ndarray, np.ndarray]:
    """Selected voxels after opening, component choice and hole filling, cropped to their box.

    Returns the cropped mask (I', J', K') bool and the index of its voxel (0, 0, 0) in the volume.
    """
    if not raw.any():
        raise InputError(f"no voxel matches the selection {selection.describe()}", volume.path)
    mask, origin = morph.padded_crop(raw, math.ceil(selection.opening_mm / min(volume.voxel_mm)) + 2)
    mask = morph.open_mm(mask, selection.opening_mm, volume.voxel_mm)
    if not mask.any():
        raise InputError(f"nothing is left of the selection {selection.describe()} after the "
                         f"{selection.opening_mm:g} mm opening", volume.path)
    mask = _component(mask, origin, volume, selection)
    return morph.fill_holes(mask, selection.fill), origin


def _closed(prepared: np.ndarray, origin: np.ndarray, volume: Volume, selection: VolumeSelection,
            closing_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """Closing and filling of what it encloses, padded for growing and smoothing. Returns (mask, origin)."""
    spacing = volume.voxel_mm
    margin = closing_mm + max(selection.grow_mm, 0.0)
    pad = math.ceil(margin / min(spacing)) + math.ceil(3 * selection.smooth_sigma_vox) + 2
    mask, shift = morph.padded_crop(prepared, pad)
    origin = origin + shift
    if closing_mm > 0:
        mask = morph.close_mm(mask, closing_mm, spacing)
        if selection.fill != "none":
            mask = morph.fill_holes(mask, "3d")
    return mask, origin


def _component(mask: np.ndarray, origin: np.ndarray, volume: Volume,
               selection: VolumeSelection) -> np.ndarray:
    """Keep the component the selection asks for (nearest `component_at_mm`, or the largest)."""
    if not mask.any():
        return mask
    if selection.component_at_mm is not None:
        seed = np.linalg.solve(volume.affine, np.append(selection.component_at_mm, 1.0))[:3] - origin
        return morph.keep_component(mask, seed)
    if selection.largest_component:
        return morph.keep_component(mask)
    return mask


def _uncrop(mask: np.ndarray, origin: np.ndarray, shape: tuple[int, int, int]) -> np.ndarray:
    """A cropped mask placed back on the full grid (parts outside the grid are dropped)."""
    full = np.zeros(shape, bool)
    lo = np.maximum(origin, 0)
    hi = np.minimum(origin + np.array(mask.shape), shape)
    src = tuple(slice(a - o, b - o) for a, b, o in zip(lo, hi, origin, strict=True))
    full[tuple(slice(a, b) for a, b in zip(lo, hi, strict=True))] = mask[src]
    return full


def weld_marched(index_vertices: np.ndarray, faces: np.ndarray, origin: np.ndarray, affine: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Marching cubes' vertices (grid index coordinates) to world mm, welded: the same arrays as
    `weld(world, faces)` at its default tolerance, without its 0.3 CPU s KD-tree over a 370 k-face surface
    when no two vertices can be that close.

    Why it is safe: a marching-cubes vertex lies on a grid edge (Lewiner's method adds a few inside cubes
    too). If each edge vertex lies on its own edge, at least `delta` (index units) from both ends, two of
    them are at least min(1, delta) apart (edges sharing a grid point: sqrt(a^2 + b^2) or a + b with a, b >=
    delta; edges not touching: >= 1), so at least sigma_min(affine) * min(1, delta) in the world; the few
    other vertices are checked against all by a KD-tree of those few. When nothing is within twice the weld
    tolerance (plus rounding room), the weld would merge nothing: it only drops faces with a repeated corner,
    repeated faces and unused vertices, done here the same way. Otherwise `weld` runs."""
    ijk = np.asarray(index_vertices).astype(np.float64) + origin
    world = ijk @ affine[:3, :3].T + affine[:3, 3]
    faces = np.asarray(faces).astype(np.int64)
    if len(world) == 0 or len(faces) == 0 or len(world) >= 2**21:  # (face keys below need n^3 < 2^63)
        return weld(world, faces)
    high, low = world.max(axis=0), world.min(axis=0)
    tol = TOL.weld_frac * float(np.linalg.norm(high - low))
    bound = 2 * tol + 1e-9 * (1.0 + float(max(high.max(), -low.min())))  # = np.abs(world).max(), exactly
    local = np.asarray(index_vertices, np.float64)
    offset = np.abs(local - np.round(local))  # on an edge: two coordinates whole, the third along the edge
    along = np.argmax(offset, axis=1)
    lengthwise = offset.max(axis=1)
    on_edge = (np.sort(offset, axis=1)[:, :2] == 0).all(axis=1) & (lengthwise > 0)
    sigma_min = float(np.linalg.svd(affine[:3, :3], compute_uv=False).min())
    if not on_edge.any() or not sigma_min * min(1.0, float(lengthwise[on_edge].min())) > bound:
        return weld(world, faces)
    base = np.floor(local[on_edge]).astype(np.int64)
    dims = base.max(axis=0) + 2
    edge = ((base[:, 0] * dims[1] + base[:, 1]) * dims[2] + base[:, 2]) * 3 + along[on_edge]
    if not (np.diff(np.sort(edge)) != 0).all():  # two vertices on one edge: let weld merge them
        return weld(world, faces)
    inside = np.flatnonzero(~on_edge)
    if len(inside):
        k = min(2, len(inside))
        near, _ = cKDTree(world[inside]).query(world, k=k, distance_upper_bound=bound)
        near = near.reshape(len(world), k)
        nearest_other = near[:, 0].copy()
        nearest_other[inside] = near[inside, 1] if k == 2 else np.inf  # the first is the vertex itself
        if (nearest_other <= bound).any():
            return weld(world, faces)
    faces = faces[(faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 2] != faces[:, 0])]
    ordered = np.sort(faces, axis=1)
    n = len(world)
    _, first = np.unique((ordered[:, 0] * n + ordered[:, 1]) * n + ordered[:, 2], return_index=True)
    if len(first) != len(faces):  # repeated faces (either winding): the first of each is kept
        faces = faces[np.sort(first)]
    used = np.zeros(n, bool)
    used[faces.ravel()] = True
    if not used.all():
        kept, inverse = np.unique(faces, return_inverse=True)
        return world[kept], inverse.reshape(-1, 3).astype(np.int64)
    return world, faces


def _mesh(mask: np.ndarray, origin: np.ndarray, affine: np.ndarray, selection: VolumeSelection,
          source: str) -> tuple[np.ndarray, np.ndarray, int | None]:
    """Smooth, marching cubes, to world mm, weld, keep the largest piece, wind outward; also the surface's
    count of face components when it was taken (one piece kept from one), else None.

    Without `grow_mm` the field is the blurred mask, cut at 0.5. With it, the field is the blurred
    signed distance to the mask boundary (mm, positive inside), cut at -grow_mm: an offset by a
    sub-voxel or any larger distance along the normal, exact up to half a voxel on anisotropic grids.
    """
    spacing = tuple(float(v) for v in np.linalg.norm(affine[:3, :3], axis=0))
    if selection.grow_mm != 0:
        half = 0.5 * float(np.mean(spacing))  # voxel centres lie half a voxel from the boundary
        inside = ndi.distance_transform_edt(mask, sampling=spacing)
        outside = ndi.distance_transform_edt(~mask, sampling=spacing)
        field_, level = np.where(mask, inside - half, half - outside).astype(np.float32), -selection.grow_mm
    else:
        field_, level = mask.astype(np.float32), 0.5
    if selection.smooth_sigma_vox > 0:
        field_ = ndi.gaussian_filter(field_, selection.smooth_sigma_vox, mode="nearest")
    if field_.max() <= level:
        raise MeshError("the structure vanishes under smoothing or shrinking (thinner than the Gaussian "
                        "or than -grow_mm); lower smooth_sigma_vox or grow_mm", source)
    # Samples exactly at the level put marching-cubes vertices on grid points, where several edges then
    # share one position and the welded surface pinches. Lift such samples just above the level.
    nudge = LEVEL_NUDGE * float(field_.max() - field_.min())
    field_[np.abs(field_ - level) < nudge] = level + nudge
    index_vertices, faces, _, _ = measure.marching_cubes(field_, level, allow_degenerate=False)
    vertices, faces = weld_marched(index_vertices, faces, origin, affine)
    components = None
    if selection.largest_component or selection.component_at_mm is not None:
        count, labels = face_components(faces, len(vertices))
        if count <= 1:
            components = count
        else:
            per_face = face_volumes(vertices, faces)
            biggest = int(np.argmax(np.abs(np.bincount(labels, weights=per_face, minlength=count))))
            vertices, faces = weld(vertices, faces[labels == biggest], tol=0.0)
    if signed_volume(vertices, faces) < 0:  # marching cubes' winding, mirrored by a det < 0 affine
        faces = faces[:, [0, 2, 1]]
    return vertices, faces, components
