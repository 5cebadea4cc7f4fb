"""Non-rigid growth: the embedded-deformation kernels against a dense torch reference (autograd
Jacobians of the same energy), skinning against brute force, the field file, and the solve against
the generator's material flow."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from parity import case, cpu_results

from growsplat.cloud import Cloud
from growsplat.deform import DeformationError, DeformationField, DeformConfig, FieldFileError, NodeGraph, NodeState, solve_growth
from growsplat.deform.field import bind, deform
from growsplat.deform.solve import node_graph, sample_nodes
from growsplat.geometry import make_transform, rot_z, rotvec_to_rotmat, transform_points
from growsplat.kernels import deform as deform_kernels
from growsplat.register.knn import as_points
from growsplat.synthetic.mesh import barycentric_colors, barycentric_points, sample_surface_barycentric
from growsplat.synthetic.plant import GrowthParams, material_flow, plant_height_m, plant_mesh
from growsplat.warp_runtime import init

wp = init()
K = deform_kernels.K_NODES
P = deform_kernels.NODE_PARAMS


def random_problem(rng, n_nodes=6, n_points=40):
    """A small chain graph with a random non-identity state and points bound to random nodes."""
    nodes = rng.uniform(-0.05, 0.05, (n_nodes, 3))
    neighbours = [[j for j in (i - 1, i + 1, i + 2) if 0 <= j < n_nodes and j != i] for i in range(n_nodes)]
    sym = [sorted(set(nb) | {j for j in range(n_nodes) if i in neighbours[j]}) for i, nb in enumerate(neighbours)]
    offsets = np.concatenate([[0], np.cumsum([len(s) for s in sym])]).astype(np.int32)
    graph = NodeGraph(nodes, offsets, np.concatenate(sym).astype(np.int32), 0.03)
    state = NodeState(
        np.stack([rotvec_to_rotmat(rng.normal(0, 0.3, 3)) for _ in range(n_nodes)]),
        rng.normal(0, 0.01, (n_nodes, 3)),
        rng.normal(0, 0.1, n_nodes),
    )
    points = rng.uniform(-0.06, 0.06, (n_points, 3))
    skin_nodes = np.stack([rng.choice(n_nodes, K, replace=False) for _ in range(n_points)]).astype(np.int32)
    skin_weights = rng.random((n_points, K))
    skin_weights[:, -1] = 0.0  # an unused slot, as binding leaves when a node has few neighbours
    skin_weights /= skin_weights.sum(1, keepdims=True)
    return graph, state, points, skin_nodes, skin_weights


def torch_deform(x, graph, state, points, skin_nodes, skin_weights):
    """Dense reference of D(p) at the update x (J, 7) applied to the state, as the solver applies it."""
    x = x.reshape(-1, P)
    omega, dt, dl = x[:, :3], x[:, 3:6], x[:, 6]
    theta = torch.linalg.norm(omega, dim=1, keepdim=True).clamp_min(1e-30)
    k = omega / theta
    Kx = torch.zeros(len(x), 3, 3, dtype=x.dtype)
    Kx[:, 0, 1], Kx[:, 0, 2], Kx[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    Kx = Kx - Kx.transpose(1, 2)
    s, c = torch.sin(theta)[:, :, None], torch.cos(theta)[:, :, None]
    dR = torch.eye(3, dtype=x.dtype) + s * Kx + (1 - c) * Kx @ Kx
    R = dR @ torch.as_tensor(state.rotations)
    t = torch.as_tensor(state.translations) + dt
    log_s = torch.as_tensor(state.log_scales) + dl
    g = torch.as_tensor(graph.positions)
    p = torch.as_tensor(points)
    idx = torch.as_tensor(skin_nodes, dtype=torch.long)
    w = torch.as_tensor(skin_weights)
    v = torch.exp(log_s[idx])[..., None] * torch.einsum("nkij,nkj->nki", R[idx], p[:, None] - g[idx])
    return (w[..., None] * (v + g[idx] + t[idx])).sum(1)


def gauss_newton_reference(residual_fn, n_params):
    """(J^T J, J^T r) of residual_fn at x = 0 by autograd (float64)."""
    x0 = torch.zeros(n_params, dtype=torch.float64)
    J = torch.autograd.functional.jacobian(residual_fn, x0)
    r = residual_fn(x0)
    return (J.T @ J).numpy(), (J.T @ r).numpy()


def accumulated(launch_fn, n_params):
    """Run kernels that add into (JTJ upper triangle, JTr); return the full symmetric JTJ and JTr."""
    JTJ = wp.zeros((n_params, n_params), dtype=wp.float64, device="cpu")
    JTr = wp.zeros(n_params, dtype=wp.float64, device="cpu")
    launch_fn(JTJ, JTr)
    A = JTJ.numpy()
    return A + A.T - np.diag(np.diag(A)), JTr.numpy()


def device_state(state):
    return state.on_device("cpu")


def test_deformed_points_match_the_dense_reference():
    graph, state, points, skin_nodes, skin_weights = random_problem(np.random.default_rng(0))
    from growsplat.deform.field import Skin

    skin = Skin(wp.array(skin_nodes, dtype=wp.int32), wp.array(skin_weights, dtype=wp.float64))
    ours = deform(graph, state, skin, as_points(points)).numpy()
    ref = torch_deform(torch.zeros(len(graph) * P, dtype=torch.float64), graph, state, points, skin_nodes,
                       skin_weights).numpy()
    np.testing.assert_allclose(ours, ref, atol=1e-12)


def test_data_terms_are_the_gauss_newton_system_of_the_energy():
    rng = np.random.default_rng(1)
    graph, state, points, skin_nodes, skin_weights = random_problem(rng)
    targets = rng.uniform(-0.06, 0.06, (30, 3))
    normals = rng.normal(size=(30, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    pair_source = rng.integers(0, len(points), 50).astype(np.int32)
    pair_target = rng.integers(0, len(targets), 50).astype(np.int32)
    plane_w, point_w, scale = 0.7, 0.3, 0.02
    n_params = P * len(graph)
    moved0 = torch_deform(torch.zeros(n_params, dtype=torch.float64), graph, state, points, skin_nodes,
                          skin_weights).numpy()
    # IRLS: the robust weight is evaluated at the current state and held fixed in the step.
    dist = np.linalg.norm(moved0[pair_source] - targets[pair_target], axis=1) / scale
    rho = 1.0 / (1.0 + dist**2) ** 2

    def residuals(x):
        d = torch_deform(x, graph, state, points, skin_nodes, skin_weights)[pair_source] - torch.as_tensor(targets[pair_target])
        plane = (d * torch.as_tensor(normals[pair_target])).sum(1) * torch.as_tensor(np.sqrt(plane_w * rho))
        point = d * torch.as_tensor(np.sqrt(point_w * rho))[:, None]
        return torch.cat([plane, point.reshape(-1)])

    A_ref, b_ref = gauss_newton_reference(residuals, n_params)
    rotations, _, log_scales = device_state(state)

    def launch(JTJ, JTr):
        wp.launch(deform_kernels.data_terms_kernel, dim=len(pair_source), device="cpu",
                  inputs=[as_points(points), as_points(moved0), wp.array(skin_nodes, dtype=wp.int32),
                          wp.array(skin_weights, dtype=wp.float64), as_points(graph.positions), rotations, log_scales,
                          wp.array(pair_source, dtype=wp.int32), wp.array(pair_target, dtype=wp.int32),
                          as_points(targets), as_points(normals), plane_w, point_w, scale],
                  outputs=[JTJ, JTr])

    A, b = accumulated(launch, n_params)
    np.testing.assert_allclose(A, A_ref, rtol=1e-9, atol=1e-14)
    np.testing.assert_allclose(b, b_ref, rtol=1e-9, atol=1e-14)


def test_graph_and_node_terms_are_the_gauss_newton_system_of_the_regulariser():
    rng = np.random.default_rng(2)
    graph, state, *_ = random_problem(rng)
    rigidity, smooth, prior, bound_w = 0.8, 0.2, 0.05, 3.0
    bound = float(np.median(np.linalg.norm(state.translations, axis=1)))  # some nodes beyond it
    src, dst = graph.edges()
    n_params = P * len(graph)
    beyond = np.linalg.norm(state.translations, axis=1) > bound

    def residuals(x):
        x = x.reshape(-1, P)
        g = torch.as_tensor(graph.positions)
        moved_k = torch_deform(x.reshape(-1), graph, state, graph.positions[dst],
                               np.stack([src, src, src, src], 1).astype(np.int32),
                               np.tile([1.0, 0.0, 0.0, 0.0], (len(src), 1)))
        t = torch.as_tensor(state.translations) + x[:, 3:6]
        log_s = torch.as_tensor(state.log_scales) + x[:, 6]
        edge = (moved_k - (g[dst] + t[dst])) * np.sqrt(rigidity)
        scale_edge = (log_s[src] - log_s[dst]) * np.sqrt(smooth)
        node = log_s * np.sqrt(prior)
        excess = (torch.linalg.norm(t, dim=1) - bound)[torch.as_tensor(beyond)] * np.sqrt(bound_w)
        return torch.cat([edge.reshape(-1), scale_edge, node, excess])

    A_ref, b_ref = gauss_newton_reference(residuals, n_params)
    rotations, translations, log_scales = device_state(state)

    def launch(JTJ, JTr):
        wp.launch(deform_kernels.edge_terms_kernel, dim=len(src), device="cpu",
                  inputs=[wp.array(src, dtype=wp.int32), wp.array(dst, dtype=wp.int32), as_points(graph.positions),
                          rotations, translations, log_scales, rigidity, smooth],
                  outputs=[JTJ, JTr])
        wp.launch(deform_kernels.node_terms_kernel, dim=len(graph), device="cpu",
                  inputs=[translations, log_scales, prior, bound, bound_w], outputs=[JTJ, JTr])

    A, b = accumulated(launch, n_params)
    np.testing.assert_allclose(A, A_ref, rtol=1e-9, atol=1e-14)
    np.testing.assert_allclose(b, b_ref, rtol=1e-9, atol=1e-14)


def test_binding_takes_the_nearest_nodes_of_the_owner_and_its_neighbours():
    rng = np.random.default_rng(3)
    graph, _, points, *_ = random_problem(rng, n_nodes=10, n_points=200)
    skin = bind(graph, points)
    nodes, weights = skin.nodes.numpy(), skin.weights.numpy()
    for p, got_nodes, got_w in zip(points, nodes, weights):
        d2 = ((graph.positions - p) ** 2).sum(1)
        owner = int(np.argmin(d2))
        candidates = np.concatenate([[owner], graph.neighbours[graph.offsets[owner]:graph.offsets[owner + 1]]])
        best = candidates[np.argsort(d2[candidates], kind="stable")][:K]
        w = np.exp(-(d2[best] - d2[best].min()) / (2 * graph.sigma**2))
        used = got_w > 0
        np.testing.assert_array_equal(np.sort(got_nodes[used]), np.sort(best))
        np.testing.assert_allclose(np.sort(got_w[used]), np.sort(w / w.sum()), rtol=1e-12)


def test_node_graph_joins_touching_patches_only():
    """Two parallel sheets 3 node spacings apart: nodes join along each sheet, never across."""
    rng = np.random.default_rng(4)
    u, v = rng.random((2, 4000))
    sheet = np.stack([0.1 * u, 0.05 * v, np.zeros_like(u)], 1)
    points = np.concatenate([sheet, sheet + [0, 0, 0.015]])
    rows, spacing = sample_nodes(points, 0.005, 400)
    graph, owner = node_graph(points, rows, spacing)
    src, dst = graph.edges()
    layer = graph.positions[:, 2] > 0.0075
    assert len(src) > 2 * len(graph)
    assert not np.any(layer[src] != layer[dst])
    assert np.all(np.linalg.norm(graph.positions[src] - graph.positions[dst], axis=1) < 4 * spacing)


def test_field_file_round_trip_and_foreign_files(tmp_path):
    graph, state, points, *_ = random_problem(np.random.default_rng(5))
    field = DeformationField(make_transform(rot_z(0.3), [0.01, 0.02, 0.0]), graph, state, 1e-4)
    field.save(tmp_path / "deformation.npz")
    again = DeformationField.load(tmp_path / "deformation.npz")
    np.testing.assert_array_equal(field.apply(points), again.apply(points))
    assert again.beta == 1e-4
    np.savez(tmp_path / "other.npz", points=points)
    with pytest.raises(FieldFileError, match="other.npz"):
        DeformationField.load(tmp_path / "other.npz")
    (tmp_path / "broken.npz").write_bytes(b"not a zip")
    with pytest.raises(FieldFileError, match="broken.npz"):
        DeformationField.load(tmp_path / "broken.npz")


def generator_pair(n=4000, older=3, newer=4, seed=3):
    """Day ``older`` and ``newer`` of a generator plant sampled with colours: SOURCE the material
    points of the older day (growsplat.synthetic.plant.material_flow), TARGET fresh samples of the
    newer day re-placed by a yaw and a shift; also the true moved SOURCE points (TARGET frame), their
    organs and the newer day's height [m]."""
    params = GrowthParams(seed=seed)
    flow = material_flow(params, older, newer, n, np.random.default_rng(seed))
    older_mesh, newer_mesh = plant_mesh(params, older), plant_mesh(params, newer)
    # The same draws as material_flow's, for the colours of its samples.
    faces, weights = sample_surface_barycentric(older_mesh, n, np.random.default_rng(seed))
    source = Cloud(flow["points"], barycentric_colors(older_mesh, faces, weights))
    faces, weights = sample_surface_barycentric(newer_mesh, n, np.random.default_rng(seed + 1))
    T = make_transform(rot_z(np.radians(30.0)), [0.02, -0.01, 0.0])
    target = Cloud(transform_points(T, barycentric_points(newer_mesh, faces, weights)),
                   barycentric_colors(newer_mesh, faces, weights))
    return source, target, T, transform_points(T, flow["moved"]), flow["organ"], plant_height_m(newer_mesh)


