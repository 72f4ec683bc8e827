"""Scene SDF: accuracy and sign on analytic primitives, gradients, outside-the-grid values, devices, errors."""

import numpy as np
import pytest
import torch
from scipy import ndimage

from m2diffuser_ros.scene import sdf as sdf_module
from m2diffuser_ros.scene.crop import CropConfig
from m2diffuser_ros.scene.sdf import SceneSDF, SDFConfig, SDFStack
from m2diffuser_ros.scene.synthetic import Box, Sphere, sample_scene, union_sdf

V = 0.04
LOWER, UPPER = np.array([-1.5, -1.5, 0.0]), np.array([1.5, 1.5, 1.6])
PRIMITIVES = (
    Box((-0.6, -0.5, 0.3), (0.5, 0.4, 0.6), density=6000),   # cabinet standing on the grid's floor
    Box((0.5, 0.4, 0.70), (0.9, 0.6, 0.12), density=6000),   # slab exactly 3 voxels thick
    Sphere((0.4, -0.6, 0.9), 0.3, density=6000),
    Box((-0.5, 0.7, 1.0), (0.3, 0.3, 0.3), density=6000),    # floating cube
)


@pytest.fixture(scope="module")
def scene():
    rng = np.random.default_rng(0)
    points, _ = sample_scene(PRIMITIVES, rng)
    sdf = SceneSDF.from_points(points, SDFConfig(voxel_size=V), box=(LOWER, UPPER))
    queries = rng.uniform(LOWER + 0.05, UPPER - 0.05, size=(60000, 3))
    return points, sdf, queries, union_sdf(PRIMITIVES, queries)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_error_within_1_5_voxels_near_surfaces(scene, dtype):
    _, sdf, queries, truth = scene
    estimate = sdf.query(torch.tensor(queries, dtype=dtype))
    assert estimate.dtype == dtype
    near = np.abs(truth) <= 0.3
    error = np.abs(estimate.numpy() - truth)[near]
    assert near.sum() > 10000
    assert error.max() <= 1.5 * V, error.max() / V
    assert np.quantile(error, 0.99) <= 0.8 * V


def test_sign_inside_solids_at_least_3_voxels_thick(scene):
    _, sdf, queries, truth = scene
    estimate = sdf.query(torch.tensor(queries)).numpy()
    deep = truth <= -1.5 * V  # includes the mid-plane of the 3-voxel slab
    assert deep.sum() > 300
    assert (estimate[deep] < 0).all()
    slab_mid = np.column_stack([np.random.default_rng(1).uniform([0.1, 0.15], [0.9, 0.65], (500, 2)), np.full(500, 0.70)])
    assert (sdf.query(torch.tensor(slab_mid)).numpy() < 0).all()
    far = truth >= 1.5 * V
    assert (estimate[far] > 0).all()


def test_sign_and_accuracy_do_not_depend_on_the_grid_offset():
    rng = np.random.default_rng(5)
    for shift in (0.0, 0.013, 0.027):
        sphere = Sphere((0.1 + shift, -0.05, 0.6 + shift), 0.25, density=6000)
        sdf = SceneSDF.from_points(sphere.sample(rng), SDFConfig(voxel_size=V), box=(LOWER, UPPER))
        q = rng.uniform([-0.4, -0.6, 0.1], [0.6, 0.5, 1.1], size=(20000, 3))
        truth, estimate = sphere.sdf(q), sdf.query(torch.tensor(q)).numpy()
        assert np.abs(estimate - truth)[np.abs(truth) < 0.3].max() <= 1.5 * V
        assert (estimate[truth < -1.5 * V] < 0).all()


def test_floor_closes_open_bottom_boxes_and_can_be_disabled():
    cabinet = Box((0.0, 0.0, 0.45), (0.5, 0.4, 0.9), faces="no_bottom", density=6000)  # floor cropped away
    points = cabinet.sample(np.random.default_rng(0))
    inside = torch.tensor([[0.0, 0.0, 0.45], [0.0, 0.0, 0.1]], dtype=torch.float64)
    closed = SceneSDF.from_points(points, SDFConfig(), box=CropConfig())
    assert (closed.query(inside) < -0.05).all()
    opened = SceneSDF.from_points(points, SDFConfig(floor_closes_volumes=False), box=CropConfig())
    assert (opened.query(inside) > 0.05).all()


