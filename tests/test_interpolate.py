"""The plant between two captures (growsplat.interp): the path along the field against analytic
answers, the appearance rules, the time laws, the run folder's refusals, the command, and the
leave-one-day-out measure on a generated plant."""

from __future__ import annotations

import datetime
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from growsplat.deform.field import DeformationField, NodeGraph, NodeState
from growsplat.interp import (
    InterpolateConfig,
    InterpolationError,
    LeafCurve,
    PairInterpolator,
    RunSequence,
    daily_plants,
    daily_times,
    fit_logistic,
    leaf_fraction,
    parse_time,
)
from growsplat.io.splat_ply import read_splat_ply, write_splat_ply
from growsplat.register.knn import knn
from growsplat.splats import Splats
from parity import case, cpu_results


def random_splats(rng, n: int, centre=(0.0, 0.0, 0.0), spread: float = 0.05, degree: int = 1) -> Splats:
    f = lambda a: torch.tensor(a, dtype=torch.float32)  # noqa: E731
    return Splats(f(np.asarray(centre) + rng.uniform(-spread, spread, (n, 3))), f(rng.normal(size=(n, 4))),
                  f(rng.uniform(-6.0, -4.5, (n, 3))), f(rng.normal(size=n)), f(rng.normal(size=(n, 3))),
                  f(rng.normal(size=(n, (degree + 1) ** 2 - 1, 3))))  # fmt: skip


def graph_on(nodes: np.ndarray, sigma: float, neighbours: int = 4) -> NodeGraph:
    """Each node joined to its nearest ``neighbours`` (a CSR graph as the solve builds one)."""
    k = min(neighbours, len(nodes) - 1)
    index = knn(nodes, k + 1)[0][:, 1:]
    offsets = np.arange(0, len(nodes) * k + 1, k, dtype=np.int32)
    return NodeGraph(nodes, offsets, index.reshape(-1).astype(np.int32), sigma)


def random_field(rng, nodes: int = 30, T: np.ndarray | None = None) -> DeformationField:
    positions = rng.uniform(-0.05, 0.05, (nodes, 3))
    state = NodeState(Rotation.from_rotvec(rng.normal(0, 0.3, (nodes, 3))).as_matrix(), rng.normal(0, 0.01, (nodes, 3)),
                      rng.normal(0, 0.1, nodes))  # fmt: skip
    return DeformationField(np.eye(4) if T is None else T, graph_on(positions, 0.02), state, 1.0)


def rigid(rotvec, shift) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = Rotation.from_rotvec(rotvec).as_matrix(), shift
    return T


def covariance(s: Splats) -> np.ndarray:
    q = s.unit_quats.double().numpy()
    R = Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_matrix()
    return np.einsum("nij,nj,nkj->nik", R, np.exp(2 * s.log_scales.double().numpy()), R)


# ------------------------------------------------------------------------------ the path
def test_tau_zero_is_the_older_splats_exactly_and_tau_one_follows_the_field():
    rng = np.random.default_rng(0)
    field = random_field(rng, T=rigid([0.1, 0.2, 0.3], [0.01, 0.02, -0.03]))
    older, newer = random_splats(rng, 800), random_splats(rng, 600)
    pair = PairInterpolator(older, newer, field)
    start = pair.at(0.0)
    for name, tensor in older.tensors().items():
        assert torch.equal(start.tensors()[name], tensor), name
    end = pair.at(1.0)
    partnered = pair.partner >= 0
    expected = field.apply(older.means.double().numpy()[partnered])
    assert 0 < partnered.sum() < len(older)
    np.testing.assert_allclose(end.means[: partnered.sum()].double().numpy(), expected, atol=2e-8)


