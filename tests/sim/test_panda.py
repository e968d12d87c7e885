import numpy as np
import pybullet
import pybullet_data
import pytest
from pybullet_utils.bullet_client import BulletClient

from learners.motion.sdf import BoxField, geometry_field
from sim.panda import SPHERE_LINKS, _mesh_vertices, panda_chain, panda_spheres
from sim.quiet import quiet_c_output
from sim.sdf import scene_field
from sim.world import open_world


@pytest.fixture(scope="module")
def bullet():
    with quiet_c_output():
        client = BulletClient(connection_mode=pybullet.DIRECT)
        client.setAdditionalSearchPath(pybullet_data.getDataPath())
        robot = client.loadURDF("franka_panda/panda.urdf", useFixedBase=True)
    names = {
        client.getJointInfo(robot, j)[12].decode(): j for j in range(client.getNumJoints(robot))
    }
    yield client, robot, names
    client.disconnect()


def test_forward_kinematics_agrees_with_pybullet(bullet, rng):
    client, robot, names = bullet
    chain = panda_chain()
    assert chain.dof == 7 and chain.links[-1] == "panda_grasptarget"
    for _ in range(5):
        q = rng.uniform(chain.lower, chain.upper)
        for j, value in enumerate(q):
            client.resetJointState(robot, j, value)
        frames, _, _ = chain.frames(q)
        for k, link in enumerate(chain.links):
            state = client.getLinkState(robot, names[link], computeForwardKinematics=True)
            rotation = np.array(client.getMatrixFromQuaternion(state[5])).reshape(3, 3)
            np.testing.assert_allclose(frames[0, k, :3, 3], state[4], atol=1e-6)
            np.testing.assert_allclose(frames[0, k, :3, :3], rotation, atol=1e-6)


def test_point_jacobians_are_derivatives(rng):
    chain = panda_chain()
    spheres = panda_spheres()
    q = rng.uniform(chain.lower, chain.upper, (3, chain.dof))
    _, jac = chain.points(q, spheres.links, spheres.centers)
    step = 1e-6
    for i in range(chain.dof):
        dq = np.zeros(chain.dof)
        dq[i] = step
        ahead, _ = chain.points(q + dq, spheres.links, spheres.centers, jacobians=False)
        behind, _ = chain.points(q - dq, spheres.links, spheres.centers, jacobians=False)
        np.testing.assert_allclose(jac[..., i], (ahead - behind) / (2 * step), atol=1e-6)


def test_the_spheres_cover_every_vertex_of_their_link():
    chain = panda_chain()
    spheres = panda_spheres()
    for link in SPHERE_LINKS:
        mine = spheres.links == chain.link(link)
        vertices = _mesh_vertices(link)
        gaps = np.linalg.norm(vertices[:, None] - spheres.centers[mine][None], axis=-1)
        assert np.all((gaps <= spheres.radii[mine][None] + 1e-9).any(axis=1)), link
    assert 20 <= len(spheres) <= 60 and spheres.radii.max() < 0.12


def test_the_scene_field_is_the_boxes_pybullet_has():
    world = open_world(3, "wall")
    try:
        field = scene_field(world)
        assert isinstance(field, BoxField)
        boxes = len(world.obstacle_ids) + len(world.object_ids) + len(world.unreachable_ids)
        assert len(field) == 1 + boxes
        wall = world.scene.obstacles[0]
        inside, _ = field.distance(wall.center[None])
        assert inside[0] == pytest.approx(-min(wall.half_extents))
        above, grad = field.distance(np.array([[wall.center[0], wall.center[1], 0.5]]))
        top = wall.center[2] + wall.half_extents[2]
        assert above[0] == pytest.approx(0.5 - top) and grad[0] == pytest.approx([0, 0, 1])
        assert scene_field(world) is field  # cached
        fixed = 1 + len(world.scene.obstacles) + len(world.scene.unreachable)
        assert len(scene_field(world, include_objects=False)) == fixed
    finally:
        world.close()


@pytest.mark.parametrize("kind", ["wall", "hard"])
def test_the_field_from_the_scene_geometry_is_the_one_pybullet_has(kind):
    """The assist service builds the field from the scene's message; it must be the field
    of the boxes the simulator collides with."""
    world = open_world(5, kind)
    try:
        bullet, geometry = scene_field(world), geometry_field(world.scene)
        points = np.random.default_rng(0).uniform([-0.2, -0.8, -0.1], [1.0, 0.8, 0.8], (2000, 3))
        d_bullet, g_bullet = bullet.distance(points)
        d_geometry, g_geometry = geometry.distance(points)
        assert np.abs(d_bullet - d_geometry).max() < 1e-6
        assert np.abs(g_bullet - g_geometry).max() < 1e-4
        without = geometry_field(world.scene, leave_out=0)
        assert len(without) == len(geometry) - 1
        inside, _ = without.distance(world.scene.objects[0].box.center[None])
        assert inside[0] > 0  # the goal's own box is not an obstacle
        assert geometry_field(world.scene) is geometry  # cached
    finally:
        world.close()
