"""The catalog schema: one YAML file per model, validated with one clear error per mistake.

An entry lists its structures (a mesh file or a selection from a segmentation volume), the group each
belongs to (a group becomes one papermesh; several structures may share one), the role (`shell` shapes its
group's papermesh, `texture` is printed onto it), a colour, and the model options (face budget, print size,
paper, seed). See catalog/README.md for a field-by-field description.
"""

from __future__ import annotations

import math
import re
from collections import Counter
from pathlib import Path
from typing import Annotated, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    FiniteFloat,
    PositiveFloat,
    Tag,
    ValidationError,
    field_validator,
    model_validator,
)

from nestcraft.entry_yaml import MAX_DEPTH, read_entry_yaml, shown
from nestcraft.errors import CatalogError
from nestcraft.tolerances import TOL

NAME = r"^[a-z0-9][a-z0-9_-]*$"
COLOUR = re.compile(r"^#[0-9a-fA-F]{6}$")
DEFAULT_MODE = "inflation"  # smooth and seamless on any papermesh (see catalog/README.md, "Textures")
MAX_TEXTURES = 3  # one per process ink: C, M, Y
MAX_TEXT = 2_000  # characters of a title, provenance or licence
MAX_FACES = 10_000  # per papermesh: a net is cut by hand, and the unfolder's overlap test grows with faces^2
DENSITY_KG_M3 = 800.0  # paper and card: thickness = grammage / density (160 g/m2 -> 0.2 mm)


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class MeshSource(_Strict):
    """A surface mesh file (STL, OBJ, PLY, OFF, GLB), relative to the catalog folder or a data URI."""

    mesh: str
    scale: float = Field(1.0, gt=0, description="multiply coordinates by this to get millimetres")
    flat_base_mm: float | None = Field(
        None, gt=0, description="cut the surface flat this far (mm) above its lowest point, a base to stand on"
    )
    closing_mm: float = Field(
        0.0, ge=0, description="fill folds narrower than this (mm): a ball closing of the voxelized mesh"
    )
    grow_mm: float = Field(0.0, description="offset the (closed) surface outward (> 0) or inward (< 0), in mm")
    voxel_mm: float = Field(1.0, gt=0, description="grid pitch (mm) for closing_mm and grow_mm")


class Selection(_Strict):
    """Which voxels of a volume form a structure and how they are cleaned (see tasks/input/volume.py)."""

    labels: list[int] | None = None
    above: float | None = None
    below: float | None = None
    fill: Literal["none", "slices", "3d"] = "3d"
    opening_mm: float = Field(0.0, ge=0)
    closing_mm: float = Field(0.0, ge=0)
    max_closing_mm: float = Field(12.0, ge=0, description="closing is raised up to this until genus 0")
    closing_step_mm: float = Field(1.0, gt=0)
    grow_mm: float = Field(0.0, description="dilate (> 0) or erode (< 0) the final mask")
    largest_component: bool = True
    component_at_mm: tuple[float, float, float] | None = None
    inside: Selection | None = Field(None, description="keep only voxels inside this selection of the volume")
    inside_margin_mm: float = Field(0.0, ge=0)
    smooth_sigma_vox: float = Field(1.0, ge=0)

    @model_validator(mode="after")
    def _one_selection(self):
        if self.labels is None and self.above is None and self.below is None:
            raise ValueError("a volume source needs `labels` or a threshold (`above` and/or `below`)")
        if self.labels is not None and (self.above is not None or self.below is not None):
            raise ValueError("give either `labels` or thresholds (`above`/`below`), not both")
        if self.labels is not None and not self.labels:
            raise ValueError("`labels` is empty")
        return self


class VolumeSource(Selection):
    """One closed surface extracted from a NIfTI volume (label ids or an intensity range)."""

    volume: str
    flat_base_mm: float | None = Field(
        None, gt=0, description="cut the surface flat this far (mm) above its lowest point, a base to stand on"
    )


class Bumps(_Strict):
    """Seeded sinusoidal ripples on a procedural surface (the ripple field of nestcraft.shapes.bumpy)."""

    amplitude: float = Field(0.05, ge=0, le=0.3, description="largest radial change, as a share of the radius")
    count: int = Field(12, ge=1, le=64, description="number of ripples")
    frequency: float = Field(6.0, ge=2, le=24, description="highest ripple frequency, radians per unit radius")
    seed: int = 0