def test_one_node_field_follows_the_slerp_path_about_its_node():
    """D(p) = R (p - g) + g + t for a single node: at tau an older Gaussian is at g + R^tau (p - g)
    + tau t, turned by R^tau (R^tau = exp(tau log R)); a newer one fading in comes back from y along
    g + R^(tau - 1) (y - g - t) + tau t, the same path seen from its end."""
    rng = np.random.default_rng(1)
    g, rotvec, t = np.array([0.01, -0.02, 0.03]), np.array([0.2, -0.5, 0.9]), np.array([0.004, 0.01, -0.02])
    field = DeformationField(np.eye(4), NodeGraph(g[None], np.zeros(2, np.int32), np.zeros(0, np.int32), 0.05),
                             NodeState(Rotation.from_rotvec(rotvec).as_matrix()[None], t[None], np.zeros(1)), 1.0)
    older = random_splats(rng, 200)
    p = older.means.double().numpy()
    images = older.map(lambda x: x.clone())
    images.means = torch.tensor(field.apply(p), dtype=torch.float32)
    extra = random_splats(rng, 50, centre=g + t, spread=0.04)
    newer = Splats(**{k: torch.cat([images.tensors()[k], extra.tensors()[k]]) for k in older.tensors()})
    pair = PairInterpolator(older, newer, field)
    assert np.array_equal(pair.partner, np.arange(200))
    assert np.array_equal(pair.newcomer, np.r_[np.zeros(200), np.ones(50)])
    y = extra.means.double().numpy()
    for tau in (0.25, 0.5, 0.8):
        R_tau = Rotation.from_rotvec(tau * rotvec)
        moved = pair.at(tau)
        assert len(moved) == 250
        np.testing.assert_allclose(moved.means[:200].double().numpy(), g + R_tau.apply(p - g) + tau * t, atol=1e-7)
        turned = (R_tau * Rotation.from_quat(older.unit_quats.double().numpy()[:, [1, 2, 3, 0]])).as_quat()
        got = moved.unit_quats[:200].double().numpy()[:, [1, 2, 3, 0]]
        np.testing.assert_allclose(np.abs(np.sum(got * turned, axis=1)), 1.0, atol=1e-6)
        # the distance to the node is kept and the swept angle is tau times the field's
        np.testing.assert_allclose(np.linalg.norm(moved.means[:200].double().numpy() - tau * t - g, axis=1),
                                   np.linalg.norm(p - g, axis=1), rtol=1e-5)  # fmt: skip
        back = Rotation.from_rotvec((tau - 1) * rotvec)
        np.testing.assert_allclose(moved.means[200:].double().numpy(), g + back.apply(y - g - t) + tau * t, atol=1e-7)
    assert torch.equal(pair.at(1.0).means[200:], extra.means)


def test_a_similarity_field_scales_and_turns_the_covariances_by_its_jacobian():
    """Every node R, log s and t_j = (s R - I) g_j + c: D(p) = s R p + c, J = s R, so at tau = 1
    the means are s R p + c and the covariances J Sigma J^T; the rigid T is composed in too."""
    rng = np.random.default_rng(2)
    nodes = rng.uniform(-0.05, 0.05, (25, 3))
    R, s, c = Rotation.from_rotvec([0.3, -0.2, 0.6]).as_matrix(), 1.3, np.array([0.01, 0.0, 0.02])
    T = rigid([0.0, 0.0, 0.4], [0.02, -0.01, 0.0])
    state = NodeState(np.tile(R, (25, 1, 1)), nodes @ (s * R - np.eye(3)).T + c, np.full(25, np.log(s)))
    field = DeformationField(T, graph_on(nodes, 0.02), state, 1.0)
    older = random_splats(rng, 300)
    pair = PairInterpolator(older, older, field, InterpolateConfig(match_radius=1e3))
    end = pair.at(1.0).select(torch.arange(len(older)))  # the moved older Gaussians come first
    J = s * R @ T[:3, :3]
    np.testing.assert_allclose(end.means.double().numpy(), older.means.double().numpy() @ J.T + s * R @ T[:3, 3] + c,
                               atol=1e-6)  # fmt: skip
    sigma = covariance(older)
    np.testing.assert_allclose(covariance(end), J @ sigma @ J.T, rtol=1e-4, atol=1e-12)
    halfway = pair.at(0.5).select(torch.arange(len(older)))
    np.testing.assert_allclose(halfway.log_scales.double().numpy(), older.log_scales.double().numpy() + 0.5 * np.log(s),
                               atol=1e-6)  # fmt: skip


