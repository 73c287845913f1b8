"""The Mitsuba XML loader: every supported element, the conventions, and every error path."""

from __future__ import annotations

import numpy as np
import pytest

from renderer.scene import SceneError, load_scene
from renderer.scene.builtin import NAMES, load_builtin, reference, scene_path
from renderer.scene.model import BLEND, CONDUCTOR, DIFFUSE, ROUGH_CONDUCTOR
from renderer.scene.shapes import cube, face_normals, rectangle, smooth_vertex_normals
from renderer.scene.transforms import inverse_transpose, lookat, rotation, transform_normals, transform_points

SENSOR = """
    <sensor type="perspective">
        <float name="fov" value="40"/>
        <transform name="to_world"><lookat origin="0, 0, 4" target="0, 0, 0" up="0, 1, 0"/></transform>
        <film type="hdrfilm">
            <integer name="width" value="8"/><integer name="height" value="6"/>
            <rfilter type="box"/>
        </film>
    </sensor>"""

RECTANGLE = '<shape type="rectangle"><bsdf type="diffuse"/></shape>'


def scene_text(body: str, sensor: str = SENSOR) -> str:
    return f'<scene version="3.0.0">{sensor}\n{body}\n</scene>\n'


def write(tmp_path, body: str, sensor: str = SENSOR, name: str = "scene.xml"):
    path = tmp_path / name
    path.write_text(scene_text(body, sensor))
    return path


def load(tmp_path, body: str, sensor: str = SENSOR):
    return load_scene(write(tmp_path, body, sensor))


def line_of(path, needle: str) -> int:
    """1-based line of the first line of ``path`` containing ``needle``."""
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        if needle in line:
            return number
    raise AssertionError(f"{needle!r} not in {path}")


def expect_error(tmp_path, body: str, needle: str, words: str, sensor: str = SENSOR) -> SceneError:
    """Loading fails with a message that starts with file:line of ``needle`` and contains ``words``."""
    path = write(tmp_path, body, sensor)
    with pytest.raises(SceneError) as info:
        load_scene(path)
    message = str(info.value)
    assert message.startswith(f"{path}:{line_of(path, needle)}: "), message
    assert words in message, message
    return info.value


# ---------------------------------------------------------------- the shipped scenes


@pytest.mark.parametrize(
    ("name", "triangles", "shapes"),
    [("cornell-box", 36, 8), ("cornell-glossy", 36, 8), ("cornell-caustic", 6412, 8), ("room", 730, 70)],
)
def test_builtin_scenes_load(name, triangles, shapes):
    scene = load_builtin(name)
    assert len(scene.mesh.triangles) == triangles
    assert len(scene.shape_names) == shapes
    assert len(scene.emitters.radiance) == 1
    assert np.sum(scene.mesh.emitter >= 0) == 2  # one rectangle light
    assert scene.max_depth == -1 and scene.rr_depth == 5
    image = reference(name)
    assert image.shape == (scene.camera.height, scene.camera.width, 3)
    for array in (scene.mesh.positions, scene.mesh.normals, scene.materials.reflectance):
        assert array.dtype == np.float64 and array.flags.c_contiguous
    for array in (scene.mesh.triangles, scene.mesh.material, scene.mesh.emitter, scene.mesh.shape):
        assert array.dtype == np.int32


def test_builtin_names_and_errors():
    assert set(NAMES) == {"cornell-box", "cornell-glossy", "cornell-caustic", "room"}
    assert scene_path("room").is_file()
    with pytest.raises(ValueError, match="cornell-box"):
        scene_path("no-such-scene")