class ProceduralSource(_Strict):
    """A dense closed genus-0 surface generated at build time from parameters (see tasks/input/procedural.py)."""

    procedural: Literal["ellipsoid", "superellipsoid", "bean", "lens", "chamber"]
    radii_mm: tuple[PositiveFloat, PositiveFloat, PositiveFloat] = Field(
        description="half extents along x, y, z before rotation (lens: z is the half thickness)"
    )
    centre_mm: tuple[FiniteFloat, FiniteFloat, FiniteFloat] = (0.0, 0.0, 0.0)
    rotate_deg: tuple[FiniteFloat, FiniteFloat, FiniteFloat] = Field(
        (0.0, 0.0, 0.0), description="about the fixed x, then y, then z axes"
    )
    power: tuple[Annotated[float, Field(ge=1, le=10)], Annotated[float, Field(ge=1, le=10)]] | None = Field(
        None, description="superellipsoid exponents (xy, z), or one for both; default 4 (a rounded box)"
    )
    bend_deg: float | None = Field(None, ge=0, le=180, description="bean: bend of the long x axis; default 60")
    bumps: Bumps | None = None
    subdivisions: int = Field(4, ge=2, le=6, description="icosphere level: 20 * 4**subdivisions faces")

    @field_validator("power", mode="before")
    @classmethod
    def _power_pair(cls, v):
        return (v, v) if isinstance(v, int | float) and not isinstance(v, bool) else v

    @model_validator(mode="after")
    def _shape_parameters(self):
        if self.power is not None and self.procedural != "superellipsoid":
            raise ValueError(f"`power` applies only to `procedural: superellipsoid`, not {self.procedural}")
        if self.bend_deg is not None and self.procedural != "bean":
            raise ValueError(f"`bend_deg` applies only to `procedural: bean`, not {self.procedural}")
        if self.procedural == "bean":
            from nestcraft.tasks.input.procedural import DEFAULT_BEND_DEG, max_bend_deg

            bend = DEFAULT_BEND_DEG if self.bend_deg is None else self.bend_deg
            limit = max_bend_deg(self.radii_mm, self.bumps.amplitude if self.bumps else 0.0)
            if bend > limit:
                raise ValueError(
                    f"`bend_deg` {bend:g} is too strong for radii_mm {list(self.radii_mm)}: at most "
                    f"{limit:.4g} (a longer x radius or a thinner y radius allows more)"
                )
        return self


_SOURCE_KINDS = {"mesh": MeshSource, "volume": VolumeSource, "procedural": ProceduralSource}


def _source_kind(value) -> str | None:
    if isinstance(value, dict):
        return next((kind for kind in _SOURCE_KINDS if kind in value), None)
    return next((kind for kind, cls in _SOURCE_KINDS.items() if type(value) is cls), None)


Source = Annotated[
    Annotated[MeshSource, Tag("mesh")]
    | Annotated[VolumeSource, Tag("volume")]
    | Annotated[ProceduralSource, Tag("procedural")],
    Discriminator(
        _source_kind,
        custom_error_type="source_kind",
        custom_error_message="expected a mapping with `mesh: FILE`, `volume: FILE` or `procedural: SHAPE`",
    ),
]


class Structure(_Strict):
    name: str = Field(pattern=NAME)
    source: Source
    group: str | None = Field(None, pattern=NAME, description="papermesh this structure belongs to; default: name")
    role: Literal["shell", "texture"] = "shell"
    colour: str = "#d9d9d9"
    detail: bool = Field(False, description="shell only: also print this surface's own detail onto its papermesh")
    ink: Literal["C", "M", "Y"] | None = Field(None, description="texture (or detail) ink: cyan, magenta, yellow")
    mode: Literal["inflation", "clipping", "cube"] | None = Field(
        None, description=f"how the texture is projected (default {DEFAULT_MODE}; see tasks/projection/rays.py)")
    near_mm: float | None = Field(None, ge=0, description="clipping: shallowest depth shown, mm below the paper")
    far_mm: float | None = Field(None, gt=0, description="clipping: deepest depth shown, mm below the paper")

    @field_validator("colour")
    @classmethod
    def _colour(cls, v: str) -> str:
        if not COLOUR.match(v):
            raise ValueError(f"expected a colour like '#a1b2c3', got {v!r}")
        return v.lower()

    @field_validator("ink", mode="before")
    @classmethod
    def _ink(cls, v):
        return v.upper() if isinstance(v, str) else v

    @model_validator(mode="after")
    def _projection(self):
        if self.detail and self.role != "shell":
            raise ValueError("`detail` applies to shell structures (a texture is printed anyway)")
        set_fields = [f for f in ("ink", "mode", "near_mm", "far_mm") if getattr(self, f) is not None]
        if not self.textured:
            if set_fields:
                raise ValueError(f"`{set_fields[0]}` applies only to `role: texture` or a shell with `detail: true`")
            return self
        if self.ink is None:
            raise ValueError("`ink` is required on a texture: C, M or Y")
        window = [f for f in ("near_mm", "far_mm") if getattr(self, f) is not None]
        if window and self.projection_mode != "clipping":
            raise ValueError(f"`{window[0]}` applies only to `mode: clipping` (mode is {self.projection_mode})")
        if self.projection_mode == "clipping":
            if self.far_mm is None:
                raise ValueError("`far_mm` is required with `mode: clipping` (deepest depth shown, mm)")
            if not (self.near_mm or 0.0) < self.far_mm:
                raise ValueError(f"`near_mm`..`far_mm` is an empty or negative depth range ({self.near_mm or 0:g} "
                                 f"to {self.far_mm:g} mm): far_mm must be deeper than near_mm")
        return self

    @property
    def group_name(self) -> str:
        return self.group or self.name

    @property
    def textured(self) -> bool:
        """Printed onto its group's papermesh: a texture, or a shell's own detail."""
        return self.role == "texture" or self.detail

    @property
    def projection_mode(self) -> str:
        return self.mode or DEFAULT_MODE


