"""Voxel remesh of meshes that are not watertight (g2g/objects/remesh.py) and its use by mesh_dir.

Every mesh is written by the test; each volume is checked against the exact volume of the solid the
mesh was made from (boxes: side products; overlapping boxes: inclusion-exclusion; the sphere: the
closed icosphere before its holes were cut).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from g2g.cli import main
from g2g.config import ConfigError, load_config
from g2g.experiment import ExperimentConfig
from g2g.objects import ObjectSetError, load_object_set, prepare_mesh
from g2g.objects.remesh import enclosed_volume, voxel_remesh

BOX = (0.1, 0.06, 0.04)


@pytest.fixture(autouse=True)
def fresh_cache(monkeypatch, tmp_path):
    """Each test prepares its meshes itself (a shared prepared-mesh cache would answer from another code's run)."""
    monkeypatch.setenv("G2G_CACHE", str(tmp_path / "cache"))


@pytest.fixture
def no_caps(monkeypatch, tmp_path):
    """Every mesh as one that caps cannot close (g2g.objects.holes gives up): the voxel remesh's path, with a
    fresh prepared-mesh cache (entries made with caps are not read)."""
    import g2g.objects.holes

    monkeypatch.setattr(g2g.objects.holes, "close_holes", lambda mesh: None)
    monkeypatch.setenv("G2G_CACHE", str(tmp_path / "cache"))


def box_without_top() -> trimesh.Trimesh:
    """A box with its +z face removed: one hole of 16 edges (fill_holes closes only 3- and 4-edge holes)."""
    box = trimesh.creation.box(extents=BOX).subdivide().subdivide()
    box.update_faces(np.nonzero(box.face_normals[:, 2] < 0.5)[0])
    return box


def box_with_fin() -> trimesh.Trimesh:
    """A closed box plus one triangle on one of its edges: that edge has three faces (non-manifold)."""
    box = trimesh.creation.box(extents=BOX)
    a, b = box.edges_unique[0]
    apex = box.vertices[[a, b]].mean(axis=0) + 0.03 * np.ones(3) / np.sqrt(3)
    return trimesh.Trimesh(np.vstack([box.vertices, apex]), np.vstack([box.faces, [a, b, len(box.vertices)]]), process=False)


def overlapping_boxes_with_sheet() -> tuple[trimesh.Trimesh, float]:
    """Two closed boxes that overlap, as one mesh, plus a loose internal sheet; and the union's exact volume."""
    a = trimesh.creation.box(bounds=[[0, 0, 0], [0.06, 0.04, 0.04]])
    b = trimesh.creation.box(bounds=[[0.03, 0.01, 0.01], [0.09, 0.05, 0.05]])
    sheet = trimesh.Trimesh([[0.015, 0, 0], [0.015, 0.04, 0], [0.015, 0.04, 0.04], [0.015, 0, 0.04]], [[0, 1, 2], [0, 2, 3]])
    union = 2 * 0.06 * 0.04 * 0.04 - 0.03 * 0.03 * 0.03
    return trimesh.util.concatenate([a, b, sheet]), union


def sphere_with_holes() -> tuple[trimesh.Trimesh, trimesh.Trimesh]:
    """An icosphere (r = 5 cm) with four round holes of 25 degrees, away from its z extremes; and the closed one."""
    sphere = trimesh.creation.icosphere(3, radius=0.05)
    dirs = np.array([[1, 0, 0], [0, -1, 0], [0, 0.7, 0.7], [-0.6, 0.6, -0.5]])
    dirs = dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
    cut = (sphere.triangles_center / 0.05 @ dirs.T > np.cos(np.radians(25))).any(axis=1)
    holed = sphere.copy()
    holed.update_faces(np.nonzero(~cut)[0])
    holed.remove_unreferenced_vertices()
    return holed, sphere


def cases() -> dict[str, tuple[trimesh.Trimesh, float, float, float]]:
    """name -> (mesh, exact volume, longest side of the solid, tolerance on the relative volume error at 64 voxels)."""
    exact_box = float(np.prod(BOX))
    overlap, union = overlapping_boxes_with_sheet()
    holed, sphere = sphere_with_holes()
    assert holed.extents.max() == sphere.extents.max()  # the holes leave the longest side: rescaling stays exact
    return {
        # the missing face is capped up to half a voxel off: 0.5 * 0.1/64 m over 10 x 6 cm^2, 2 % of the volume
        "open_box": (box_without_top(), exact_box, 0.1, 0.02),
        "fin_box": (box_with_fin(), exact_box, 0.1, 0.01),
        "overlap": (overlap, union, 0.09, 0.01),
        # the caps over the holes are not spherical (flat caps would lose 2.6 % of the volume)
        "holed_sphere": (holed, float(sphere.volume), float(sphere.extents.max()), 0.02),
    }


@pytest.mark.parametrize("name", ["open_box", "fin_box", "overlap", "holed_sphere"])
def test_voxel_remesh_is_watertight_with_the_exact_volume(name):
    mesh, exact, _, tol = cases()[name]
    assert not mesh.is_watertight
    out, info = voxel_remesh(mesh, 64)
    assert out.is_watertight and out.is_winding_consistent and out.body_count == 1
    assert abs(out.volume / exact - 1) < tol, (name, out.volume / exact - 1)
    assert info.resolution == 64 and info.voxel == pytest.approx(max(mesh.extents) / 64)
    again, _ = voxel_remesh(mesh, 64)  # deterministic, to the bit
    assert np.array_equal(again.vertices, out.vertices) and np.array_equal(again.faces, out.faces)


def test_remesh_of_a_closed_mesh_keeps_it():
    """On a closed box (and its inverted copy) the remesh loses only the edges' chamfer, a fraction of a voxel."""
    box = trimesh.creation.box(extents=BOX)
    inverted = box.copy()
    inverted.invert()
    for mesh in (box, inverted):
        out, _ = voxel_remesh(mesh, 64)
        assert out.volume == pytest.approx(np.prod(BOX), rel=4e-3)
        assert np.allclose(out.bounds, box.bounds, atol=0.1 / 64)


def test_enclosed_volume_closes_holes_with_fans():
    assert enclosed_volume(box_without_top()) == pytest.approx(np.prod(BOX), rel=1e-9)
    assert enclosed_volume(trimesh.creation.box(extents=BOX)) == pytest.approx(np.prod(BOX), rel=1e-9)


def test_open_sheet_is_not_a_solid_and_the_remesh_can_be_off(no_caps):
    sheet = trimesh.creation.box().subdivide().subdivide()
    sheet.update_faces(np.nonzero(sheet.face_normals[:, 2] > 0.5)[0])
    with pytest.raises(ObjectSetError, match="sheet.obj: mesh is not watertight .* found no solid"):
        prepare_mesh(sheet, "sheet.obj", remesh_resolution=64)
    with pytest.raises(ObjectSetError, match="remesh_resolution = 0"):
        prepare_mesh(box_without_top(), "open.obj", remesh_resolution=0)


def write_folder(folder: Path) -> dict[str, float]:
    """The four broken meshes and a good one as files; returns id -> exact volume at target_size 0.1 m."""
    folder.mkdir()
    exact = {}
    for name, (mesh, volume, size, _) in cases().items():
        mesh.export(folder / f"{name}.obj")
        exact[name] = volume * (0.1 / size) ** 3  # the fin (zero thickness) vanishes: the box sets the size
    trimesh.creation.icosphere(2, radius=0.02).export(folder / "ball.obj")
    return exact


def test_mesh_dir_repairs_broken_files_and_reports_the_volume_change(tmp_path, capsys):
    exact = write_folder(tmp_path / "meshes")
    objects = load_object_set("mesh_dir", path=str(tmp_path / "meshes"), target_size=0.1)
    assert objects.ids() == ["ball", "fin_box", "holed_sphere", "open_box", "overlap"]
    rows = {r["id"]: r for r in objects.report}
    assert rows["ball"]["status"] == "ok"
    # holes are capped exactly (g2g.objects.holes); the fin, a piece of its own at its three-face edge, is a flat
    # shell once capped and is dropped
    method = {"fin_box": "capped 1 holes", "open_box": "capped 1 holes",
              "holed_sphere": "capped 4 holes", "overlap": "capped 1 holes"}
    for name, volume in exact.items():
        obj, row = objects.get(name), rows[name]
        assert row["status"] == "repaired" and row["detail"].startswith(method[name]), row["detail"]
        assert obj.mesh.is_watertight and len(obj.mesh.faces) <= 5000
        # simplified to 5000 faces on top of the repair: 1 % more on the curved sphere
        tol = cases()[name][3] + 0.01
        assert abs(obj.volume / volume - 1) < tol, (name, obj.volume / volume - 1)
        assert f"volume {100 * row['volume_change']:+.2f} %" in row["detail"]
    # the open box's input volume (its hole closed by a fan) is exact: the report's change is the true error (OBJ rounds)
    assert rows["open_box"]["volume_change"] == pytest.approx(objects.get("open_box").volume / exact["open_box"] - 1, abs=1e-5)
    # overlapping shells are merged (the sheet, a flat shell once capped, dropped): the hole-filled original is their union
    assert "2 shells merged" in rows["overlap"]["detail"] and abs(rows["overlap"]["volume_change"]) < 1e-4

    assert main(["objects", "show", "mesh_dir", "--set", f"objects.path={tmp_path / 'meshes'}"]) == 0
    err = capsys.readouterr().err
    line = next(x for x in err.splitlines() if "fin_box.obj" in x)
    assert line.startswith("repaired: ") and "capped 1 holes" in line and " %" in line


def test_mesh_dir_resolution_is_configurable_and_checked(tmp_path, capsys, no_caps):
    folder = tmp_path / "meshes"
    folder.mkdir()
    box_with_fin().export(folder / "fin_box.obj")
    coarse = load_object_set("mesh_dir", path=str(folder), remesh_resolution=16, max_faces=0)
    fine = load_object_set("mesh_dir", path=str(folder), remesh_resolution=64, max_faces=0)
    err16 = abs(coarse.get("fin_box").volume / np.prod(BOX) - 1)  # target_size 0.1 m = the box's long side
    err64 = abs(fine.get("fin_box").volume / np.prod(BOX) - 1)
    assert err64 < err16 < 0.08 and "16 voxels" in coarse.report[0]["detail"]
    with pytest.raises(ObjectSetError, match="remesh_resolution = 0"):
        load_object_set("mesh_dir", path=str(folder), remesh_resolution=0, skip_bad=False)
    with pytest.raises(ConfigError, match="remesh_resolution"):
        load_config(ExperimentConfig, None, ["objects.name=mesh_dir", "objects.remesh_resolution=3"])
    code = main(["objects", "show", "mesh_dir", "--set", f"objects.path={folder}", "--set", "objects.remesh_resolution=3"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "remesh_resolution" in err and len(err.splitlines()) == 1 and "Traceback" not in err


def open_cup() -> tuple[trimesh.Trimesh, float]:
    """An open cup with 1 mm walls (outer and inner surface, the rim left open); and the walls' exact volume."""
    outer = trimesh.creation.box(extents=[0.06, 0.06, 0.08]).subdivide().subdivide()
    inner = trimesh.creation.box(extents=[0.058, 0.058, 0.078]).subdivide().subdivide()
    inner.apply_translation([0, 0, 0.001])
    inner.invert()
    outer.update_faces(np.nonzero(outer.face_normals[:, 2] < 0.5)[0])
    inner.update_faces(np.nonzero(inner.face_normals[:, 2] > -0.5)[0])
    return trimesh.util.concatenate([outer, inner]), 0.06 * 0.06 * 0.08 - 0.058 * 0.058 * 0.078


def test_open_cup_is_capped_with_its_thin_walls(tmp_path):
    """Capping the outer and the inner rim gives the walls exactly (a voxel remesh at 64 lost 27 % of them)."""
    cup, walls = open_cup()
    out = prepare_mesh(cup, "cup.obj", remesh_resolution=64)
    assert out.is_watertight and out.metadata["g2g_repair"].startswith("capped 2 holes")
    assert out.volume == pytest.approx(walls, rel=1e-6)


def test_remesh_that_loses_thin_walls_is_skipped_with_its_reason(tmp_path, no_caps):
    """The open cup, where caps cannot close it: at 32 voxels (3 mm) the walls break; the volume check skips
    the file."""
    cup, _ = open_cup()
    cup = trimesh.Trimesh(cup.vertices, cup.faces)  # vertices merged, as the loader does
    a, b = cup.face_adjacency_edges[0]  # an edge of two faces: the fin makes it three
    apex = cup.vertices[[a, b]].mean(axis=0) + 0.002 * cup.face_normals[cup.face_adjacency[0, 0]]  # sticks out
    cup = trimesh.Trimesh(np.vstack([cup.vertices, apex]), np.vstack([cup.faces, [a, b, len(cup.vertices)]]), process=False)
    folder = tmp_path / "meshes"
    folder.mkdir()
    cup.export(folder / "cup.obj")
    trimesh.creation.box(extents=BOX).export(folder / "crate.obj")
    objects = load_object_set("mesh_dir", path=str(folder), remesh_resolution=32)
    assert objects.ids() == ["crate"]
    row = next(r for r in objects.report if r["id"] == "cup")
    assert row["status"] == "skipped" and "cup.obj" in row["detail"]
    assert "more than remesh_max_volume_change = 0.5" in row["detail"]  # -77 % (and at 64 voxels -27 %, kept)
