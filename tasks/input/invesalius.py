"""InVesalius 3 projects (`.inv3`) to a `Volume` in world millimetres, read straight from the archive.

An `.inv3` file is a gzipped tar of one folder: `main.plist` (an XML property list: `matrix` = {`filename`,
`dtype`, `shape`}, `spacing`, `modality`, `name`, `orientation`, ...), the image as raw bytes (`matrix.dat`,
no header, little-endian, C order, shape (Z, Y, X)) and masks and surfaces we do not need. Members are
streamed from the tarfile; nothing is extracted to disk.

InVesalius stores the slices bottom-up and each DICOM slice with its rows reversed
(`imagedata_utils.dcm2memmap`), so in `data[z, y, x]` z runs inferior -> superior, y posterior ->
anterior and x along the DICOM columns, patient right -> left. `spacing` is given as (x, y, z). The
affine maps that to RAS millimetres (+x right, +y anterior, +z superior, as NIfTI templates), with the
grid centre at the origin (the archive keeps no scanner position). Only axial projects (orientation 1)
are accepted: that is the layout checked against the anatomy of the shipped sample (teeth at z = 0,
face at high y, vertex at the top slices).
"""

from __future__ import annotations

import math
import plistlib
import tarfile
import zlib
from pathlib import Path, PurePosixPath
from xml.parsers.expat import ExpatError

import numpy as np

from nestcraft.errors import InputError
from nestcraft.resources import check_memory
from nestcraft.tasks.input.volume import WORK_BYTES_PER_VOXEL, Volume

MAIN_PLIST = "main.plist"
AXIAL = 1  # InVesalius' `orientation` code of an axial acquisition
# Array axes (z, y, x) -> RAS: z superior (+Z), y anterior (+Y), x towards the patient's left (-X).
AXIS_DIRECTIONS = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])


def parse_main_plist(raw: bytes, source: str) -> dict:
    """The image metadata of a project's `main.plist`: matrix file name, dtype, shape and spacing.

    Returns a dict with `filename` (str), `dtype` (numpy dtype, little-endian), `shape` ((Z, Y, X) ints)
    and `spacing` ((x, y, z) mm floats). Raises `InputError` naming the file for bad or missing fields.
    """
    where = f"{source}: {MAIN_PLIST}"
    try:
        doc = plistlib.loads(raw)
    except (plistlib.InvalidFileException, ExpatError, ValueError) as exc:
        raise InputError(f"not a valid property list ({type(exc).__name__}: {exc})", where) from exc
    if not isinstance(doc, dict):
        raise InputError("expected a dictionary at the top level", where)
    matrix = doc.get("matrix")
    if not isinstance(matrix, dict):
        raise InputError("missing the `matrix` dictionary (filename, dtype, shape)", where)
    filename = matrix.get("filename", "matrix.dat")
    if not isinstance(filename, str) or not filename or "/" in filename:
        raise InputError(f"matrix.filename must be a plain file name, got {filename!r}", where)
    try:
        if not isinstance(matrix.get("dtype"), str):
            raise TypeError("not a string")
        dtype = np.dtype(matrix["dtype"]).newbyteorder("<")
    except TypeError as exc:
        raise InputError(f"matrix.dtype is not a numpy dtype: {matrix.get('dtype')!r}", where) from exc
    if dtype.kind not in "iuf":
        raise InputError(f"matrix.dtype must be an integer or float type, got {dtype}", where)
    shape = matrix.get("shape")
    if (
        not isinstance(shape, list)
        or len(shape) != 3
        or not all(isinstance(n, int) and not isinstance(n, bool) and n > 0 for n in shape)
    ):
        raise InputError(f"matrix.shape must be 3 positive integers (Z, Y, X), got {shape!r}", where)
    spacing = doc.get("spacing")
    if (
        not isinstance(spacing, list)
        or len(spacing) != 3
        or not all(
            isinstance(s, int | float) and not isinstance(s, bool) and math.isfinite(s) and s > 0 for s in spacing
        )
    ):
        raise InputError(f"spacing must be 3 finite numbers > 0 (x, y, z in mm), got {spacing!r}", where)
    orientation = doc.get("orientation", AXIAL)
    if orientation != AXIAL:
        raise InputError(
            f"orientation {orientation!r} is not supported: only axial projects "
            f"(orientation {AXIAL}) have a checked axis layout",
            where,
        )
    return {"filename": filename, "dtype": dtype, "shape": tuple(shape), "spacing": tuple(float(s) for s in spacing)}