def test_gap_closing_seals_a_scan_with_holes():
    cube = Box((0.0, 0.0, 0.8), (0.4, 0.4, 0.4), density=8000)
    points = cube.sample(np.random.default_rng(0))
    hole = (np.abs(points[:, 0] - 0.2) < 1e-9) & (np.abs(points[:, 1]) < 0.05) & (np.abs(points[:, 2] - 0.8) < 0.05)
    points = points[~hole]  # a 10 x 10 cm hole in the +x face: one voxel of it holds no point
    centre = torch.tensor([[0.0, 0.0, 0.8]], dtype=torch.float64)
    leaky = SceneSDF.from_points(points, SDFConfig(gap_closing_iterations=0), box=(LOWER, UPPER))
    sealed = SceneSDF.from_points(points, SDFConfig(gap_closing_iterations=1), box=(LOWER, UPPER))
    assert leaky.query(centre).item() > 0.1
    assert sealed.query(centre).item() < -0.1


def test_thin_objects_have_no_inside():
    plane = Box((0.0, 0.0, 0.8), (1.0, 1.0, 0.0), faces="top", density=8000)  # a sheet, one voxel thick when voxelised
    sdf = SceneSDF.from_points(plane.sample(np.random.default_rng(0)), SDFConfig(), box=(LOWER, UPPER))
    column = torch.zeros(41, 3, dtype=torch.float64)
    column[:, 2] = torch.linspace(0.6, 1.0, 41, dtype=torch.float64)
    values = sdf.query(column)
    assert values.min() >= 0 and values.min() < 0.5 * V  # reaches ~0 on the sheet, never negative
    inflated = SceneSDF.from_points(plane.sample(np.random.default_rng(0)), SDFConfig(surface_offset=V), box=(LOWER, UPPER))
    assert inflated.query(column).min() < -0.5 * V  # the documented way to give it a core


def _analytic_gradient(points):
    h = 1e-6
    return np.stack([(union_sdf(PRIMITIVES, points + h * e) - union_sdf(PRIMITIVES, points - h * e)) / (2 * h)
                     for e in np.eye(3)], axis=-1)


def test_gradients_match_the_analytic_field_away_from_the_medial_axis(scene):
    _, sdf, queries, truth = scene
    distances = np.sort(np.stack([p.sdf(queries) for p in PRIMITIVES]), axis=0)
    keep = (distances[1] - distances[0] > 3 * V) & (truth > 2 * V) & (truth < 0.3)  # outside, one nearest solid
    p = torch.tensor(queries[keep], requires_grad=True)
    (grad,) = torch.autograd.grad(sdf.query(p).sum(), p)
    grad, expected = grad.numpy(), _analytic_gradient(queries[keep])
    cosine = (grad * expected).sum(axis=1) / np.linalg.norm(grad, axis=1)
    assert keep.sum() > 5000
    assert np.median(cosine) > 0.99 and np.quantile(cosine, 0.01) > 0.9 and cosine.min() > 0.7
    assert np.quantile(np.linalg.norm(grad, axis=1), [0.005, 0.995]).tolist() == pytest.approx([1.0, 1.0], abs=0.2)


@pytest.mark.parametrize("dtype, tolerance", [(torch.float64, 1e-6), (torch.float32, 2e-2)])
def test_autograd_matches_finite_differences_of_the_query(scene, dtype, tolerance):
    _, sdf, queries, _ = scene
    points = torch.tensor(queries[:2000], dtype=dtype)
    distance, grad = sdf.query_with_gradient(points)
    h = 1e-6 if dtype == torch.float64 else 1e-3
    fd = torch.stack([(sdf.query(points + h * e) - sdf.query(points - h * e)) / (2 * h)
                      for e in torch.eye(3, dtype=dtype)], dim=-1)
    crossing = (fd - grad).abs().max(dim=-1).values > tolerance  # a cell face inside the FD stencil
    assert crossing.float().mean() < (0.002 if dtype == torch.float64 else 0.1)
    assert distance.shape == (2000,) and grad.shape == (2000, 3)