class GroupOptions(_Strict):
    faces: int | None = Field(None, ge=4, le=MAX_FACES, description="face budget of this group's papermesh")
    view: int = Field(0, ge=0, description="cut this level along the view ranked here among distinct planes "
                      "(0 = best, 1 = the second best; later ones are still tried if it fails)")
    min_edge_mm: float | None = Field(None, ge=TOL.cut_min_edge_mm, le=TOL.min_edge_mm,
                                      description="shortest edge of this group's papermesh at print scale (default "
                                      f"{TOL.min_edge_mm:g} mm; down to the {TOL.cut_min_edge_mm:g} mm a cut piece "
                                      "may have, so a small, thin structure keeps more faces)")


class Options(_Strict):
    faces: int = Field(150, ge=4, le=MAX_FACES, description="default face budget per papermesh")
    size_mm: float = Field(200.0, gt=0, description="largest dimension of the assembled model")
    paper: str = Field("A4", description="A4, A3, Letter, Legal, Tabloid or WxH in mm (e.g. 210x297)")
    margin_mm: float = Field(10.0, gt=0, description="printer margin on every side of a page (mm)")
    paper_mm: float | None = Field(None, gt=0, le=5, description="paper thickness (mm); default grammage / 800 kg/m3")
    clearance_mm: float = Field(1.0, ge=0, description="gap between an inner papermesh and its parent")
    seed: int = 0
    views: int = Field(256, ge=16, le=4096, description="view directions ranked by viewpoint entropy")
    cut_attempts: int = Field(6, ge=1, le=64, description="planes cut (and tested) per level before giving up")
    stability: bool = Field(True, description="accept a cut only if the model stands, assembled and opened")
    grammage_gsm: float = Field(160.0, gt=0, description="paper grammage (masses in the stability test)")
    dpi: int = Field(300, ge=150, le=1200, description="print resolution of projected textures (pixels per inch)")
    bleed_mm: float = Field(1.0, ge=0, le=5, description="projected textures extend this far past the cut lines")
    guide: bool = Field(True, description="add the assembly guide pages (build order, piece previews, opened "
                        "levels) after the instructions")

    @field_validator("paper")
    @classmethod
    def _paper(cls, v: str) -> str:
        from nestcraft.tasks.print.paper import parse_paper

        parse_paper(v)  # ValueError: unknown name or a bad WxH
        return v

    @model_validator(mode="after")
    def _margin_fits(self):
        from nestcraft.errors import UnfoldError
        from nestcraft.tasks.print.paper import page_frame

        try:  # the same check as the layout's: margins plus the header and footer bands
            page_frame(self.paper, self.margin_mm)
        except UnfoldError as exc:
            raise ValueError(exc.problem) from None
        return self

    @property
    def paper_thickness_mm(self) -> float:
        """`paper_mm`, else derived from the grammage: g/m2 over kg/m3 is mm (160 g/m2 card: 0.2 mm)."""
        return self.paper_mm if self.paper_mm is not None else self.grammage_gsm / DENSITY_KG_M3


