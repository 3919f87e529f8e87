"""warpsph runs on its declared dependencies alone: the mesh paths (a file with Latin-1 bytes, vertex
normals for inner layers, a mesh obstacle with layers = 2) work in a process where scipy and
charset-normalizer cannot be imported, as on a fresh install (pyproject.toml declares neither)."""
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from warpsph.boundary import mesh as meshes

BLOCKER = """
import importlib.abc, sys
class _Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in ('scipy', 'charset_normalizer'):
            raise ModuleNotFoundError(f"No module named {name!r} (blocked by the test)")
        return None
sys.meta_path.insert(0, _Block())
"""


def run_blocked(code: str, tmp_path) -> subprocess.CompletedProcess:
    script = tmp_path / "blocked.py"
    script.write_text(BLOCKER + textwrap.dedent(code))
    return subprocess.run([sys.executable, str(script)], capture_output=True, text=True, cwd=tmp_path, timeout=600)


def latin1_obj(path):
    """A unit tetrahedron whose comment holds the Latin-1 byte 0xE9 (not valid UTF-8)."""
    path.write_bytes(b"# caf\xe9 tetrahedron\n"
                     b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\n"
                     b"f 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n")
    return path


def test_vertex_normals_are_the_angle_weighted_face_normals():
    # on a cube every corner has three right angles, one per face: n = (+-1, +-1, +-1) / sqrt 3
    box = meshes.primitive_mesh("box", size=(2.0, 2.0, 2.0))
    n = meshes.vertex_normals(box)
    assert np.allclose(n, np.sign(box.vertices) / np.sqrt(3.0), atol=1e-12)
    # on a fine sphere the normal is the radial direction to within the facet angle
    sphere = meshes.primitive_mesh("sphere", radius=0.5)
    radial = sphere.vertices / np.linalg.norm(sphere.vertices, axis=1, keepdims=True)
    assert np.min(np.einsum("ij,ij->i", meshes.vertex_normals(sphere), radial)) > 1 - 1e-4


def test_latin1_obj_loads_without_charset_normalizer(tmp_path):
    obj = latin1_obj(tmp_path / "tet.obj")
    mesh = meshes.load_mesh_file(obj)
    assert len(mesh.faces) == 4 and mesh.is_watertight
    done = run_blocked(f"""
        from warpsph.boundary import mesh as meshes
        m = meshes.load_mesh_file({str(obj)!r})
        assert len(m.faces) == 4 and m.is_watertight
        print("ok")
    """, tmp_path)
    assert done.returncode == 0 and done.stdout.strip() == "ok", done.stderr


def test_two_layer_mesh_obstacle_without_scipy(tmp_path):
    scene = tmp_path / "scene.toml"
    latin1_obj(tmp_path / "tet.obj")
    scene.write_text(textwrap.dedent("""
        [simulation]
        dimension = 3
        particle_radius = 0.05
        end_time = 0.01
        [fluid]
        name = "Water"
        [[fluid_blocks]]
        min = [-0.9, 0.05, -0.9]
        max = [-0.5, 0.45, -0.5]
        [[walls]]
        name = "Box"
        min = [-1.0, 0.0, -1.0]
        max = [1.0, 1.0, 1.0]
        [[obstacles]]
        name = "Tet"
        mesh = "tet.obj"
        scale = 0.5
        layers = 2
    """))
    done = run_blocked(f"""
        import numpy as np
        from warpsph.boundary import mesh as meshes
        sphere = meshes.primitive_mesh("sphere", radius=0.5)
        two = meshes.sample_mesh_surface(sphere, 0.05, layers=2, seed=0)
        n = len(two) // 2
        assert np.allclose(np.linalg.norm(two[n:], axis=1), 0.45, atol=2e-3)
        from warpsph.cli import main
        raise SystemExit(main(["info", {str(scene)!r}]))
    """, tmp_path)
    assert done.returncode == 0, done.stderr
    assert "Tet:" in done.stdout


def test_vertex_normals_match_trimesh_where_scipy_is_installed():
    pytest.importorskip("scipy")
    sphere = meshes.primitive_mesh("capsule", radius=0.2, height=1.0)
    assert np.allclose(meshes.vertex_normals(sphere), sphere.vertex_normals, atol=1e-9)