def test_partners_blend_their_colours_and_the_unpartnered_fade():
    rng = np.random.default_rng(3)
    field = DeformationField(np.eye(4), graph_on(rng.uniform(-0.05, 0.05, (10, 3)), 0.02), NodeState.identity(10), 1.0)
    kept, lost = random_splats(rng, 30), random_splats(rng, 20, centre=(-0.5, 0.0, 0.0), spread=0.01)
    older = Splats(**{k: torch.cat([kept.tensors()[k], lost.tensors()[k]]) for k in kept.tensors()})
    # The newer day: the first 30 older Gaussians (a hair away, new colours) and 20 far away (a new
    # leaf); the last 20 older ones are not seen on it.
    shifted = older.select(torch.arange(30)).map(lambda t: t.clone())
    shifted.means += 1e-4
    far = random_splats(rng, 20, centre=(0.5, 0.0, 0.0), spread=0.01)
    newer = Splats(**{k: torch.cat([shifted.tensors()[k], far.tensors()[k]]) for k in shifted.tensors()})
    newer.sh_dc[:] = torch.tensor(rng.normal(size=(50, 3)), dtype=torch.float32)
    pair = PairInterpolator(older, newer, field)
    assert np.array_equal(pair.partner, np.r_[np.arange(30), np.full(20, -1)].astype(np.int32))
    assert np.array_equal(pair.newcomer, np.r_[np.zeros(30), np.ones(20)].astype(np.int32))
    tau = 0.25
    mid = pair.at(tau)
    assert len(mid) == 50 + 20
    blended = (1 - tau) * older.sh_dc[:30].numpy() + tau * newer.sh_dc[:30].numpy()
    np.testing.assert_allclose(mid.sh_dc[:30].numpy(), blended, atol=1e-6)
    alpha_old, alpha_new = older.opacities.double().numpy(), newer.opacities.double().numpy()
    np.testing.assert_allclose(mid.opacities[:30].double().numpy(), (1 - tau) * alpha_old[:30] + tau * alpha_new[:30],
                               rtol=1e-5)  # fmt: skip
    np.testing.assert_allclose(mid.opacities[30:50].double().numpy(), (1 - tau) * alpha_old[30:], rtol=1e-5)
    np.testing.assert_allclose(mid.opacities[50:].double().numpy(), tau * alpha_new[30:], rtol=1e-5)
    assert torch.equal(mid.means[50:], newer.means[30:])
    end = pair.at(1.0)  # the faded-out are gone, the new leaf is whole
    assert len(end) == 30 + 20 and torch.equal(end.logit_opacities[30:], newer.logit_opacities[30:])
    assert torch.equal(end.sh_dc[:30], newer.sh_dc[:30])
    assert pair.counts() == {"older_gaussians": 50, "newer_gaussians": 50, "partnered": 30, "fading_out": 20,
                             "fading_in": 20}  # fmt: skip


# ------------------------------------------------------------------------------ time laws
def test_the_logistic_fit_recovers_a_leafs_curve_and_its_fractions_respect_the_fast_phase():
    truth = LeafCurve(0.12, 6.0, 1.5)
    days = np.array([0.0, 2.0, 3.0, 5.0, 8.0, 10.0])
    fitted = fit_logistic(days, [truth(t) for t in days])
    assert abs(fitted.size_m - 0.12) < 2e-3 and abs(fitted.mid_days - 6.0) < 0.11 and abs(fitted.rate_days - 1.5) < 0.1
    assert fit_logistic([0.0, 2.0], [0.01, 0.02]) is None  # two days: no curve
    # Between day 5 and day 8 the fast phase (around day 6) comes first: more than half the growth
    # by the middle, the fraction the curve's own (f(t) - f(a)) / (f(b) - f(a)).
    tau = leaf_fraction(fitted, 6.5, 5.0, 8.0)
    assert tau == pytest.approx((truth(6.5) - truth(5.0)) / (truth(8.0) - truth(5.0)), abs=0.005) and tau > 0.53
    assert leaf_fraction(LeafCurve(0.1, 0.0, 0.3), 30.5, 30.0, 31.0) == pytest.approx(0.5)  # saturated: linear


def test_the_leaf_law_moves_each_leaf_by_its_own_fraction():
    rng = np.random.default_rng(4)
    g, t = np.zeros(3), np.array([0.0, 0.0, 0.02])
    field = DeformationField(np.eye(4), NodeGraph(g[None], np.zeros(2, np.int32), np.zeros(0, np.int32), 0.05),
                             NodeState(np.eye(3)[None], t[None], np.zeros(1)), 1.0)
    older = random_splats(rng, 40)
    organ = np.r_[np.full(20, 1), np.full(20, 0)].astype(np.int32)  # leaf 1 and the stem
    curve = LeafCurve(0.1, 6.0, 1.0)
    pair = PairInterpolator(older, older, field, InterpolateConfig(match_radius=1e3), "cpu", organ, organ, {1: curve},
                            (5.0, 8.0))  # fmt: skip
    moved = pair.at(0.5).select(torch.arange(len(older)))
    rise = (moved.means - older.means)[:, 2].double().numpy() / 0.02
    np.testing.assert_allclose(rise[:20], leaf_fraction(curve, 6.5, 5.0, 8.0), atol=1e-5)
    np.testing.assert_allclose(rise[20:], 0.5, atol=1e-5)


