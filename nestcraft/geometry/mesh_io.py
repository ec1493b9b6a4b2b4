"""Readers for plain OFF, PLY and binary STL files that give the very arrays trimesh's loaders give
(`trimesh.load(path, force="mesh", process=False)`), without importing trimesh (0.35 s and more of a small
`nestcraft unfold`'s start-up).

Only the plain case of each format is read here: an OFF of triangles without comments, a PLY (ASCII or
binary little-endian) of a vertex element and a triangle face element without texture coordinates, a
binary STL whose length matches its header. Anything else (comments, polygons, colours in OFF, texture
coordinates, other elements, ASCII STL, OBJ, GLB, a file that does not parse) gives None, and the caller reads
the file with trimesh: exotic and broken files behave, and fail, exactly as before. Each reader repeats
trimesh's own parsing calls (`np.array` of the tokens for OFF, `np.fromstring` per line for ASCII PLY, the
same record dtypes for binary files), so the values are the same bits (tests/test_startup_mesh_io.py checks
every benchmark mesh and each format against trimesh).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

Mesh = tuple[np.ndarray, np.ndarray]  # vertices (V, 3) float64, faces (F, 3) int64
MESH_SUFFIXES = {".stl", ".obj", ".ply", ".off", ".glb", ".gltf", ".gii", ".gii.gz", ".fif"}  # what loads


def mesh_suffix(path: str | Path) -> str:
    """The format suffix of a mesh file name, lower case; `.gii.gz` is one suffix (Path.suffix says `.gz`)."""
    name = Path(path).name.lower()
    return ".gii.gz" if name.endswith(".gii.gz") else Path(name).suffix

# trimesh.exchange.ply's names of PLY property types
_PLY_TYPES = {"char": "i1", "uchar": "u1", "short": "i2", "ushort": "u2", "int": "i4", "uint": "u4",
              "float": "f4", "double": "f8", "int8": "i1", "int16": "i2", "int32": "i4", "int64": "i8",
              "uint8": "u1", "uint16": "u2", "uint32": "u4", "uint64": "u8", "float16": "f2", "float32": "f4",
              "float64": "f8"}
# vertex properties that make trimesh read texture coordinates (and re-index the vertices)
_PLY_TEXCOORDS = {"texture_u", "texture_v", "u", "v", "s", "t", "texcoord"}
_PLY_FACE_INDICES = ("vertex_indices", "vertex_index")
_STL_RECORD = np.dtype([("normals", "<f4", (3,)), ("vertices", "<f4", (3, 3)), ("attributes", "<u2")])


def read_plain_mesh(path: str | Path, suffix: str) -> Mesh | None:
    """(vertices (V, 3) float64, faces (F, 3) int64) of a plain `.off`, `.ply` or `.stl` file as trimesh reads
    it unprocessed, or None when the file is not the plain case (read it with trimesh then)."""
    reader = {".off": _off, ".ply": _ply, ".stl": _stl_binary}.get(suffix)
    if reader is None:
        return None
    raw = Path(path).read_bytes()
    try:
        mesh = reader(raw)
    except (ValueError, TypeError, IndexError, OverflowError, UnicodeDecodeError):  # not plain: trimesh decides
        return None
    if mesh is None:
        return None
    vertices, faces = mesh
    return np.asarray(vertices, dtype=np.float64), np.asarray(faces, dtype=np.int64).reshape(-1, 3)


def _off(raw: bytes) -> Mesh | None:
    """trimesh.exchange.off.load_off on a plain file: `OFF`, the counts, V lines of coordinates, F triangles."""
    text = raw.decode("utf-8")
    if "#" in text:  # trimesh's comment stripping has its own quirks: leave commented files to it
        return None
    text = text.strip()
    if not text.startswith("OFF") or len(text) < 4 or not text[3].isspace():
        return None  # COFF, NOFF, a prefix before the keyword ...
    splits = [line.strip() for line in text[3:].splitlines()]
    splits = [line for line in splits if line]
    head = np.array(splits[0].split(), dtype=np.int64)
    if head.size < 2:
        return None
    n_vertices, n_faces = int(head[0]), int(head[1])
    if n_vertices <= 0 or n_faces <= 0 or len(splits) < 1 + n_vertices + n_faces:
        return None
    rows = [line.split() for line in splits[1: n_vertices + 1]]
    if any(len(r) < 3 for r in rows):
        return None
    vertices = np.array([r[:3] for r in rows], dtype=np.float64).reshape((n_vertices, 3))
    lines = [line.split() for line in splits[n_vertices + 1: n_vertices + n_faces + 1]]
    if any(len(line) < 4 or line[0] != "3" for line in lines):
        return None  # polygons: trimesh triangulates them its own way
    faces = np.array([line[1:4] for line in lines], dtype=np.int64)
    if faces.min() < 0 or faces.max() >= n_vertices:
        return None  # trimesh refuses these with its message
    return vertices, faces


def _stl_binary(raw: bytes) -> Mesh | None:
    """trimesh.exchange.stl.load_stl_binary: taken when the length matches the header's triangle count."""
    if len(raw) < 84:
        return None
    count = int(np.frombuffer(raw[80:84], dtype="<u4")[0])
    if count == 0 or len(raw) - 84 != count * _STL_RECORD.itemsize:
        return None  # ASCII STL, or not an STL trimesh would read as binary
    blob = np.frombuffer(raw[84:], dtype=_STL_RECORD)
    return blob["vertices"].reshape((-1, 3)), np.arange(count * 3).reshape((-1, 3))


