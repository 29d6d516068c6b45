"""Exact repair of open meshes (g2g/objects/holes.py) before the voxel remesh, and its report in mesh_dir.

Every broken mesh is made here from closed solids (manifold3d), and each repaired volume is checked
against the exact volume of those solids, computed by manifold3d from the closed pieces, never from
the broken mesh.
"""

from __future__ import annotations

import manifold3d as m3
import numpy as np
import pytest
import trimesh

from g2g.cli import main
from g2g.objects import load_object_set, prepare_mesh
from g2g.objects.holes import boundary_loops, close_holes, orient_consistently

SPOUT_AXIS = np.array([np.sin(np.radians(60)), 0.0, np.cos(np.radians(60))])


def _mesh(solid: m3.Manifold) -> trimesh.Trimesh:
    out = solid.to_mesh()
    return trimesh.Trimesh(np.asarray(out.vert_properties)[:, :3], np.asarray(out.tri_verts), process=True)


def teapot() -> tuple[trimesh.Trimesh, float]:
    """A teapot-like vessel as a careless export leaves it; and the exact volume of the solid it bounds.

    Body: an open-topped pot, 8 cm across, with 1 mm walls (thinner than a 1.6 mm voxel at 64 voxels);
    its bottom half-open (faces missing). Lid: a separate disc resting on the rim (the seam), wound
    inward. Spout: a cylinder through the wall, its tip open.
    """
    outer = m3.Manifold.cylinder(0.08, 0.04, 0.04, 64)
    inner = m3.Manifold.cylinder(0.08, 0.039, 0.039, 64).translate((0, 0, 0.001))
    lid = m3.Manifold.cylinder(0.003, 0.042, 0.042, 64).translate((0, 0, 0.079))
    spout = m3.Manifold.cylinder(0.05, 0.006, 0.006, 32).rotate((0, 60, 0)).translate((0.02, 0, 0.02))
    exact = (outer - inner + lid + spout).volume()
    body = _mesh(outer - inner)
    bottom = (body.face_normals[:, 2] < -0.99) & (body.triangles_center[:, 2] < 1e-6) & (body.triangles_center[:, 0] > 0)
    body.update_faces(np.nonzero(~bottom)[0])
    lid_mesh = _mesh(lid)
    lid_mesh.invert()
    spout_mesh = _mesh(spout)
    tip = spout_mesh.face_normals @ SPOUT_AXIS > 0.99
    spout_mesh.update_faces(np.nonzero(~tip)[0])
    mesh = trimesh.util.concatenate([body, lid_mesh, spout_mesh])
    assert not mesh.is_watertight and bottom.sum() > 4 and tip.sum() > 4
    return mesh, float(exact)


def box_with_patch_removed_and_flipped() -> tuple[trimesh.Trimesh, float]:
    """A closed subdivided box with a patch of one side removed and every other face's winding reversed."""
    extents = (0.1, 0.06, 0.04)
    box = trimesh.creation.box(extents=extents).subdivide().subdivide()
    c = box.triangles_center
    patch = (box.face_normals[:, 1] > 0.99) & (np.abs(c[:, 0]) < 0.03) & (np.abs(c[:, 2]) < 0.012)
    box.update_faces(np.nonzero(~patch)[0])
    box.remove_unreferenced_vertices()
    faces = np.asarray(box.faces).copy()
    faces[::2] = faces[::2, ::-1]
    out = trimesh.Trimesh(np.asarray(box.vertices), faces, process=False)
    assert patch.sum() > 4 and not out.is_winding_consistent
    return out, float(np.prod(extents))


def test_orientation_and_loops_of_a_holed_box():
    mesh, _ = box_with_patch_removed_and_flipped()
    faces = orient_consistently(mesh.faces)
    again = trimesh.Trimesh(mesh.vertices, faces, process=False)
    assert again.is_winding_consistent
    loops = boundary_loops(faces)
    assert len(loops) == 1 and len(loops[0]) >= 8


def test_capping_is_exact_where_the_hole_is_flat():
    mesh, exact = box_with_patch_removed_and_flipped()
    solid, holes, shells = close_holes(mesh)
    assert solid.is_watertight and holes == 1 and shells == 1
    assert solid.volume == pytest.approx(exact, rel=1e-9)
    # every original vertex is kept: nothing was resampled
    assert len(solid.vertices) == len(mesh.vertices) + 1


def test_teapot_keeps_its_volume_and_thin_walls():
    mesh, exact = teapot()
    solid, holes, shells = close_holes(mesh)
    # the open bottom touches the rim at one vertex (a pinch): two loops there, and the spout's tip; the lid
    # closes the pot, so its inside is a cavity: the solid has an outer and an inner (inward) surface
    assert holes == 3 and shells == 3 and solid.is_watertight and solid.is_winding_consistent
    assert sorted(np.sign([p.volume for p in solid.split(only_watertight=False)])) == [-1, 1]
    assert solid.volume == pytest.approx(exact, rel=1e-6)
    prepared = prepare_mesh(mesh, "teapot.obj", remesh_resolution=64)
    assert prepared.metadata["g2g_repair"].startswith("capped 3 holes") and "3 shells merged" in prepared.metadata["g2g_repair"]
    assert prepared.volume == pytest.approx(exact, rel=1e-6)
    assert prepared.metadata["g2g_volume_in"] == pytest.approx(exact, rel=1e-6)