def test_growth_follows_the_generator_material_flow():
    source, target, T, moved_true, organ, height = generator_pair()
    result = solve_growth(source, target, T, days=2.0)
    assert result.ok, result.reason
    moved = result.field.apply(source.points)
    epe = np.linalg.norm(moved - moved_true, axis=1)
    rigid = np.linalg.norm(transform_points(T, source.points) - moved_true, axis=1)
    # Measured on this pair: 0.87 % of the height against 7.3 % rigid-only (ratio 0.12; seed 5: 1.04 %, 0.13).
    assert epe.mean() < 0.3 * rigid.mean()
    assert epe.mean() < 0.02 * height
    assert result.fitness > 0.95 and result.max_displacement_m <= np.sqrt(result.field.beta)
    # The field is evaluable anywhere: the same answer from the saved field.
    np.testing.assert_allclose(result.field.displacement(source.points[:10]),
                               moved[:10] - transform_points(T, source.points[:10]), atol=1e-12)


def test_bad_input_is_refused_or_flagged():
    source, target, T, *_ = generator_pair(n=1500)
    with pytest.raises(DeformationError, match="at least 50"):
        solve_growth(source.select(np.arange(20)), target, T)
    far = make_transform(np.eye(3), [1.0, 0.0, 0.0]) @ T
    with pytest.raises(DeformationError, match="do not overlap"):
        solve_growth(source, target, far)
    small = solve_growth(source, target, T, beta=1e-8, config=DeformConfig(stages=((1.0, 3.0, 3),)))
    assert not small.ok and "beta" in small.reason


