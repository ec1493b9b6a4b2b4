"""Where a catalog's source files come from: the catalog folder, or an installed offline data package.

Relative paths are resolved inside the catalog folder and may not escape it. Data that ships in a package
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
from nestcraft.hashing import file_digest

if TYPE_CHECKING:
    from nestcraft.catalog import Entry

# Install roots of the Debian data packages the shipped catalog uses.
DEBIAN_ROOTS: dict[str, tuple[str, ...]] = {
    "mricron-data": ("/usr/share/mricron",),
    "invesalius-examples": ("/usr/share/doc/invesalius-examples/examples", "/usr/share/invesalius-examples"),
}


def resolve_source(spec: str, catalog_dir: Path, entry: str) -> Path:
    """Turn a catalog path or data URI into an existing file path; errors name the entry and the problem."""
    if spec.startswith("deb:"):
        package, _, rel = spec[4:].partition("/")
        roots = DEBIAN_ROOTS.get(package)
        if roots is None:
            raise CatalogError(f"unknown Debian data package {package!r} in {spec!r} "
                               f"(known: {', '.join(sorted(DEBIAN_ROOTS))})", entry)
        for root in roots:
            path = Path(root) / rel
            if path.exists():
                return path
        raise InputError(f"{spec}: file not found; is the Debian package installed? (apt-get install {package})",
                         entry)
    if spec.startswith("pypi:"):
        dist, _, rel = spec[5:].partition("/")
        try:
            files = importlib.metadata.distribution(dist).files or []
        except importlib.metadata.PackageNotFoundError:
            raise InputError(f"{spec}: Python distribution {dist!r} is not installed (pip install {dist})",
                             entry) from None
        for f in files:
            if str(f) == rel:
                return Path(f.locate())
        raise InputError(f"{spec}: no file {rel!r} in the installed {dist}", entry)
    return resolve_relative(spec, catalog_dir, entry)


def resolve_relative(spec: str, catalog_dir: Path, entry: str) -> Path:
    """A path relative to the catalog folder that must stay inside it."""
    raw = Path(spec)
    if raw.is_absolute() or "://" in spec:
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
        spec = getattr(s.source, "mesh", None) or s.source.volume
        path = resolve_source(spec, catalog_dir, f"{entry.name}: structures.{s.name}")
        if not path.exists():
            raise InputError("file not found", str(path))
        out[s.name] = str(path)
    return out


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
