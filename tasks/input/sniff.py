"""Cheap checks of a mesh file's bytes before a parser reads it: the file is what its name says, and the counts
its header announces match what it holds (trimesh reads a short OFF or binary STL silently, or as garbage).
"""

from __future__ import annotations

import struct
from pathlib import Path

from nestcraft.errors import InputError

# Leading bytes of files that are not meshes, for a clear message instead of "mesh is empty".
_OTHER_FORMATS = {b"\x89PNG": "a PNG image", b"\xff\xd8\xff": "a JPEG image", b"GIF8": "a GIF image",
                  b"%PDF": "a PDF document", b"PK\x03\x04": "a ZIP archive", b"\x1f\x8b": "gzip data",
                  b"\x7fELF": "a program (ELF)", b"\x5c\x41\x1c\x00": "a NIfTI image"}


def check_not_other_format(path: Path, suffix: str) -> None:
    """Refuse a file whose leading bytes say it is something else (a PNG saved as `.stl`)."""
    with path.open("rb") as f:
        head = f.read(8)
    for magic, what in _OTHER_FORMATS.items():
        if head.startswith(magic) and not (magic == b"\x1f\x8b" and suffix.endswith(".gz")) \
                and not (magic == b"PK\x03\x04" and suffix in (".glb", ".gltf")):
            raise InputError(f"named {suffix} but the file is {what}, not a mesh", str(path))


def check_off_counts(path: Path) -> None:
    """An OFF file's header announces its vertex and face counts; fewer or more lines than that is a
    truncated or corrupt file (trimesh reads as many faces as the header says, silently)."""
    with path.open("rb") as f:
        raw = f.read()
    lines = [ln.split(b"#", 1)[0].strip() for ln in raw.splitlines()]
    lines = [ln for ln in lines if ln]
    if not lines:
        return
    head = lines[0].split()
    keyword = head[0].upper() if head else b""
    if not keyword.endswith(b"OFF") or keyword.startswith(b"ST") or b"N" in keyword.replace(b"OFF", b""):
        return  # a variant (COFF, NOFF, STOFF ...) or no keyword: trimesh's own parser decides
    counts = head[1:] if len(head) > 1 else (lines[1].split() if len(lines) > 1 else [])
    body = lines[1:] if len(head) > 1 else lines[2:]
    try:
        n_vertices, n_faces = int(counts[0]), int(counts[1])
    except (IndexError, ValueError):
        raise InputError("OFF header has no vertex and face counts (expected `OFF` then `V F E`)", str(path)) \
            from None
    if n_vertices < 0 or n_faces < 0:
        raise InputError(f"OFF header announces {n_vertices} vertices and {n_faces} faces", str(path))
    if len(body) != n_vertices + n_faces:
        raise InputError(f"OFF header announces {n_vertices} vertices and {n_faces} faces ({n_vertices + n_faces} "
                         f"lines), the file holds {len(body)} (truncated or corrupt)", str(path))


def check_binary_stl(path: Path) -> None:
    """Binary STL states its triangle count; a shorter file is truncated (trimesh would read garbage)."""
    with path.open("rb") as f:
        head = f.read(84)
    if head[:5].lower() == b"solid" and b"\0" not in head[5:80].rstrip(b"\0 "):
        text_probe = path.read_bytes()[:4096]
        if b"facet" in text_probe or len(text_probe) < 84:
            return  # ASCII STL
    if head[:5].lower() == b"solid" and b"facet" in path.read_bytes()[:4096]:
        return  # ASCII STL with a NUL in its name
    if len(head) < 84:
        raise InputError("truncated STL: shorter than its 84-byte header", str(path))
    (count,) = struct.unpack("<I", head[80:84])
    expected = 84 + 50 * count
    size = path.stat().st_size
    if size < expected:
        raise InputError(f"truncated STL: header announces {count} triangles ({expected} bytes), "
                         f"file has {size} bytes", str(path))