def inv3_affine(shape: tuple[int, int, int], spacing_xyz: tuple[float, float, float]) -> np.ndarray:
    """Voxel (z, y, x) -> RAS mm, grid centre at the origin: (4, 4) float64."""
    step = np.array(spacing_xyz[::-1], np.float64)  # per array axis (z, y, x)
    affine = np.eye(4)
    affine[:3, :3] = (AXIS_DIRECTIONS * step[:, None]).T  # column a = direction of array axis a
    centre = (np.array(shape, np.float64) - 1.0) / 2.0
    affine[:3, 3] = -affine[:3, :3] @ centre
    return affine


def read_inv3(path: str | Path) -> Volume:
    """Read the image of an InVesalius 3 project (`.inv3`) as a `Volume` (RAS mm, see the module docstring).

    Raises `InputError` naming the file when it is missing or empty, not a (gzipped) tar archive, truncated
    or corrupt, has no `main.plist` or no matrix file, has bad metadata, or when the matrix size does not
    match the shape and dtype in the metadata.
    """
    path = Path(path)
    source = str(path)
    if not path.is_file():
        raise InputError("file not found", source)
    if path.stat().st_size == 0:
        raise InputError("empty file (0 bytes)", source)
    try:
        with tarfile.open(source, mode="r:*") as archive:
            members = {PurePosixPath(m.name): m for m in archive.getmembers() if m.isfile()}
            plists = sorted((p for p in members if p.name == MAIN_PLIST), key=lambda p: len(p.parts))
            if not plists:
                raise InputError(f"not an InVesalius project: no {MAIN_PLIST} in the archive", source)
            meta = parse_main_plist(_read_member(archive, members[plists[0]]), source)
            name = plists[0].parent / meta["filename"]
            if name not in members:
                raise InputError(
                    f"no image matrix: {meta['filename']!r} (named in {MAIN_PLIST}) is not in the archive", source
                )
            expected = math.prod(meta["shape"]) * meta["dtype"].itemsize
            size = members[name].size
            if size != expected:
                raise InputError(
                    f"{meta['filename']} has {size} bytes but shape {meta['shape']} of "
                    f"{meta['dtype'].name} needs {expected} (truncated or wrong metadata)",
                    source,
                )
            dims = " x ".join(str(d) for d in meta["shape"])
            check_memory(expected + math.prod(meta["shape"]) * WORK_BYTES_PER_VOXEL,
                         f"the project declares {dims} voxels ({meta['dtype'].name}); reading and meshing them",
                         source)  # before the matrix is decompressed
            raw = _read_member(archive, members[name])
    except (tarfile.TarError, EOFError, OSError, zlib.error) as exc:
        raise InputError(
            f"not a readable (gzipped) tar archive, or truncated ({type(exc).__name__}: {exc})", source
        ) from exc
    if len(raw) != expected:
        raise InputError(f"{meta['filename']} is truncated: read {len(raw)} of {expected} bytes", source)
    data = np.frombuffer(raw, dtype=meta["dtype"]).reshape(meta["shape"])
    data = data.astype(data.dtype.newbyteorder("="), copy=False)  # native order; frombuffer is read-only
    if data.dtype.kind == "f" and not np.isfinite(data).all():
        raise InputError("the image matrix holds NaN or infinite values", source)
    affine = inv3_affine(meta["shape"], meta["spacing"])
    voxel_mm = tuple(float(v) for v in np.linalg.norm(affine[:3, :3], axis=0))
    data.flags.writeable = False
    return Volume(data=data, affine=affine, voxel_mm=voxel_mm, path=source)


def _read_member(archive: tarfile.TarFile, member: tarfile.TarInfo) -> bytes:
    handle = archive.extractfile(member)
    if handle is None:  # pragma: no cover - regular files always give a handle
        raise tarfile.ReadError(f"cannot read {member.name}")
    with handle:
        return handle.read()