def test_times_parse_strictly():
    assert parse_time("2026-03-02") == datetime.datetime(2026, 3, 2)
    assert parse_time("2026-03-02T18:30") == datetime.datetime(2026, 3, 2, 18, 30)
    for bad in ("2026-3-2", "2026-02-30", "2026-03-02 18:30", "2026-03-02T25:00", "yesterday"):
        with pytest.raises(InterpolationError, match="not a time; give YYYY-MM-DD or YYYY-MM-DDTHH:MM"):
            parse_time(bad)


# ------------------------------------------------------------------------------ a run folder
DATES = ("2026-03-01", "2026-03-02", "2026-03-04", "2026-03-05")


def fake_run(root: Path, failed: str | None = None, without_fields: bool = False) -> Path:
    """A run folder as `growsplat run` leaves it (summary.json, per day splats_world.ply, growth.json,
    deformation.npz), with hand-made splats and fields."""
    rng = np.random.default_rng(5)
    days, previous = [], None
    for date in DATES:
        ok = date != failed
        days.append({"date": date, "status": "ok" if ok else "registration_failed",
                     "message": "" if ok else f"{date}: registration to {previous} failed: injected",
                     "T_W_k": np.eye(4).tolist() if ok else None})  # fmt: skip
        if not ok:
            continue
        write_splat_ply(root / date / "splats_world.ply", random_splats(rng, 120))
        if previous is not None and not without_fields:
            (root / date).mkdir(parents=True, exist_ok=True)
            (root / date / "growth.json").write_text(json.dumps({"from": previous, "ok": True, "reason": ""}))
            random_field(rng, 12).save(root / date / "deformation.npz")
        previous = date
    (root / "summary.json").write_text(json.dumps({"days": days}))
    return root


def test_a_run_gives_the_plant_between_its_days_and_its_own_splats_on_them(tmp_path):
    run = RunSequence(fake_run(tmp_path))
    splats, info = run.splats_at(parse_time("2026-03-03T00:00"))
    assert (info["older"], info["newer"], info["tau"]) == ("2026-03-02", "2026-03-04", 0.5)
    pair = run.pair("2026-03-02", "2026-03-04")
    expected = pair.at(0.5)
    assert all(torch.equal(splats.tensors()[k], v) for k, v in expected.tensors().items())
    on_day, info = run.splats_at(parse_time("2026-03-05"))
    assert info["observed"] == "2026-03-05"
    assert torch.equal(on_day.means, read_splat_ply(tmp_path / "2026-03-05" / "splats_world.ply").means)
    times = daily_times(run, 4)
    assert len(times) == 4 * 4 + 1 and times[1] == datetime.datetime(2026, 3, 1, 6)


def test_daily_steps_hold_the_older_day_where_a_pair_has_no_field(tmp_path):
    run = fake_run(tmp_path)
    (run / "2026-03-04" / "growth.json").write_text(json.dumps({"from": "2026-03-02", "ok": False,
                                                                "reason": "injected"}))  # fmt: skip
    sequence = RunSequence(run)
    frames = list(daily_plants(sequence, InterpolateConfig(frames_per_day=2)))
    assert [when for when, _, _ in frames] == daily_times(sequence, 2) and len(frames) == 9
    held = sequence.splats("2026-03-02")
    for when, splats, note in frames:
        if datetime.datetime(2026, 3, 2) < when < datetime.datetime(2026, 3, 4):
            assert "failed its checks (injected)" in note and torch.equal(splats.means, held.means)
        else:
            assert note is None
    assert torch.equal(frames[-1][1].means, sequence.splats("2026-03-05").means)