class Entry(_Strict):
    name: str = Field(pattern=NAME)
    title: str = Field(max_length=MAX_TEXT)
    provenance: str = Field(max_length=MAX_TEXT)
    licence: str = Field(max_length=MAX_TEXT)
    procedural: bool = False
    options: Options = Options()
    structures: list[Structure] = Field(min_length=1)
    groups: dict[str, GroupOptions] = Field(default_factory=dict)

    @model_validator(mode="after")
    def _consistent(self):  # linear in the structures: an entry of 4,000 checks in a blink
        dupes = sorted(n for n, k in Counter(s.name for s in self.structures).items() if k > 1)
        if dupes:
            raise ValueError(f"structure names must be unique; repeated: {', '.join(dupes)}")
        shells = {s.group_name for s in self.structures if s.role == "shell"}
        for s in self.structures:
            if s.role == "texture" and s.group_name not in shells:
                raise ValueError(f"structure {s.name!r} is a texture on group {s.group_name!r}, "
                                 "which has no shell structure")
        generated = [s.name for s in self.structures if isinstance(s.source, ProceduralSource)]
        if generated and not self.procedural:
            raise ValueError(f"structures {', '.join(generated)} are procedural: set `procedural: true` so the model "
                             "is labelled as generated, not measured")
        for g in self.groups:
            if g not in shells:
                raise ValueError(f"groups.{g}: no shell structure belongs to this group (empty group)")
        by_group: dict[str, list[tuple[int, Structure]]] = {}
        for i, s in enumerate(self.structures):
            if s.textured:
                by_group.setdefault(s.group_name, []).append((i, s))
        for g in shells:
            textures = by_group.get(g, [])
            if len(textures) > MAX_TEXTURES:
                raise ValueError(f"group {g!r} has {len(textures)} textures ({', '.join(s.name for _, s in textures)}"
                                 f"); at most {MAX_TEXTURES}, one per ink C, M, Y")
            inks: dict[str, str] = {}
            for i, s in textures:
                if s.ink in inks:
                    raise ValueError(f"structures[{i}].ink: {s.ink} is already the ink of {inks[s.ink]!r} on group "
                                     f"{g!r}; each texture of a group needs its own ink (C, M, Y)")
                inks[s.ink] = s.name
        return self

    def face_budget(self, group: str) -> int:
        opts = self.groups.get(group)
        return opts.faces if opts and opts.faces is not None else self.options.faces

    def min_edge_mm(self, group: str) -> float:
        opts = self.groups.get(group)
        return opts.min_edge_mm if opts and opts.min_edge_mm is not None else TOL.min_edge_mm

    def view_start(self, group: str) -> int:
        opts = self.groups.get(group)
        return opts.view if opts else 0

    def textures(self, group: str) -> list[Structure]:
        """The structures printed onto a group's papermesh (textures and detail shells), in catalog order."""
        return [s for s in self.structures if s.textured and s.group_name == group]

    def group_names(self) -> list[str]:
        """Shell groups in catalog order."""
        return list(dict.fromkeys(s.group_name for s in self.structures if s.role == "shell"))


def load_entry(path: str | Path) -> Entry:
    """Read and validate one catalog YAML; every mistake is reported with the file and the field.

    The file is read by `nestcraft.entry_yaml.read_entry_yaml` (size-checked before reading, UTF-8, no repeated
    key, bounded nesting and aliases), and the entry's `name` must be its file name.
    """
    path = Path(path)
    source = str(path)
    doc = read_entry_yaml(path)
    if not isinstance(doc, dict):
        raise CatalogError("expected a mapping of fields at the top level", source)
    try:
        entry = Entry.model_validate(doc)
    except ValidationError as exc:
        raise CatalogError(describe_errors(exc), source) from None
    except RecursionError:
        raise CatalogError(f"nested deeper than {MAX_DEPTH} levels", source) from None
    stem = path.name.removesuffix(".yaml").removesuffix(".yml")
    if entry.name != stem:
        raise CatalogError(f"name: {entry.name!r} differs from the file name {path.name!r}; they must match "
                           "(builds, manifests and outputs are keyed by the name)", source)
    return entry


def describe_errors(exc: ValidationError, prefix: str = "") -> str:
    """A pydantic ValidationError as one line: the first few problems, each `field: problem`."""
    errors = exc.errors()
    head = [_describe({**e, "loc": (prefix, *e["loc"]) if prefix else e["loc"]}) for e in errors[:5]]
    return "; ".join(head) + (f"; and {len(errors) - 5} more" if len(errors) > 5 else "")


def _describe(err: dict) -> str:
    loc = ".".join(f"[{p}]" if isinstance(p, int) else str(p) for p in err["loc"]).replace(".[", "[")
    # Drop pydantic's union-branch tag ("mesh", "volume", "procedural") that follows `source` in the field path.
    loc = re.sub(r"(source)\.(mesh|volume|procedural)(?=\.|$)", r"\1", loc)
    kind = err["type"]
    if kind == "extra_forbidden":
        return f"{shown(loc, 120, quote=False)}: unknown field"
    if kind == "missing":
        return f"{loc}: required field missing"
    msg = shown(err["msg"].removeprefix("Value error, "), 300, quote=False)
    got = err.get("input")
    if kind == "finite_number" or (isinstance(got, float) and not math.isfinite(got)):
        msg = "expected a finite number"
    if kind not in ("value_error",) and not isinstance(got, dict | list):
        msg = f"{msg} (got {shown(got)})"
    return f"{loc}: {msg}" if loc else msg