def test_outside_the_grid_is_boundary_value_plus_distance(scene):
    _, sdf, _, _ = scene
    upper = sdf.upper.to(torch.float64)
    edge = torch.tensor([[upper[0].item(), 0.2, 0.8], [0.3, -1.48, 0.05]], dtype=torch.float64)
    edge[1, 1], edge[1, 2] = sdf.lower[1].item(), sdf.lower[2].item()
    boundary = sdf.query(edge)
    beyond = edge.clone()
    beyond[0, 0] += 2.0
    beyond[1, 1] -= 0.5
    beyond[1, 2] -= 0.3  # below the grid too: distance to the box is the norm of both overshoots
    expected = boundary + torch.tensor([2.0, (0.5**2 + 0.3**2) ** 0.5], dtype=torch.float64)
    p = beyond.clone().requires_grad_(True)
    value = sdf.query(p)
    torch.testing.assert_close(value, expected, atol=1e-4, rtol=0)
    (grad,) = torch.autograd.grad(value.sum(), p)
    assert torch.isfinite(grad).all() and grad[0, 0] > 0.99 and grad[1, 1] < -0.8
    # continuous at the boundary and finite gradients exactly on it
    torch.testing.assert_close(sdf.query(edge + 1e-7 * torch.tensor([1.0, -1.0, 0.0], dtype=torch.float64)), boundary,
                               atol=1e-5, rtol=0)
    assert torch.isfinite(sdf.query_with_gradient(edge)[1]).all()
    far = sdf.query(torch.tensor([[100.0, 100.0, 100.0]], dtype=torch.float64))
    assert far.item() > 150


def test_batch_shapes_dtypes_and_devices(scene):
    _, sdf, queries, _ = scene
    points = torch.tensor(queries[:210], dtype=torch.float32).view(2, 5, 7, 3, 3)
    assert sdf.query(points).shape == (2, 5, 7, 3)
    assert sdf.query(torch.zeros(0, 3)).shape == (0,)
    as64 = sdf.to(dtype=torch.float64)
    assert as64.dtype == torch.float64 and sdf.dtype == torch.float32
    torch.testing.assert_close(as64.query(points.double()).float(), sdf.query(points), atol=1e-5, rtol=0)
    assert sdf.to("cpu", torch.float32) is sdf
    # the CPU skips the outside extension when every point is inside: both paths agree
    inside = torch.tensor(queries[:50], dtype=torch.float32)
    mixed = torch.cat([inside, torch.tensor([[9.0, 0.0, 0.5]])])
    torch.testing.assert_close(sdf.query(mixed)[:50], sdf.query(inside), atol=0, rtol=0)