def test_mesh_dir_reports_the_volume_change_against_the_hole_filled_original(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("G2G_CACHE", str(tmp_path / "cache"))
    folder = tmp_path / "meshes"
    folder.mkdir()
    mesh, exact = teapot()
    mesh.export(folder / "teapot.obj")
    box, box_volume = box_with_patch_removed_and_flipped()
    box.export(folder / "crate.obj")
    objects = load_object_set("mesh_dir", path=str(folder), target_size=0.1)
    assert objects.ids() == ["crate", "teapot"]
    pot = objects.get("teapot")
    scale = 0.1 / float(np.max(mesh.extents))
    assert abs(pot.volume / (exact * scale**3) - 1) < 0.01  # OBJ rounding and the simplification only
    rows = {r["id"]: r for r in objects.report}
    assert abs(rows["teapot"]["volume_change"]) < 0.01 and abs(rows["crate"]["volume_change"]) < 1e-6
    assert main(["objects", "show", "mesh_dir", "--set", f"objects.path={folder}"]) == 0
    out = capsys.readouterr().out
    line = next(x for x in out.splitlines() if x.strip().startswith("teapot"))
    assert f"{100 * rows['teapot']['volume_change']:+.1f} %" in line


def test_voxel_path_gets_one_winding_first(monkeypatch):
    """A mesh that caps cannot close goes to the voxel remesh, whose winding number needs each shell wound one
    way: a box with a fin and every other face's winding reversed is wound consistently first."""
    import g2g.objects.holes

    extents = (0.1, 0.06, 0.04)
    box = trimesh.creation.box(extents=extents).subdivide()
    a, b = box.face_adjacency_edges[0]
    apex = box.vertices[[a, b]].mean(axis=0) + 0.01 * box.face_normals[box.face_adjacency[0, 0]]
    faces = np.vstack([box.faces, [a, b, len(box.vertices)]])
    faces[::2] = faces[::2, ::-1]
    mesh = trimesh.Trimesh(np.vstack([box.vertices, apex]), faces, process=False)
    assert not mesh.is_winding_consistent
    capped = prepare_mesh(mesh, "fin.obj", remesh_resolution=64)  # caps close it: the fin piece is flat, dropped
    assert capped.metadata["g2g_repair"].startswith("capped") and capped.volume == pytest.approx(np.prod(extents), rel=1e-9)
    monkeypatch.setattr(g2g.objects.holes, "close_holes", lambda m: None)
    out = prepare_mesh(mesh, "fin.obj", remesh_resolution=64)
    assert out.metadata["g2g_repair"].startswith("voxel remesh")
    assert out.volume == pytest.approx(np.prod(extents), rel=0.01)


def test_holes_touching_at_a_vertex_are_cut_into_simple_loops():
    """Two holes that share one vertex (a pinch): the boundary walk visits it twice; each loop it gives visits a
    vertex once, so the caps close the mesh (a cap through a vertex twice left edges of four faces)."""
    box = trimesh.creation.box(extents=(0.1, 0.06, 0.04)).subdivide().subdivide()
    top = np.nonzero(box.face_normals[:, 2] > 0.99)[0]
    first = top[0]
    touching = [f for f in top[1:] if len(set(box.faces[f]) & set(box.faces[first])) == 1]
    faces = np.delete(box.faces, [first, touching[0]], axis=0)
    rng = np.random.default_rng(0)
    for _ in range(12):  # the walk starts where the face order puts it: at the pinch or not, into either hole
        order = faces[rng.permutation(len(faces))]
        order = np.stack([np.roll(f, k) for f, k in zip(order, rng.integers(0, 3, len(order)))])
        mesh = trimesh.Trimesh(box.vertices, order, process=False)
        loops = boundary_loops(orient_consistently(mesh.faces))
        assert sorted(map(len, loops)) == [3, 3] and all(len(set(loop.tolist())) == len(loop) for loop in loops)
        solid, holes, _ = close_holes(mesh)
        assert holes == 2 and solid.is_watertight and solid.volume == pytest.approx(0.1 * 0.06 * 0.04, rel=1e-9)


def test_simplification_keeps_thin_walls():
    """Simplifying toward max_faces stops before the volume changes by more than 1 %: a thin-walled pot pushed
    toward 300 faces lost its walls when the tolerance grew unchecked."""
    from g2g.objects.mesh_dir import fit_mesh

    mesh, _ = teapot()
    solid = prepare_mesh(mesh, "teapot.obj").subdivide().subdivide()
    assert len(solid.faces) > 10000
    out, scale, _ = fit_mesh(solid.copy(), 0.1, 300, 1e-3)
    assert out.is_watertight and len(out.faces) < len(solid.faces)
    assert abs(out.volume / (solid.volume * scale**3) - 1) <= 0.01
