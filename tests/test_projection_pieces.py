"""Projection by piece: a per-piece call stores its group's bytes, and the raster equals a brute-force one."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import shapely
import xarray as xr

from nestcraft.errors import InputError
from nestcraft.net import Net, net_to_dataset
from nestcraft.store import Store
from nestcraft.tasks.projection.raster import rasterize
from nestcraft.tasks.projection.rays import per_face
from nestcraft.tasks.projection.step import merge_projections, project_textures
from nestcraft.tasks.unfold.unfolder import unfold
from tests.conftest import icosphere


@pytest.fixture(scope="module")
def ball_piece():
    V, F = icosphere(1, 20.0)
    result = unfold(V, F, "ball", seed=0, workers=1, max_iterations=400)
    assert len(result.pieces) == 1
    return result.pieces[0]


def test_a_call_per_piece_stores_what_the_group_call_stores(tmp_path, ball_piece):
    store = Store(tmp_path / "store.zarr")
    moved = dataclasses.replace(ball_piece, name="ball/bottom.1", base="ball/bottom", split="page",
                                faces_2d=np.asarray(ball_piece.faces_2d) + 150.0)  # a page-split patch
    top = dataclasses.replace(ball_piece, name="ball/top", base="ball/top")
    net = Net(pages=[(297.0, 420.0)], pieces=[top, moved])
    net_ref, _ = store.put("net", net_to_dataset(net))
    V, F = icosphere(2, 5.0, (9.0, 2.0, 0.5))  # off centre: some rays miss it
    egg = xr.Dataset({"vertices": (("vertex", "xyz"), V), "faces": (("face", "corner"), F)})
    egg_ref, _ = store.put("surface", egg)
    tex = {"ball": [{"name": "egg", "ref": egg_ref, "mode": "inflation", "near_mm": None, "far_mm": None}]}
    kw = dict(net_ref=net_ref, textures=tex, mm_per_unit=1.0, store_url=store.url, dpi=60)
    whole = project_textures.fn(**kw)["refs"]
    assert sorted(whole) == ["ball/bottom.1", "ball/top"]
    one = {}
    for name in ("ball/bottom", "ball/top"):  # a piece takes its patches
        part = project_textures.fn(**kw, pieces=[name])["refs"]
        assert list(part) == [{"ball/bottom": "ball/bottom.1"}.get(name, name)]
        one.update(part)
    assert one == whole  # content-addressed: the same artifacts, byte for byte
    parts = [project_textures.fn(**kw, pieces=[name]) for name in ("ball/top", "ball/bottom")]
    merged, group = merge_projections(parts), project_textures.fn(**kw)
    assert merged["refs"] == group["refs"] and list(merged["refs"]) == sorted(group["refs"])
    assert merged["stats"]["rays"] == group["stats"]["rays"] and merged["stats"]["dpi"] == 60
    hit = store.get(whole["ball/top"])["hit"].values
    assert 0 < hit.sum() < hit.size
    with pytest.raises(InputError, match="ball/side"):
        project_textures.fn(**kw, pieces=["ball/side"])


def test_the_raster_is_the_brute_force_one(ball_piece):
    """Every pixel centre: the lowest face holding it, else (within the bleed) the nearest face, lowest of
    equals; nothing else covered. Checked against distances to every face (shapely)."""
    tris = np.asarray(ball_piece.faces_2d, float)
    bleed = 1.5
    r = rasterize(tris, 40.0, bleed)
    H, W = r.shape
    yy, xx = np.mgrid[0:H, 0:W]
    centres = np.stack([r.x0 + (xx.ravel() + 0.5) * r.px, r.y0 + (yy.ravel() + 0.5) * r.px], axis=1)
    polys = shapely.polygons(tris)
    dist = shapely.distance(polys[None, :], shapely.points(centres)[:, None])  # (H * W, F)
    got = np.full(H * W, -1)
    got[r.rows.astype(np.int64) * W + r.cols] = r.face
    inside = dist.min(axis=1) < 1e-9
    assert (got[inside] == np.argmax(dist[inside] < 1e-9, axis=1)).all()
    clear = (dist.min(axis=1) > 1e-6) & (dist.min(axis=1) < bleed - 1e-6)  # away from ties at the rim
    assert clear.sum() > 100
    assert (got[clear] >= 0).all()
    assert np.allclose(dist[clear, got[clear]], dist[clear].min(axis=1), atol=1e-9)
    assert (got[dist.min(axis=1) > bleed + 1e-6] == -1).all()


def test_per_face_without_the_column_of_ones_is_the_full_sum():
    rng = np.random.default_rng(5)
    corners, face = rng.normal(size=(7, 3, 4)), rng.integers(0, 7, 500)
    xy = rng.normal(size=(500, 2))
    full = per_face(face, np.column_stack([xy, np.ones(500)]), corners)
    assert np.array_equal(per_face(face, xy, corners), full)  # bit for bit
    assert np.allclose(full, np.einsum("pk,pkm->pm", np.column_stack([xy, np.ones(500)]), corners[face]))