@pytest.mark.parametrize("case, at, message", [
    ("outside", "2026-03-06T12:00", r"outside the registered days .* \(2026-03-01 \.\. 2026-03-05\).*--extrapolate"),
    ("failed", "2026-03-03T12:00", r"the capture of 2026-03-04 between 2026-03-02 and 2026-03-05 is not in W "
                                   r"\(registration_failed: 2026-03-04: registration to 2026-03-02 failed: injected\)"),
    ("old run", "2026-03-01T12:00", r"2026-03-02/growth.json: not found; this run has no growth fields .* its "
                                    r"deform stage writes the growth fields"),
    ("malformed", "2026-03-01 12:00", r"not a time"),
])  # fmt: skip
def test_the_command_refuses_bad_input_with_one_line_and_writes_nothing(tmp_path, capsys, case, at, message):
    from growsplat.cli import main

    run = fake_run(tmp_path / "run", failed="2026-03-04" if case == "failed" else None,
                   without_fields=case == "old run")  # fmt: skip
    out = tmp_path / "plant.ply"
    assert main(["interpolate", str(run), "--at", at, "--out", str(out), "--device", "cpu"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith("interpolate: ") and __import__("re").search(message, err), err
    assert not out.exists() and not list(tmp_path.glob(".*"))


def test_the_command_writes_the_interpolated_splats_and_extrapolates_only_when_asked(tmp_path, capsys):
    from growsplat.cli import main

    run = fake_run(tmp_path / "run")
    out = tmp_path / "plant.ply"
    assert main(["interpolate", str(run), "--at", "2026-03-04T18:00", "--out", str(out), "--device", "cpu"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert (info["older"], info["newer"], info["tau"]) == ("2026-03-04", "2026-03-05", 0.75)
    assert not info["extrapolated"]
    expected = RunSequence(run).pair("2026-03-04", "2026-03-05").at(0.75)
    assert torch.equal(read_splat_ply(out).means, expected.means) and info["gaussians"] == len(expected)
    assert main(["interpolate", str(run), "--at", "2026-03-05T12:00", "--out", str(out), "--extrapolate"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["extrapolated"] and info["tau"] == pytest.approx(1.5)


# ------------------------------------------------------------------------------ leave one day out
def test_leave_one_day_out_on_a_generated_plant_beats_the_nearest_day():
    """Days 0 and 2 of a generated plant (its surface samples as Gaussians in P, the field solved
    between them) give day 1: the interpolated Gaussians lie closer to day 1's true surface than
    either neighbour's, measured by the symmetric Chamfer distance."""
    from growsplat.cloud import Cloud
    from growsplat.deform import solve_growth
    from growsplat.synthetic import GrowthParams, capture_ages_days, plant_mesh, sample_surface
    from growsplat.splats import rgb_to_sh_dc

    params = GrowthParams(seed=3)
    ages = capture_ages_days(params, 3)
    rng = np.random.default_rng(0)
    clouds = [Cloud(*sample_surface(plant_mesh(params, k), 3000, rng)[:2]) for k in range(3)]

    def as_splats(cloud):
        n = len(cloud)
        f = lambda a: torch.tensor(a, dtype=torch.float32)  # noqa: E731
        return Splats(f(cloud.points), f(np.tile([1.0, 0, 0, 0], (n, 1))), f(np.full((n, 3), np.log(1e-3))),
                      f(np.full(n, 3.0)), f(rgb_to_sh_dc(cloud.colors)), torch.zeros(n, 0, 3))  # fmt: skip

    growth = solve_growth(clouds[0], clouds[2], np.eye(4), ages[2] - ages[0])
    assert growth.ok, growth.reason
    pair = PairInterpolator(as_splats(clouds[0]), as_splats(clouds[2]), growth.field)
    tau = (ages[1] - ages[0]) / (ages[2] - ages[0])
    middle = pair.at(tau)
    kept = middle.opacities.numpy() > 0.5  # the plant's Gaussians, not the faint half-faded ones
    truth = clouds[1].points

    def chamfer(points):
        return 0.5 * (knn(truth, 1, points)[1].mean() + knn(points, 1, truth)[1].mean())

    interpolated = chamfer(middle.means.double().numpy()[kept])
    nearest = min(chamfer(clouds[0].points), chamfer(clouds[2].points))
    assert interpolated < 0.7 * nearest, (interpolated, nearest)


# ------------------------------------------------------------------------------ CPU and CUDA
@case
def interpolate_parity(device: str) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(6)
    field = random_field(rng, T=rigid([0.1, -0.2, 0.3], [0.01, 0.0, 0.02]))
    older, newer = random_splats(rng, 2000, degree=2), random_splats(rng, 1500, degree=2)
    pair = PairInterpolator(older, newer, field, device=device)
    s = pair.at(0.37)
    return {"partner": pair.partner, "newcomer": pair.newcomer, **{k: v.numpy() for k, v in s.tensors().items()}}


@pytest.mark.cuda
def test_cuda_interpolation_matches_cpu():
    cpu, gpu = cpu_results("interpolate_parity"), interpolate_parity("cuda")
    np.testing.assert_array_equal(gpu["partner"], cpu["partner"])
    np.testing.assert_array_equal(gpu["newcomer"], cpu["newcomer"])
    for name in ("means", "quats", "log_scales", "logit_opacities", "sh_dc", "sh_rest"):
        np.testing.assert_allclose(gpu[name], cpu[name], rtol=1e-5, atol=1e-6, err_msg=name)
