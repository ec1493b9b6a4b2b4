"""Where a catalog's source files come from: the catalog folder, or an installed offline data package.

Relative paths are resolved inside the catalog folder and may not escape it (nor may a URI's path escape its
package's folder, by `..` or by a symlink). Data that ships in a package
registry is named by URI instead of by an absolute path, so entries stay portable:
- `deb:<package>/<path>`: a Debian data package (e.g. `deb:mricron-data/templates/ch2.nii.gz`);
- `pypi:<distribution>/<path>`: a file inside an installed Python distribution.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
from pathlib import Path
from typing import TYPE_CHECKING

from nestcraft.errors import CatalogError, InputError
from nestcraft.geometry.mesh_io import MESH_SUFFIXES, mesh_suffix
from nestcraft.hashing import file_digest

if TYPE_CHECKING:
    from nestcraft.catalog import Entry

# Install roots of the Debian data packages the shipped catalog uses.
DEBIAN_ROOTS: dict[str, tuple[str, ...]] = {
    "mricron-data": ("/usr/share/mricron",),
    "invesalius-examples": ("/usr/share/doc/invesalius-examples/examples", "/usr/share/invesalius-examples"),
}


def resolve_source(spec: str, catalog_dir: Path, entry: str) -> Path:
    """Turn a catalog path or data URI into a file path inside its package's or the catalog's own folder.

    Errors name the entry (and field) and the URI. Whatever the scheme, a path with a `..`, `.` or empty
    segment, an absolute path, a backslash, a NUL or a percent escape (nothing is URL-decoded) is refused, and
    so is a file that resolves, through symlinks, outside its folder.
    """
    if "\x00" in spec:
        raise CatalogError(f"source {spec!r} contains a NUL character", entry)
    if spec.startswith("deb:"):
        package, rel = _split_uri(spec, "deb:", entry)
        roots = DEBIAN_ROOTS.get(package)
        if roots is None:
            raise CatalogError(f"unknown Debian data package {package!r} in {spec!r} "
                               f"(known: {', '.join(sorted(DEBIAN_ROOTS))})", entry)
        for root in roots:
            path = Path(root) / rel
            if path.exists():
                return _inside(path, Path(root), spec, f"the Debian package folder {root}", entry)
        raise InputError(f"{spec}: file not found; is the Debian package installed? (apt-get install {package})",
                         entry)
    if spec.startswith("pypi:"):
        dist, rel = _split_uri(spec, "pypi:", entry)
        try:
            distribution = importlib.metadata.distribution(dist)
        except (importlib.metadata.PackageNotFoundError, ValueError):
            raise InputError(f"{spec}: Python distribution {dist!r} is not installed{_install_hint(dist)}",
                             entry) from None
        for f in distribution.files or []:
            if str(f) == rel:
                site = Path(distribution.locate_file(""))
                top = site / rel.split("/", 1)[0] if "/" in rel else site  # the package's own folder
                return _inside(Path(f.locate()), top, spec, f"the folder {top} of {dist}", entry)
        raise InputError(f"{spec}: no file {rel!r} in the installed {dist}", entry)
    return resolve_relative(spec, catalog_dir, entry)


def _install_hint(dist: str) -> str:
    """What to do about a missing distribution: a close match among the installed ones (a typo), else how to
    install it, checking its name on PyPI first: a mistyped name may be someone else's package."""
    import difflib

    installed = sorted({d.metadata["Name"] for d in importlib.metadata.distributions() if d.metadata["Name"]})
    close = difflib.get_close_matches(dist, installed, n=1, cutoff=0.8)
    if close:
        return f"; did you mean {close[0]!r} (installed)?"
    return f" (pip install {dist}, once you have checked that this is the package that ships the file)"


def _split_uri(spec: str, scheme: str, entry: str) -> tuple[str, str]:
    """(package, path inside it) of a `deb:`/`pypi:` URI whose path is plain: relative, no `.`/`..`/empty
    segments, no backslash, no percent escape."""
    package, _, rel = spec[len(scheme):].partition("/")
    what = f"{scheme[:-1]} URI {spec!r}"
    if not package or not rel:
        raise CatalogError(f"{what} must be {scheme}<package>/<path inside the package>", entry)
    if "%" in spec:
        raise CatalogError(f"{what} has a percent escape; nothing is URL-decoded, write the path as it is", entry)
    if "\\" in rel or rel.startswith("/") or Path(rel).is_absolute():
        raise CatalogError(f"{what} has an absolute path; the path must be relative to the package", entry)
    if any(part in ("", ".", "..") for part in rel.split("/")):
        raise CatalogError(f"{what} has an empty, '.' or '..' segment; the path must stay inside the package",
                           entry)
    return package, rel