def _grid_sample_reference(sdf: SceneSDF, points: torch.Tensor) -> torch.Tensor:
    """Trilinear interpolation by torch's grid_sample (border padding) plus the distance to the box: the reference."""
    import torch.nn.functional as F

    scale = 2.0 / (sdf.upper - sdf.origin)
    coords = (points - sdf.origin) * scale - 1.0
    grid = sdf.values.permute(2, 1, 0)[None, None]
    value = F.grid_sample(grid, coords.view(1, -1, 1, 1, 3), mode="bilinear", padding_mode="border", align_corners=True)
    return value.view(-1) + torch.linalg.vector_norm(points - points.clamp(sdf.origin, sdf.upper), dim=-1)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_coefficient_table_and_corner_gather_match_grid_sample_inside_and_outside(scene, dtype, monkeypatch):
    _, sdf, queries, _ = scene
    rng = np.random.default_rng(3)
    points = np.concatenate([queries[:3000], rng.uniform(LOWER - 0.7, UPPER + 0.7, size=(3000, 3))])
    points = torch.tensor(points, dtype=dtype)
    table = sdf.to(dtype=dtype)
    value, grad = table.query_with_gradient(points)
    assert table._table is not None  # the fast path ran
    with torch.no_grad():  # the value-only path
        torch.testing.assert_close(table.query(points), value, atol=0, rtol=0)
    atol = 1e-5 if dtype == torch.float32 else 1e-10
    p = points.clone().requires_grad_(True)
    (ref_grad,) = torch.autograd.grad(_grid_sample_reference(table, p).sum(), p)
    torch.testing.assert_close(value, _grid_sample_reference(table, points), atol=atol, rtol=0)
    off_faces = (torch.remainder((points - table.origin) / table.voxel_size, 1.0) - 0.5).abs().amax(-1) < 0.49
    torch.testing.assert_close(grad[off_faces], ref_grad[off_faces], atol=100 * atol, rtol=0)
    monkeypatch.setattr(sdf_module, "TABLE_MAX_BYTES", 0)
    corners = SceneSDF(table.values.clone(), table.origin, table.voxel_size)
    corner_value, corner_grad = corners.query_with_gradient(points)
    assert corners._table is None  # the corner gather ran: same coefficients, formed per point
    torch.testing.assert_close(corner_value, value, atol=atol * 1e-2, rtol=0)
    torch.testing.assert_close(corner_grad, grad, atol=atol, rtol=0)
    with torch.no_grad():
        torch.testing.assert_close(corners.query(points), corner_value, atol=0, rtol=0)
    for field in (table, corners):
        with pytest.raises(RuntimeError):  # differentiable once: no silently-zero Hessian
            p = points[:5].clone().requires_grad_(True)
            (g,) = torch.autograd.grad(field.query(p).sum(), p, create_graph=True)
            torch.autograd.grad(g.sum(), p)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_sdf_stack_matches_each_grids_own_query_inside_and_outside(scene, dtype):
    """Points of three grids (shapes and origins differ) in one stacked query: each point's value and
    gradient equal its own grid's query, inside the box of voxel centres and outside it."""
    _, sdf, queries, _ = scene
    rng = np.random.default_rng(5)
    values = sdf.values.to(dtype)
    grids = [SceneSDF(values, sdf.origin, V),
             SceneSDF(values[10:40, 5:30, 3:25].clone(), sdf.origin + torch.tensor([10, 5, 3]) * V, V),
             SceneSDF(torch.as_tensor(rng.normal(0.3, 0.2, (7, 9, 5))), [0.2, -0.1, 0.4], V)]
    grids[2] = grids[2].to(dtype=dtype)
    stack = SDFStack(grids)
    points = torch.tensor(rng.uniform(LOWER - 0.5, UPPER + 0.5, size=(3000, 3)), dtype=dtype)
    which = torch.as_tensor(rng.integers(0, 3, 3000))
    small = which == 2  # around the small grid's box, so that some points fall inside it
    points[small] = grids[2].lower + (grids[2].upper - grids[2].lower + 0.2) * torch.rand(int(small.sum()), 3, dtype=dtype) - 0.1
    p = points.clone().requires_grad_(True)
    value = stack.query(p, which)
    (grad,) = torch.autograd.grad(value.sum(), p)
    atol = 1e-6 if dtype == torch.float32 else 1e-12
    for g, grid in enumerate(grids):
        mine = which == g
        own, own_grad = grid.query_with_gradient(points[mine])
        torch.testing.assert_close(value[mine].detach(), own, atol=atol, rtol=0)
        torch.testing.assert_close(grad[mine], own_grad, atol=100 * atol, rtol=0)
        outside = ((points[mine] < grid.lower) | (points[mine] > grid.upper)).any(-1)
        assert 0 < int(outside.sum()) < int(mine.sum())  # both cases were exercised
    with pytest.raises(ValueError, match="voxel size"):
        SDFStack([grids[0], SceneSDF(values, sdf.origin, 2 * V)])
    with pytest.raises(ValueError, match="grid"):
        stack.query(points, which[:10])


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_query_matches_cpu(scene):
    _, sdf, queries, _ = scene
    points = torch.tensor(queries[:5000], dtype=torch.float32)
    gpu = sdf.to("cuda")
    p = points.cuda().requires_grad_(True)
    value = gpu.query(p)
    (grad,) = torch.autograd.grad(value.sum(), p)
    torch.testing.assert_close(value.cpu(), sdf.query(points), atol=1e-5, rtol=0)
    torch.testing.assert_close(grad.cpu(), sdf.query_with_gradient(points)[1], atol=1e-3, rtol=0)