def test_cornell_box_light_faces_down_and_walls_face_in():
    scene = load_builtin("cornell-box")
    mesh = scene.mesh
    normal_of = {name: mesh.normals[mesh.triangles[mesh.shape == i][0, 0]] for i, name in enumerate(scene.shape_names)}
    np.testing.assert_allclose(normal_of["light"], [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(normal_of["floor"], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(normal_of["red-wall"], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(normal_of["back"], [0, 0, 1], atol=1e-12)
    light = mesh.positions[mesh.triangles[mesh.emitter == 0]].reshape(-1, 3)
    np.testing.assert_allclose(light.min(axis=0), [-0.23, 0.99, -0.18], atol=1e-12)
    np.testing.assert_allclose(light.max(axis=0), [0.23, 0.99, 0.20], atol=1e-12)
    np.testing.assert_allclose(scene.emitters.radiance[0], [18.387, 13.9873, 6.75357])


def test_cornell_glossy_materials():
    scene = load_builtin("cornell-glossy")
    m = scene.materials
    glossy = scene.material_names.index("glossy")
    assert m.kind[glossy] == BLEND and m.weight[glossy] == 0.6
    first, second = m.children[glossy]
    assert m.kind[first] == DIFFUSE and m.kind[second] == ROUGH_CONDUCTOR
    np.testing.assert_allclose(m.reflectance[first], 0.4)
    assert m.alpha[second] == 0.08
    np.testing.assert_allclose(m.reflectance[second], 0.8)
    mirror = scene.material_names.index("mirror")
    assert m.kind[mirror] == CONDUCTOR
    np.testing.assert_allclose(m.reflectance[mirror], 0.95)
    floor = scene.shape_names.index("floor")
    assert np.all(scene.mesh.material[scene.mesh.shape == floor] == glossy)


def test_room_camera_frame_is_lookat():
    camera = load_builtin("room").camera
    origin, target, up = np.array([5, 1.6, 3.7]), np.array([1, 1.05, 0.45]), np.array([0.0, 1, 0])
    direction = (target - origin) / np.linalg.norm(target - origin)
    left = np.cross(up, direction)
    left /= np.linalg.norm(left)
    np.testing.assert_allclose(camera.direction, direction, atol=1e-12)
    np.testing.assert_allclose(camera.left, left, atol=1e-12)
    np.testing.assert_allclose(camera.up, np.cross(direction, left), atol=1e-12)
    np.testing.assert_allclose(camera.origin, origin)
    assert camera.fov_x == pytest.approx(np.radians(72))
    assert (camera.width, camera.height) == (320, 240)


def test_caustic_obj_normals_are_unit_and_smooth():
    scene = load_builtin("cornell-caustic")
    mesh = scene.mesh
    sphere = scene.shape_names.index("mirror-sphere")
    vertices = np.unique(mesh.triangles[mesh.shape == sphere])
    np.testing.assert_allclose(np.linalg.norm(mesh.normals[vertices], axis=1), 1.0, atol=1e-12)
    # A uniformly scaled unit sphere: the normal is the direction from the centre.
    radial = mesh.positions[vertices] - [-0.4, -0.64, -0.3]
    np.testing.assert_allclose(mesh.normals[vertices], radial / np.linalg.norm(radial, axis=1, keepdims=True), atol=1e-8)


# ---------------------------------------------------------------- transform conventions


def test_rotate_z_about_x_gives_minus_y():
    np.testing.assert_allclose(transform_points(rotation([1, 0, 0], 90), np.array([[0.0, 0, 1]])), [[0, -1, 0]], atol=1e-15)
    np.testing.assert_allclose(transform_points(rotation([0, 0, 1], 90), np.array([[1.0, 0, 0]])), [[0, 1, 0]], atol=1e-15)


def test_rotate_uses_the_axis_as_given_like_mitsuba():
    # Mitsuba 3.9.1: ScalarTransform4f().rotate([1, 1, 0], 35).matrix (float32), and the parser's
    # <rotate x="1" y="1" angle="35"/> gives the same: the axis is not normalised
    mitsuba = [[1.0, 0.18084794, 0.57357645], [0.18084794, 1.0, -0.57357645], [-0.57357645, 0.57357645, 0.81915206]]
    np.testing.assert_allclose(rotation([1, 1, 0], 35)[:3, :3], mitsuba, atol=1e-7)
    unit = rotation(np.array([1.0, 1.0, 0.0]) / np.sqrt(2.0), 35)[:3, :3]
    np.testing.assert_allclose(unit @ unit.T, np.eye(3), atol=1e-15)


def test_normals_after_a_rotation_about_a_longer_axis_are_mitsubas(tmp_path):
    # Mitsuba keeps the rotation matrix itself as the operation's inverse transpose; with an axis
    # of length sqrt(2) that is not the exact one. Mitsuba 3.9.1 loads this OBJ's normal (0, 1, 0) as
    # (0.15497923, 0.85695875, 0.4915313) (scalar_rgb, read back with mi.traverse).
    (tmp_path / "facet.obj").write_text("v 0 0 0\nv 0 0 1\nv 1 0 0\nvn 0 1 0\nf 1//1 2//1 3//1\n")
    body = """<shape type="obj"><string name="filename" value="facet.obj"/><bsdf type="diffuse"/>
        <transform name="to_world"><scale x="0.7" y="0.45" z="0.5"/><rotate x="1" y="1" z="0" angle="35"/></transform></shape>"""
    normals = load(tmp_path, body).mesh.normals
    np.testing.assert_allclose(normals, np.tile([0.15497923, 0.85695875, 0.4915313], (3, 1)), atol=1e-6)
    matrix = rotation([1, 1, 0], 35) @ np.diag([0.7, 0.45, 0.5, 1.0])
    exact = transform_normals(inverse_transpose(matrix), np.array([[0.0, 1.0, 0.0]]))
    assert np.abs(exact - normals[:1]).max() > 0.01  # the exact inverse transpose would differ


def test_transform_operations_apply_in_document_order(tmp_path):
    body = """<shape type="rectangle"><bsdf type="diffuse"/><transform name="to_world">
        <scale x="2" y="3" z="1"/><rotate z="1" angle="90"/><translate x="10" y="0" z="0"/>
    </transform></shape>"""
    positions = load(tmp_path, body).mesh.positions
    # (1, 1, 0) -> scale (2, 3, 0) -> rotate about z (-3, 2, 0) -> translate (7, 2, 0)
    assert np.any(np.all(np.isclose(positions, [7, 2, 0], atol=1e-12), axis=1))
    np.testing.assert_allclose(positions.min(axis=0), [7, -2, 0], atol=1e-12)
    np.testing.assert_allclose(positions.max(axis=0), [13, 2, 0], atol=1e-12)


def test_translate_scale_value_forms(tmp_path):
    body = """<shape type="cube"><bsdf type="diffuse"/><transform name="to_world">
        <scale value="0.5"/><scale value="1, 2, 1"/><translate value="1, 2, 3"/>
    </transform></shape>"""
    positions = load(tmp_path, body).mesh.positions
    np.testing.assert_allclose(positions.min(axis=0), [0.5, 1, 2.5])
    np.testing.assert_allclose(positions.max(axis=0), [1.5, 3, 3.5])


def test_rotate_axis_as_value(tmp_path):
    body = """<shape type="rectangle"><bsdf type="diffuse"/><transform name="to_world">
        <rotate value="1, 0, 0" angle="90"/></transform></shape>"""
    np.testing.assert_allclose(load(tmp_path, body).mesh.normals, np.tile([0, -1, 0], (4, 1)), atol=1e-15)


def test_lookat_columns_and_shape_z_points_at_target(tmp_path):
    matrix = lookat([1, 2, 3], [1, 2, 10], [0, 1, 0])
    np.testing.assert_allclose(matrix[:3, 2], [0, 0, 1])  # dir
    np.testing.assert_allclose(matrix[:3, 0], [1, 0, 0])  # left = cross(up, dir)
    np.testing.assert_allclose(matrix[:3, 1], [0, 1, 0])  # up' = cross(dir, left)
    np.testing.assert_allclose(matrix[:3, 3], [1, 2, 3])
    body = """<shape type="rectangle"><bsdf type="diffuse"/><transform name="to_world">
        <lookat origin="0, 0, 0" target="5, 0, 0" up="0, 0, 1"/></transform></shape>"""
    np.testing.assert_allclose(load(tmp_path, body).mesh.normals, np.tile([1, 0, 0], (4, 1)), atol=1e-15)


def test_matrix_is_row_major(tmp_path):
    body = """<shape type="rectangle"><bsdf type="diffuse"/><transform name="to_world">
        <matrix value="1 0 0 5  0 1 0 0  0 0 1 0  0 0 0 1"/></transform></shape>"""
    np.testing.assert_allclose(load(tmp_path, body).mesh.positions.mean(axis=0), [5, 0, 0])
    body3 = """<shape type="rectangle"><bsdf type="diffuse"/><transform name="to_world">
        <matrix value="0 -1 0  1 0 0  0 0 1"/></transform></shape>"""
    positions = load(tmp_path, body3).mesh.positions
    # Rows (0 -1 0), (1 0 0), (0 0 1): (x, y) -> (-y, x); read by columns it would be (y, -x).
    np.testing.assert_allclose(positions[1], [1, 1, 0], atol=1e-15)  # from (1, -1, 0)
    np.testing.assert_allclose(positions[0], [1, -1, 0], atol=1e-15)  # from (-1, -1, 0)


def test_normals_map_by_inverse_transpose():
    matrix = rotation([0, 0, 1], 30) @ np.diag([1.0, 4.0, 1.0, 1.0])
    tangent = np.array([[1.0, -1.0, 0.0]])
    normal = np.array([[1.0, 1.0, 0.0]]) / np.sqrt(2)
    mapped_tangent = transform_points(matrix, tangent) - transform_points(matrix, np.zeros((1, 3)))
    mapped_normal = transform_normals(inverse_transpose(matrix), normal)
    assert abs(float(np.sum(mapped_tangent * mapped_normal))) < 1e-12
    assert np.linalg.norm(mapped_normal) == pytest.approx(1.0)
    naive = normal @ matrix[:3, :3].T  # mapping the normal like a vector breaks orthogonality
    assert abs(float(np.sum(mapped_tangent * naive))) > 0.1


def test_mirroring_transform_keeps_geometric_and_shading_normals_on_one_side(tmp_path):
    body = """<shape type="cube"><bsdf type="diffuse"/><transform name="to_world">
        <scale x="-1" y="1" z="1"/></transform></shape>"""
    mesh = load(tmp_path, body).mesh
    n_g = face_normals(mesh.positions, mesh.triangles)
    centroid = mesh.positions[mesh.triangles].mean(axis=1)
    assert np.all(np.einsum("ij,ij->i", n_g, mesh.normals[mesh.triangles[:, 0]]) > 0)
    assert np.all(np.einsum("ij,ij->i", n_g, centroid) > 0)  # still outward


_TETRAHEDRON = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n"


def test_normals_a_mesh_file_lacks_are_computed_after_the_transform(tmp_path):
    # As in Mitsuba 3 (checked with mi.traverse on such scenes): from the transformed
    # triangles in their own winding, so a mirrored mesh without normals faces inwards
    (tmp_path / "tetrahedron.obj").write_text(_TETRAHEDRON)

    def mesh(scale):
        body = f"""<shape type="obj"><string name="filename" value="tetrahedron.obj"/><bsdf type="diffuse"/>
            <transform name="to_world"><scale {scale}/></transform></shape>"""
        return load(tmp_path, body).mesh

    stretched = mesh('x="3" y="1" z="0.5"')
    after = smooth_vertex_normals(stretched.positions, stretched.triangles)
    np.testing.assert_allclose(stretched.normals, after, atol=1e-12)
    object_space = smooth_vertex_normals(stretched.positions / [3.0, 1.0, 0.5], stretched.triangles)
    before = transform_normals(inverse_transpose(np.diag([3.0, 1.0, 0.5, 1.0])), object_space)
    assert np.abs(before - after).max() > 0.01  # the angles change with the stretch
    mirrored = mesh('x="-1" y="1" z="1"')
    n_g = face_normals(mirrored.positions, mirrored.triangles)
    outward = mirrored.positions[mirrored.triangles].mean(axis=1) - mirrored.positions.mean(axis=0)
    assert np.all(np.einsum("ij,ij->i", n_g, outward) < 0)  # inwards, as Mitsuba has it
    assert np.all(np.einsum("ij,ij->i", n_g, mirrored.normals[mirrored.triangles[:, 0]]) > 0)


def test_shapes_rectangle_and_cube():
    rect = rectangle()
    np.testing.assert_allclose(face_normals(rect.positions, rect.triangles) / 4, [[0, 0, 1], [0, 0, 1]])
    box = cube()
    assert box.triangles.shape == (12, 3) and box.positions.shape == (24, 3)
    n_g = face_normals(box.positions, box.triangles)
    np.testing.assert_allclose(np.linalg.norm(n_g, axis=1).sum() / 2, 24.0)  # total area
    centroid = box.positions[box.triangles].mean(axis=1)
    unit = n_g / np.linalg.norm(n_g, axis=1, keepdims=True)
    np.testing.assert_allclose(unit, np.round(centroid), atol=1e-15)  # outward, axis-aligned
    np.testing.assert_allclose(box.normals[box.triangles[:, 0]], unit)


# ---------------------------------------------------------------- every supported element


def test_sensor_fov_axes(tmp_path):
    def fov_x(axis, width, height):
        sensor = SENSOR.replace('value="8"', f'value="{width}"').replace('value="6"', f'value="{height}"')
        sensor = sensor.replace('<float name="fov" value="40"/>', f'<float name="fov" value="40"/><string name="fov_axis" value="{axis}"/>')
        return load(tmp_path, RECTANGLE, sensor).camera.fov_x

    t = np.tan(np.radians(20))
    assert fov_x("x", 8, 6) == pytest.approx(np.radians(40))
    assert fov_x("y", 8, 6) == pytest.approx(2 * np.arctan(t * 8 / 6))
    assert fov_x("smaller", 8, 6) == pytest.approx(2 * np.arctan(t * 8 / 6))
    assert fov_x("larger", 8, 6) == pytest.approx(np.radians(40))
    assert fov_x("smaller", 6, 8) == pytest.approx(np.radians(40))
    assert fov_x("diagonal", 8, 6) == pytest.approx(2 * np.arctan(t * 8 / 10))


def test_sensor_defaults_and_settings(tmp_path):
    sensor = SENSOR.replace("<film", '<float name="near_clip" value="0.5"/><sampler type="independent"><integer name="sample_count" value="16"/></sampler><film')
    body = '<integrator type="path"><integer name="max_depth" value="7"/><integer name="rr_depth" value="3"/></integrator>' + RECTANGLE
    scene = load(tmp_path, body, sensor)
    assert (scene.camera.width, scene.camera.height, scene.camera.near_clip) == (8, 6, 0.5)
    assert (scene.max_depth, scene.rr_depth) == (7, 3)
    np.testing.assert_allclose(scene.camera.left, [-1, 0, 0])
    untransformed = load(tmp_path, RECTANGLE, SENSOR.replace('<transform name="to_world"><lookat origin="0, 0, 4" target="0, 0, 0" up="0, 1, 0"/></transform>', ""))
    np.testing.assert_allclose(untransformed.camera.direction, [0, 0, 1])
    np.testing.assert_allclose(untransformed.camera.left, [1, 0, 0])


def test_bsdfs_refs_and_defaults(tmp_path):
    body = """
    <bsdf type="diffuse" id="grey"><float name="reflectance" value="0.3"/></bsdf>
    <bsdf type="conductor" id="gold-ish"><rgb name="specular_reflectance" value="0.9, 0.7, 0.3"/></bsdf>
    <bsdf type="twosided" id="two"><ref id="grey"/></bsdf>
    <bsdf type="twosided" id="two-blend">
        <bsdf type="blendbsdf"><ref id="grey"/>
            <bsdf type="roughconductor"><string name="distribution" value="ggx"/></bsdf>
        </bsdf>
    </bsdf>
    <shape type="rectangle" id="a"><ref id="grey"/></shape>
    <shape type="rectangle" id="b"><ref name="bsdf" id="two"/></shape>
    <shape type="rectangle" id="c"><ref id="two-blend"/></shape>
    <shape type="rectangle" id="d"/>
    <shape type="rectangle" id="e"><bsdf type="diffuse"><rgb name="reflectance" value="0.1, 0.2, 0.3"/></bsdf></shape>
    <shape type="rectangle" id="f"><ref id="gold-ish"/></shape>
    """
    scene = load(tmp_path, body)
    m, names = scene.materials, scene.material_names
    row = {shape: int(scene.mesh.material[scene.mesh.shape == i][0]) for i, shape in enumerate(scene.shape_names)}
    assert names[row["a"]] == "grey" and m.kind[row["a"]] == DIFFUSE and m.twosided[row["a"]] == 0
    np.testing.assert_allclose(m.reflectance[row["a"]], 0.3)
    assert names[row["b"]] == "two" and m.kind[row["b"]] == DIFFUSE and m.twosided[row["b"]] == 1
    np.testing.assert_allclose(m.reflectance[row["b"]], 0.3)
    assert m.kind[row["c"]] == BLEND and m.twosided[row["c"]] == 1 and m.weight[row["c"]] == 0.5
    first, second = m.children[row["c"]]
    assert first == row["a"]  # the shared 'grey' row
    assert m.kind[second] == ROUGH_CONDUCTOR and m.alpha[second] == 0.1
    np.testing.assert_allclose(m.reflectance[second], 1.0)
    assert names[row["d"]] == "default-diffuse"
    np.testing.assert_allclose(m.reflectance[row["d"]], 0.5)
    assert names[row["e"]] == "e/bsdf"
    np.testing.assert_allclose(m.reflectance[row["e"]], [0.1, 0.2, 0.3])
    assert m.kind[row["f"]] == CONDUCTOR
    np.testing.assert_allclose(m.reflectance[row["f"]], [0.9, 0.7, 0.3])
    assert np.all(m.children[m.kind != BLEND] == -1)


def test_forward_reference_and_emitter(tmp_path):
    body = """<shape type="rectangle" id="lamp"><ref id="later"/>
        <emitter type="area"><rgb name="radiance" value="1, 2, 3"/></emitter></shape>
        <bsdf type="diffuse" id="later"/>"""
    scene = load(tmp_path, body)
    np.testing.assert_allclose(scene.emitters.radiance, [[1, 2, 3]])
    assert np.all(scene.mesh.emitter == 0)
    assert scene.material_names[scene.mesh.material[0]] == "later"


def test_obj_and_ply_shapes_relative_to_the_xml(tmp_path):
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "tri.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    (tmp_path / "meshes" / "tri.ply").write_text(
        "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
        "element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"
    )
    body = """<shape type="obj"><string name="filename" value="meshes/tri.obj"/><bsdf type="diffuse"/>
        <transform name="to_world"><translate z="1"/></transform></shape>
        <shape type="ply"><string name="filename" value="meshes/tri.ply"/><bsdf type="diffuse"/></shape>"""
    scene = load(tmp_path, body)
    assert len(scene.mesh.triangles) == 2
    np.testing.assert_allclose(scene.mesh.positions[:3, 2], 1.0)
    np.testing.assert_allclose(scene.mesh.normals, np.tile([0, 0, 1], (6, 1)))
    np.testing.assert_array_equal(scene.mesh.triangles, [[0, 1, 2], [3, 4, 5]])


# ---------------------------------------------------------------- errors name file and line


def test_error_unknown_shape_plugin(tmp_path):
    error = expect_error(tmp_path, '<shape type="sphere"><bsdf type="diffuse"/></shape>', 'type="sphere"', "unsupported shape type 'sphere'")
    assert "obj, ply, rectangle, cube" in str(error)


def test_error_unknown_bsdf_plugin(tmp_path):
    body = '<shape type="rectangle">\n<bsdf type="dielectric"/>\n</shape>'
    expect_error(tmp_path, body, "dielectric", "supported: diffuse, conductor, roughconductor, blendbsdf, twosided")


def test_error_unknown_element(tmp_path):
    expect_error(tmp_path, '<texture type="bitmap"/>\n' + RECTANGLE, "texture", "unsupported element <texture>")
    expect_error(tmp_path, '<shape type="rectangle">\n<medium type="homogeneous"/></shape>', "medium", "unsupported element <medium>")


def test_error_missing_mesh_file(tmp_path):
    body = '<shape type="obj">\n<string name="filename" value="nowhere.obj"/>\n<bsdf type="diffuse"/></shape>'
    expect_error(tmp_path, body, "nowhere.obj", "mesh file 'nowhere.obj' not found")


def test_error_malformed_number(tmp_path):
    body = '<shape type="rectangle"><bsdf type="diffuse">\n<rgb name="reflectance" value="0.5, 0.x, 0.5"/>\n</bsdf></shape>'
    expect_error(tmp_path, body, "0.x", "malformed number '0.x'")
    body = '<shape type="rectangle"><bsdf type="diffuse"/><transform name="to_world">\n<translate x="1e"/>\n</transform></shape>'
    expect_error(tmp_path, body, 'x="1e"', "malformed number '1e'")
    body = '<shape type="rectangle"><bsdf type="diffuse"/><transform name="to_world">\n<scale x="nan"/>\n</transform></shape>'
    expect_error(tmp_path, body, 'x="nan"', "non-finite number")
    expect_error(tmp_path, '<integrator type="path">\n<integer name="max_depth" value="5.5"/></integrator>' + RECTANGLE, "max_depth", "malformed integer")


def test_error_wrong_count_of_numbers(tmp_path):
    body = '<shape type="rectangle"><bsdf type="diffuse">\n<rgb name="reflectance" value="0.5, 0.5"/>\n</bsdf></shape>'
    expect_error(tmp_path, body, "0.5, 0.5", "has 2 numbers, expected 1 or 3")


def test_error_broken_ref(tmp_path):
    body = '<bsdf type="diffuse" id="white"/>\n<shape type="rectangle">\n<ref id="whte"/>\n</shape>'
    error = expect_error(tmp_path, body, "whte", "unknown id 'whte'")
    assert "white" in str(error)
    body = '<shape type="rectangle" id="s"><bsdf type="diffuse"/></shape>\n<shape type="rectangle">\n<ref id="s"/>\n</shape>'
    expect_error(tmp_path, body, '<ref id="s"/>', "names a <shape>")


def test_error_blend_of_blends_and_twosided_in_blend(tmp_path):
    body = """<bsdf type="blendbsdf" id="outer">
        <bsdf type="diffuse"/>
        <bsdf type="blendbsdf"><bsdf type="diffuse"/><bsdf type="diffuse"/></bsdf>
    </bsdf>""" + RECTANGLE
    expect_error(tmp_path, body, '<bsdf type="blendbsdf"><bsdf', "a blendbsdf nested in a blendbsdf is not supported")
    body = '<bsdf type="blendbsdf" id="b"><bsdf type="diffuse"/>\n<bsdf type="twosided"><bsdf type="diffuse"/></bsdf></bsdf>' + RECTANGLE
    expect_error(tmp_path, body, "twosided", "wrap the blendbsdf in twosided")
    body = '<bsdf type="blendbsdf" id="b">\n<bsdf type="diffuse"/></bsdf>' + RECTANGLE
    expect_error(tmp_path, body, 'id="b"', "exactly two nested BSDFs, found 1")
    body = '<bsdf type="twosided" id="t">\n<bsdf type="twosided"><bsdf type="diffuse"/></bsdf></bsdf>' + RECTANGLE
    expect_error(tmp_path, body, '<bsdf type="twosided"><bsdf', "twosided of a twosided")


def test_error_unsupported_parameter(tmp_path):
    body = '<shape type="rectangle">\n<boolean name="flip_normals" value="true"/>\n<bsdf type="diffuse"/></shape>'
    error = expect_error(tmp_path, body, "flip_normals", "unsupported parameter 'flip_normals'")
    assert "to_world" in str(error)
    body = '<shape type="rectangle"><bsdf type="diffuse">\n<rgb name="reflectnce" value="1"/></bsdf></shape>'
    expect_error(tmp_path, body, "reflectnce", "unsupported parameter 'reflectnce'")


def test_error_bsdf_parameter_values(tmp_path):
    body = '<shape type="rectangle"><bsdf type="roughconductor">\n<float name="alpha" value="0.2"/></bsdf></shape>'
    expect_error(tmp_path, body, "roughconductor", "distribution 'beckmann' is not supported")
    body = '<shape type="rectangle"><bsdf type="conductor">\n<string name="material" value="Au"/></bsdf></shape>'
    expect_error(tmp_path, body, "Au", "conductor material 'Au' is not supported")
    body = '<shape type="rectangle"><bsdf type="blendbsdf">\n<float name="weight" value="1.5"/><bsdf type="diffuse"/><bsdf type="diffuse"/></bsdf></shape>'
    expect_error(tmp_path, body, "1.5", "weight must lie in [0, 1]")
    body = '<shape type="rectangle"><bsdf type="diffuse">\n<rgb name="reflectance" value="-0.1"/></bsdf></shape>'
    expect_error(tmp_path, body, "-0.1", "must be non-negative")
    body = '<shape type="rectangle"><bsdf type="diffuse">\n<bsdf type="diffuse"/></bsdf></shape>'
    expect_error(tmp_path, body, '<bsdf type="diffuse"/>', "unsupported element <bsdf>")


def test_error_duplicates(tmp_path):
    body = '<bsdf type="diffuse" id="x"/>\n<bsdf type="diffuse" id="x"/>' + RECTANGLE
    error = expect_error(tmp_path, body, '<bsdf type="diffuse" id="x"/>' + RECTANGLE, "id 'x' is already used")
    assert "line" in str(error)
    body = '<shape type="rectangle"><bsdf type="diffuse"><float name="reflectance" value="1"/>\n<float name="reflectance" value="2"/></bsdf></shape>'
    expect_error(tmp_path, body, 'value="2"', "given twice")
    body = '<shape type="rectangle">\n<bsdf type="diffuse"/><bsdf type="diffuse"/></shape>'
    expect_error(tmp_path, body, '<bsdf type="diffuse"/><bsdf', "a shape takes one BSDF")


def test_error_emitters(tmp_path):
    expect_error(tmp_path, '<emitter type="constant"/>\n' + RECTANGLE, "constant", "emitters outside a shape are not supported")
    body = '<shape type="rectangle"><bsdf type="diffuse"/>\n<emitter type="point"/></shape>'
    expect_error(tmp_path, body, "point", "unsupported emitter type 'point'")
    body = '<shape type="rectangle"><bsdf type="diffuse"/>\n<emitter type="area"/></shape>'
    expect_error(tmp_path, body, "area", "missing property 'radiance'")


def test_error_malformed_xml(tmp_path):
    expect_error(tmp_path, '<shape type="rectangle">\n<bsdf type="diffuse">\n</shape>', "</shape>", "malformed XML")


def test_error_scene_level(tmp_path):
    expect_error(tmp_path, '<default name="spp" value="4"/>\n' + RECTANGLE, "<default", "<default> parameters are not supported")
    path = tmp_path / "old.xml"
    path.write_text('<scene version="0.6.0">\n</scene>')
    with pytest.raises(SceneError, match=r"old.xml:1: <scene>: scene version '0.6.0'"):
        load_scene(path)
    path.write_text('<scene version="3.0.0">\n' + RECTANGLE + "</scene>")
    with pytest.raises(SceneError, match=r"old.xml:1: .*no <sensor"):
        load_scene(path)
    expect_error(tmp_path, "", '<scene version', "the scene has no shapes")
    missing = tmp_path / "missing.xml"
    with pytest.raises(SceneError, match="missing.xml: cannot read scene file"):
        load_scene(missing)


def test_error_integrator(tmp_path):
    expect_error(tmp_path, '<integrator type="bdpt"/>' + RECTANGLE, "bdpt", "unsupported integrator type 'bdpt'")
    body = '<integrator type="path">\n<boolean name="hide_emitters" value="true"/></integrator>' + RECTANGLE
    expect_error(tmp_path, body, "hide_emitters", "not supported")
    body = '<integrator type="path">\n<integer name="max_depth" value="0"/></integrator>' + RECTANGLE
    expect_error(tmp_path, body, "integrator", "max_depth must be -1")


def test_error_camera_and_film(tmp_path):
    sensor = SENSOR.replace('<rfilter type="box"/>', '<rfilter type="gaussian"/>')
    expect_error(tmp_path, RECTANGLE, "gaussian", "unsupported rfilter type 'gaussian'", sensor)
    sensor = SENSOR.replace('<rfilter type="box"/>', "")
    expect_error(tmp_path, RECTANGLE, "hdrfilm", "needs <rfilter type='box'/>", sensor)
    sensor = SENSOR.replace("<lookat", '<scale x="2"/><lookat')
    expect_error(tmp_path, RECTANGLE, "to_world", "must be rigid", sensor)
    sensor = SENSOR.replace('value="40"', 'value="190"')
    expect_error(tmp_path, RECTANGLE, "fov", "fov must lie in (0, 180)", sensor)
    sensor = SENSOR.replace('<float name="fov" value="40"/>', '<float name="fov" value="40"/>\n<string name="fov_axis" value="z"/>')
    expect_error(tmp_path, RECTANGLE, "fov_axis", "unknown fov_axis 'z'", sensor)
    sensor = SENSOR.replace('type="perspective"', 'type="thinlens"')
    expect_error(tmp_path, RECTANGLE, "thinlens", "unsupported sensor type 'thinlens'", sensor)
    sensor = SENSOR.replace("<film", '<sampler type="stratified"/>\n<film')
    expect_error(tmp_path, RECTANGLE, "stratified", "unsupported sampler type", sensor)


def test_error_transform_operations(tmp_path):
    def shape(op):
        return f'<shape type="rectangle"><bsdf type="diffuse"/><transform name="to_world">\n{op}\n</transform></shape>'

    expect_error(tmp_path, shape('<rotate angle="30"/>'), "rotate", "rotation axis is zero")
    expect_error(tmp_path, shape('<lookat origin="0,0,0" target="0,0,0" up="0,1,0"/>'), "origin=\"0,0,0\"", "origin and target coincide")
    expect_error(tmp_path, shape('<lookat origin="0,0,0" target="0,1,0" up="0,1,0"/>'), "origin=\"0,0,0\"", "up is parallel")
    expect_error(tmp_path, shape('<matrix value="1 0 0 0 0 1 0 0 0 0 1 0 0 0 1 1"/>'), "matrix", "projective transforms are not supported")
    expect_error(tmp_path, shape('<matrix value="1 0 0 0"/>'), "matrix", "expected 9 or 16")
    expect_error(tmp_path, shape('<shear x="1"/>'), "shear", "unknown transform operation <shear>")
    expect_error(tmp_path, shape('<translate x="1" w="2"/>'), "translate", "unknown attribute 'w'")
    expect_error(tmp_path, shape('<scale x="0"/>'), "scale", "a scale of 0 makes the transform singular")
    expect_error(tmp_path, shape('<matrix value="1 0 0  0 0 0  0 0 1"/>'), "matrix", "the matrix is singular")


def test_error_inside_mesh_files_names_mesh_file_and_line(tmp_path):
    (tmp_path / "bad.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n")
    path = write(tmp_path, '<shape type="obj"><string name="filename" value="bad.obj"/></shape>')
    with pytest.raises(SceneError, match=r"bad.obj:4: f: vertex index 4 out of range"):
        load_scene(path)