@case
def deform_parity(device: str) -> dict[str, np.ndarray]:
    """Binding, deformed points and the data term's normal equations of one random problem."""
    rng = np.random.default_rng(6)
    graph, state, points, *_ = random_problem(rng, n_nodes=30, n_points=3000)
    targets = rng.uniform(-0.06, 0.06, (500, 3))
    normals = rng.normal(size=(500, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    pairs = rng.integers(0, [len(points), len(targets)], (4000, 2)).astype(np.int32)
    skin = bind(graph, points, device)
    rest = as_points(points, device)
    moved = deform(graph, state, skin, rest, device)
    rotations, _, log_scales = state.on_device(device)
    n_params = P * len(graph)
    JTJ = wp.zeros((n_params, n_params), dtype=wp.float64, device=device)
    JTr = wp.zeros(n_params, dtype=wp.float64, device=device)
    wp.launch(deform_kernels.data_terms_kernel, dim=len(pairs), device=device,
              inputs=[rest, moved, skin.nodes, skin.weights, as_points(graph.positions, device), rotations, log_scales,
                      wp.array(pairs[:, 0], dtype=wp.int32, device=device),
                      wp.array(pairs[:, 1], dtype=wp.int32, device=device), as_points(targets, device),
                      as_points(normals, device), 0.7, 0.3, 0.02],
              outputs=[JTJ, JTr])
    return {"nodes": skin.nodes.numpy(), "weights": skin.weights.numpy(), "moved": moved.numpy(),
            "JTJ": JTJ.numpy(), "JTr": JTr.numpy()}


@case
def growth_parity(device: str) -> dict[str, np.ndarray]:
    """The whole growth solve on a generator pair: the moved material points and the truth."""
    source, target, T, moved_true, _, height = generator_pair(n=3000)
    result = solve_growth(source, target, T, days=2.0, device=device)
    return {"moved": result.field.apply(source.points, device), "truth": moved_true, "height": np.float64(height)}


@pytest.mark.cuda
def test_cuda_deform_kernels_match_cpu():
    cpu, gpu = cpu_results("deform_parity"), deform_parity("cuda")
    np.testing.assert_array_equal(gpu["nodes"], cpu["nodes"])
    np.testing.assert_allclose(gpu["weights"], cpu["weights"], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(gpu["moved"], cpu["moved"], rtol=0, atol=1e-12)
    # Atomic sums in another order: equal to rounding.
    np.testing.assert_allclose(gpu["JTJ"], cpu["JTJ"], rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(gpu["JTr"], cpu["JTr"], rtol=1e-9, atol=1e-15)


@pytest.mark.cuda
def test_cuda_growth_solve_matches_cpu():
    cpu, gpu = cpu_results("growth_parity"), growth_parity("cuda")
    height = float(cpu["height"])
    apart = np.linalg.norm(gpu["moved"] - cpu["moved"], axis=1)
    epe = {name: np.linalg.norm(r["moved"] - r["truth"], axis=1).mean() / height for name, r in (("cpu", cpu), ("cuda", gpu))}
    print(f"growth solve CPU vs CUDA: mean {apart.mean() / height:.2e}, max {apart.max() / height:.2e} of the height; "
          f"EPE {epe}")
    # Summation order differs (atomics); the solves may part by rounding, not by method.
    assert apart.mean() < 1e-3 * height
    assert abs(epe["cuda"] - epe["cpu"]) < 0.1 * epe["cpu"]