def _inside(path: Path, root: Path, spec: str, where: str, entry: str) -> Path:
    """`path` if it resolves (symlinks followed) inside `root`, else a CatalogError naming the URI."""
    real = path.resolve()
    if not real.is_relative_to(root.resolve()):
        raise CatalogError(f"source {spec!r} resolves to {real}, outside {where}", entry)
    return path


def resolve_relative(spec: str, catalog_dir: Path, entry: str) -> Path:
    """A path relative to the catalog folder that must stay inside it (symlinks followed)."""
    raw = Path(spec)
    if raw.is_absolute() or "://" in spec or spec.startswith("file:") or "\\" in spec:
        raise CatalogError(f"source path {spec!r} must be relative to the catalog folder "
                           "(or a deb:/pypi: data URI)", entry)
    base = catalog_dir.resolve()
    path = (base / raw).resolve()
    if not path.is_relative_to(base):
        raise CatalogError(f"source path {spec!r} escapes the catalog folder {base}", entry)
    return path


def resolve_sources(entry: Entry, catalog_dir: Path) -> dict[str, str | None]:
    """Absolute file path of every structure's source (None for a procedural source: it has no file);
    fails before any step runs if one is missing."""
    out: dict[str, str | None] = {}
    for s in entry.structures:
        if getattr(s.source, "procedural", None):  # generated at build time from its parameters
            out[s.name] = None
            continue
        field = "mesh" if getattr(s.source, "mesh", None) else "volume"
        spec = getattr(s.source, field)
        path = resolve_source(spec, catalog_dir, f"{entry.name}: structures.{s.name}.source.{field}")
        if not path.exists():
            raise InputError("file not found", str(path))
        if not path.is_file():
            raise InputError(f"is a folder, not a {field} file (structures.{s.name}.source.{field})", str(path))
        out[s.name] = str(path)
    return out


def check_sources(entry: Entry, catalog_dir: Path) -> dict[str, str | None]:
    """`resolve_sources`, then the cheap checks a build would otherwise fail on late: no source file is
    empty, every mesh is in a format the loader reads (a .vtp failed 16-19 s into a build, once Prefect was
    up), and every NIfTI volume's header declares dimensions that fit in memory (read without its voxels)."""
    paths = resolve_sources(entry, catalog_dir)
    for s in entry.structures:
        path = paths[s.name]
        if path is None:
            continue
        if Path(path).stat().st_size == 0:
            raise InputError("file is empty", path)
        if getattr(s.source, "mesh", None) and mesh_suffix(path) not in MESH_SUFFIXES:
            raise CatalogError(f"unsupported mesh format {mesh_suffix(path)!r} (expected one of "
                               f"{', '.join(sorted(MESH_SUFFIXES))}; convert it first, e.g. VTK's .vtp to .ply)",
                               f"{entry.name}: structures.{s.name}.source.mesh {path}")
        if getattr(s.source, "volume", None) and path.lower().endswith((".nii", ".nii.gz")):
            from nestcraft.tasks.input.volume import read_volume_header

            read_volume_header(path)
    return paths


def check_labels(entry: Entry, paths: dict[str, str | None]) -> None:
    """Every label a volume source selects is in its volume (each volume read once): what `catalog validate`
    adds to `check_sources`, as it reads the voxels (a build finds a missing label in its load step)."""
    import numpy as np

    from nestcraft.tasks.input.volume import read_volume

    present: dict[str, np.ndarray] = {}
    for s in entry.structures:
        labels = getattr(s.source, "labels", None)
        path = paths.get(s.name)
        if not labels or path is None:
            continue
        if path not in present:
            present[path] = np.unique(np.asarray(read_volume(path).data))
        missing = sorted(set(labels) - set(present[path].tolist()))
        if missing:
            held = present[path]
            raise CatalogError(f"label(s) {', '.join(map(str, missing))} are not in the volume (it holds "
                               f"{len(held)} values, {held.min():g} to {held.max():g})",
                               f"{entry.name}: structures.{s.name}.source.labels {path}")


def entry_fingerprint(entry_path: str | Path) -> str:
    """Hash of what a build depends on: the entry file (which holds procedural sources' parameters), its
    source files' bytes, the code version."""
    from nestcraft import __version__
    from nestcraft.catalog import load_entry

    entry = load_entry(entry_path)
    h = hashlib.sha256(Path(entry_path).read_bytes())
    h.update(__version__.encode())
    for path in resolve_sources(entry, Path(entry_path).resolve().parent).values():
        if path is not None:
            h.update(file_digest(path).encode())
    return h.hexdigest()[:32]