def test_from_occupancy_analytic_sphere_and_trimesh_box():
    import trimesh

    centres = np.stack(np.meshgrid(*[np.arange(50) * V - 1.0] * 3, indexing="ij"), axis=-1)
    sphere = Sphere((0.02, -0.1, 0.05), 0.35)
    sdf = SceneSDF.from_occupancy(sphere.sdf(centres.reshape(-1, 3)).reshape(50, 50, 50) < 0, (-1.0, -1.0, -1.0), V)
    q = np.random.default_rng(0).uniform(-0.9, 0.9, size=(20000, 3))
    truth, estimate = sphere.sdf(q), sdf.query(torch.tensor(q)).numpy()
    near = np.abs(truth) < 0.3
    assert np.abs(estimate - truth)[near].max() <= 1.0 * V
    assert (np.sign(estimate) == np.sign(truth))[np.abs(truth) > V].all()

    box = Box((0.3, -0.2, 0.5), (0.6, 0.3, 0.4))
    grid = trimesh.creation.box(extents=box.size, transform=trimesh.transformations.translation_matrix(box.center))
    voxels = grid.voxelized(pitch=V).fill()  # tight around the box: pad it with free voxels
    sdf = SceneSDF.from_occupancy(np.pad(voxels.matrix, 10), voxels.transform[:3, 3] - 10 * V, V)
    q = np.random.default_rng(1).uniform(np.array(box.center) - 0.5, np.array(box.center) + 0.5, size=(20000, 3))
    truth, estimate = box.sdf(q), sdf.query(torch.tensor(q)).numpy()
    assert np.abs(estimate - truth)[np.abs(truth) < 0.3].max() <= 1.5 * V


def test_empty_scene_is_uniformly_far():
    sdf = SceneSDF.from_points(np.empty((0, 3)), SDFConfig(), box=(LOWER, UPPER))
    values = sdf.query(torch.rand(10, 3))
    assert torch.allclose(values, values[0]) and values[0] > 3.0


def test_malformed_input_raises_clear_errors(scene):
    _, sdf, _, _ = scene
    with pytest.raises(ValueError, match=r"points must be shaped \(\.\.\., 3\), got \(4, 2\)"):
        sdf.query(torch.zeros(4, 2))
    with pytest.raises(ValueError, match="points must be float32 or float64, got torch.int64"):
        sdf.query(torch.zeros(4, 3, dtype=torch.long))
    with pytest.raises(ValueError, match="points must be a torch.Tensor"):
        sdf.query(np.zeros((4, 3)))
    with pytest.raises(ValueError, match="occupancy must be a bool array, got float64"):
        SceneSDF.from_occupancy(np.zeros((4, 4, 4)), (0, 0, 0), V)
    with pytest.raises(ValueError, match=r"occupancy must be shaped \(X, Y, Z\)"):
        SceneSDF.from_occupancy(np.zeros((4, 4), bool), (0, 0, 0), V)
    with pytest.raises(ValueError, match=r"points_base must be shaped \(N, 3\)"):
        SceneSDF.from_points(np.zeros((5, 2)), SDFConfig(), box=(LOWER, UPPER))
    with pytest.raises(ValueError, match="SDF box needs lower < upper"):
        SceneSDF.from_points(np.zeros((5, 3)), SDFConfig(), box=(UPPER, LOWER))
    with pytest.raises(ValueError, match="voxel_size must be > 0"):
        SDFConfig(voxel_size=0.0)
    with pytest.raises(ValueError, match=r"obstacle_labels_grasp must be a non-empty subset of \[0, 1, 2\]"):
        SDFConfig(obstacle_labels_grasp=(0, 5))


def test_distance_to_voxels_matches_scipys_exact_edt_on_an_anisotropic_grid():
    """The ``edt`` package's transform gives scipy's distances (to float rounding), edges of the grid included."""
    rng = np.random.default_rng(3)
    target = rng.random((37, 23, 19)) < 0.01
    target[0, 0, 0] = target[-1, 5, -1] = True
    expected = ndimage.distance_transform_edt(~target) * 0.02
    got = sdf_module.distance_to_voxels(target, 0.02)
    assert got.dtype == np.float32 and got.shape == target.shape
    np.testing.assert_allclose(got, expected, atol=1e-6)
    assert float(got.max()) > 0.1 and np.all(got[target] == 0)