def _ply(raw: bytes) -> Mesh | None:
    """trimesh.exchange.ply.load_ply on a plain file: `element vertex` (scalar properties, x y z among them)
    then `element face` (one `property list <count> <index> vertex_indices`), every face a triangle."""
    header, start = _ply_header(raw)
    if header is None:
        return None
    ascii_, vertex_props, n_vertices, (count_type, index_type, index_name), n_faces = header
    if n_vertices <= 0 or n_faces <= 0:
        return None
    if ascii_:
        return _ply_ascii(raw[start:], vertex_props, n_vertices, index_type, n_faces)
    vertex_dtype = np.dtype([(name, "<" + t) for name, t in vertex_props])
    face_dtype = np.dtype([(index_name, [("f0", "<" + count_type), ("f1", "<" + index_type, (3,))])])
    body = raw[start:]
    if len(body) != n_vertices * vertex_dtype.itemsize + n_faces * face_dtype.itemsize:
        return None
    vertex_data = np.frombuffer(body, dtype=vertex_dtype, count=n_vertices)
    face_data = np.frombuffer(body, dtype=face_dtype, count=n_faces, offset=n_vertices * vertex_dtype.itemsize)
    if not (face_data[index_name]["f0"] == 3).all():
        return None
    vertices = np.column_stack([vertex_data[c] for c in "xyz"])
    return vertices, face_data[index_name]["f1"]


def _ply_header(raw: bytes) -> tuple[tuple | None, int]:
    """(ascii, vertex properties [(name, numpy type)], V, (count type, index type, index name), F) and where
    the data starts, or (None, 0) for anything but the plain header."""
    pos, lines = 0, []
    while True:
        end = raw.find(b"\n", pos)
        if end < 0:
            return None, 0
        lines.append(raw[pos:end].decode("utf-8").strip())
        pos = end + 1
        if "end_header" in lines[-1].split():  # trimesh's test: the word anywhere in the line
            if lines[-1] != "end_header":
                return None, 0
            break
        if len(lines) > 200:
            return None, 0
    if len(lines) < 3 or lines[0] != "ply" or lines[1] not in ("format ascii 1.0", "format binary_little_endian 1.0"):
        return None, 0
    elements: list[tuple[str, int, list[list[str]]]] = []
    for line in lines[2:-1]:
        words = line.split()
        if not words or "texturefile" in line.lower():
            return None, 0
        if words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "element" and len(words) == 3:
            elements.append((words[1], int(words[2]), []))
        elif words[0] == "property" and elements:
            elements[-1][2].append(words[1:])
        else:
            return None, 0
    if [e[0] for e in elements] != ["vertex", "face"]:
        return None, 0
    (_, n_vertices, vprops), (_, n_faces, fprops) = elements
    if any(len(p) != 2 or p[0] not in _PLY_TYPES or p[1] in _PLY_TEXCOORDS for p in vprops):
        return None, 0
    vertex_props = [(p[1], _PLY_TYPES[p[0]]) for p in vprops]
    names = [name for name, _ in vertex_props]
    if len(set(names)) != len(names) or not {"x", "y", "z"} <= set(names):
        return None, 0
    if len(fprops) != 1 or len(fprops[0]) != 4 or fprops[0][0] != "list" or fprops[0][3] not in _PLY_FACE_INDICES:
        return None, 0
    count_type, index_type = _PLY_TYPES[fprops[0][1]], _PLY_TYPES[fprops[0][2]]
    if count_type[0] == "f" or index_type[0] == "f":
        return None, 0
    return (lines[1] == "format ascii 1.0", vertex_props, n_vertices, (count_type, index_type, fprops[0][3]),
            n_faces), pos


def _ply_ascii(body: bytes, vertex_props: list[tuple[str, str]], n_vertices: int, index_type: str,
               n_faces: int) -> Mesh | None:
    """trimesh.exchange.ply._ply_ascii's reading: each line by `np.fromstring(line, sep=" ")`, then each column
    cast to its property's type."""
    lines = str.splitlines(body.decode("utf-8"))
    if len(lines) < n_vertices + n_faces:
        return None
    rows = [np.fromstring(line, sep=" ") for line in lines[: n_vertices + n_faces]]
    if any(len(r) != len(vertex_props) for r in rows[:n_vertices]) or any(len(r) != 4 for r in rows[n_vertices:]):
        return None
    vertex_data = np.vstack(rows[:n_vertices])
    face_data = np.vstack(rows[n_vertices:])
    if not (face_data[:, 0] == 3).all():
        return None
    columns = {name: vertex_data[:, i: i + 1].astype("<" + t) for i, (name, t) in enumerate(vertex_props)}
    return np.column_stack([columns[c] for c in "xyz"]), face_data[:, 1:4].astype("<" + index_type)
