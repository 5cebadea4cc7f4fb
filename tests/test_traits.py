"""Organ segmentation and traits: the graph kernels against scipy's graph algorithms, the level-curve
measurement against shapes of known length, and the whole step against the generator's truth and
the real maize plant's hand measurements; `growsplat traits` on good and bad input."""

import json

import numpy as np
import pytest
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components, dijkstra

from growsplat import organs
from growsplat.cli import main
from growsplat.cloud import EmptyCloudError
from growsplat.io.cloud_io import read_labelled_cloud_ply
from growsplat.synthetic import GrowthParams, SyntheticConfig, plant_mesh
from growsplat.synthetic.dataset import day_labelled_point_cloud
from growsplat.synthetic.plant import organ_truth
from growsplat.traits import TraitsConfig, measure_plant
from growsplat.traits.graph import components, geodesic_distance, neighbour_graph
from growsplat.traits.measure import circle_radius, level_curve_length, projected_area, top_height
from growsplat.traits.segment import point_scale



def sheet(rng, n):
    """Points on a wavy sheet (metres) with a separate blob far away: two components."""
    u = rng.random((n, 2)) * 0.1
    pts = np.c_[u, 0.01 * np.sin(60 * u[:, 0])]
    pts[: n // 10] = rng.normal(0.0, 0.002, (n // 10, 3)) + [0.5, 0.5, 0.5]
    return pts


def scipy_graph(graph):
    src, dst = graph.edges()
    return csr_matrix((graph.weights.numpy(), (src, dst)), shape=(len(graph), len(graph)))


def test_geodesic_distance_matches_dijkstra():
    rng = np.random.default_rng(0)
    pts = sheet(rng, 1500)
    graph = neighbour_graph(pts, 10, 2.0, 0.05)
    sources = np.array([500, 700])  # on the sheet; the first tenth is the blob
    g = geodesic_distance(graph, sources)
    ref = dijkstra(scipy_graph(graph), directed=True, indices=sources).min(axis=0)
    assert np.isinf(ref).sum() > 0  # the far blob is unreachable
    np.testing.assert_array_equal(np.isinf(g), np.isinf(ref))
    np.testing.assert_allclose(g[np.isfinite(g)], ref[np.isfinite(ref)], rtol=1e-12, atol=1e-15)


def test_geodesic_distance_starts_from_given_distances():
    rng = np.random.default_rng(1)
    pts = sheet(rng, 800)
    graph = neighbour_graph(pts, 10, 2.0, 0.05)
    start = np.full(len(pts), np.inf)
    start[[300, 400]] = [0.0, 0.02]
    dist = dijkstra(scipy_graph(graph), directed=True, indices=[300, 400])
    np.testing.assert_allclose(geodesic_distance(graph, start=start), np.minimum(dist[0], dist[1] + 0.02), rtol=1e-12)


def test_components_match_scipy_within_groups():
    rng = np.random.default_rng(2)
    pts = sheet(rng, 1200)
    graph = neighbour_graph(pts, 8, 2.0, 0.05)
    group = (pts[:, 0] > 0.05).astype(np.int32)  # cut the sheet in two along x
    group[::97] = -1  # some nodes stand alone
    labels = components(graph, group)
    src, dst = graph.edges()
    same = (group[src] == group[dst]) & (group[src] >= 0)
    n_ref, ref = connected_components(csr_matrix((np.ones(same.sum()), (src[same], dst[same])),
                                                 shape=(len(pts), len(pts))), directed=False)
    assert len(np.unique(labels)) == n_ref >= 3
    # The same partition: a one-to-one map between the two labelings.
    pairs = np.unique(np.c_[labels, ref], axis=0)
    assert len(pairs) == n_ref


def test_neighbour_graph_is_symmetric_and_respects_local_scale():
    rng = np.random.default_rng(3)
    dense = np.c_[rng.random((2000, 2)) * 0.05, np.zeros(2000)]
    line = np.c_[np.full(40, 0.2), np.zeros(40), np.linspace(0.0, 0.1, 40)]  # 2.6 mm spacing
    pts = np.r_[dense, line]
    graph = neighbour_graph(pts, 8, 2.0, 0.05)
    src, dst = graph.edges()
    assert set(zip(src.tolist(), dst.tolist())) == set(zip(dst.tolist(), src.tolist()))
    labels = components(graph)
    assert len(np.unique(labels[2000:])) == 1  # the sparse line holds together
    assert labels[2000] != labels[0]  # and is not joined to the sheet 0.15 m away


@pytest.mark.cuda
def test_cuda_graph_kernels_match_scipy():
    rng = np.random.default_rng(4)
    pts = sheet(rng, 3000)
    graph = neighbour_graph(pts, 10, 2.0, 0.05, device="cuda")
    sources = np.array([500, 700])
    g = geodesic_distance(graph, sources)
    ref = dijkstra(scipy_graph(graph), directed=True, indices=sources).min(axis=0)
    np.testing.assert_array_equal(np.isinf(g), np.isinf(ref))
    np.testing.assert_allclose(g[np.isfinite(g)], ref[np.isfinite(ref)], rtol=1e-12, atol=1e-15)
    labels = components(graph)
    src, dst = graph.edges()
    n_ref, ref_labels = connected_components(csr_matrix((np.ones(len(src)), (src, dst)), shape=(len(pts),) * 2),
                                             directed=False)
    assert len(np.unique(np.c_[labels, ref_labels], axis=0)) == n_ref == len(np.unique(labels))


@pytest.mark.parametrize("n", [30, 200])
def test_level_curve_length_of_an_arc_and_a_fold(n):
    rng = np.random.default_rng(n)
    # A 60 deg arc of radius 5 cm (length 5.24 cm), slice thickness 3 mm along z.
    phi = rng.uniform(0.0, np.pi / 3, n)
    arc = np.c_[0.05 * np.cos(phi), 0.05 * np.sin(phi), rng.uniform(0.0, 0.003, n)]
    length, width = level_curve_length(arc, 0.004, np.array([0.0, 0.0, 1.0]))
    chord = 0.05 * 2 * np.sin(np.pi / 6)
    assert abs(length / (0.05 * np.pi / 3) - 1) < (0.10 if n == 30 else 0.025)
    assert abs(width / chord - 1) < (0.08 if n == 30 else 0.03)
    # A leaf folded along its midrib: two 2 cm halves at 140 deg (each 20 deg up from the straight
    # width), length 4 cm, straight width 3.76 cm; 1 mm noise across. (A sharp 90 deg crease
    # loses ~10 %: the chunk at the crease averages across it.)
    t = rng.uniform(-0.02, 0.02, n)
    up = np.radians(20.0)
    fold = np.c_[t * np.cos(up), np.abs(t) * np.sin(up), rng.uniform(0, 0.003, n)]
    fold += rng.normal(0, 0.001, (n, 3)) * [0, 1, 0]
    length, width = level_curve_length(fold, 0.004, np.array([0.0, 0.0, 1.0]))
    assert abs(length / 0.04 - 1) < (0.10 if n == 30 else 0.04)
    assert abs(width / (0.04 * np.cos(up)) - 1) < (0.10 if n == 30 else 0.04)


@pytest.mark.parametrize("shape", ["tip", "dome", "level"])
@pytest.mark.parametrize("seed", [0, 1])
def test_top_height_of_noisy_surfaces(shape, seed):
    """The top of a leaf tip rising to 5 cm, of a dome and of a level disc at 5 cm, 1000 points with
    0.5 mm noise (point scale 1.1-3 mm), within 0.6 mm (measured: 0.5 mm at worst over five draws,
    a level disc 0.2-0.3 mm high)."""
    rng = np.random.default_rng(seed)
    n = 1000
    if shape == "tip":  # a 6 mm wide strip standing up to z = 0.05
        pts = np.c_[rng.uniform(0, 0.006, n), np.zeros(n), rng.uniform(0.0, 0.05, n)]
    else:
        r = 0.03 * np.sqrt(rng.random(n))
        a = rng.uniform(0, 2 * np.pi, n)
        pts = np.c_[r * np.cos(a), r * np.sin(a), 0.05 - (15.0 if shape == "dome" else 0.0) * r**2]
    pts = pts + rng.normal(0.0, 0.0005, pts.shape)
    assert abs(top_height(pts, point_scale(pts)) - 0.05) < 0.0006


def test_circle_radius_and_projected_area():
    rng = np.random.default_rng(5)
    a = rng.uniform(0.0, np.pi, 300)  # half a circle seen: the centroid is off-centre, the fit is not
    xy = 0.004 * np.c_[np.cos(a), np.sin(a)] + [0.1, -0.2]
    assert abs(circle_radius(xy) - 0.004) < 1e-9
    disc = rng.uniform(-0.05, 0.05, (40000, 2))
    disc = disc[np.hypot(*disc.T) < 0.05]
    area = projected_area(np.c_[disc, np.zeros(len(disc))], 0.002)
    assert abs(area / (np.pi * 0.05**2) - 1) < 0.05


def day_cloud(seed: int, day: int, points: int = 20000):
    mesh = plant_mesh(GrowthParams(seed=seed), day)
    pts, colors, organ = day_labelled_point_cloud(mesh, SyntheticConfig(points_per_day=points),
                                                  np.random.default_rng(1000 * seed + day))
    return pts, colors, organ, organ_truth(GrowthParams(seed=seed), day)


def best_iou(pred, truth, organ_id):
    t = truth == organ_id
    return max(np.count_nonzero(t & (pred == p)) / np.count_nonzero(t | (pred == p)) for p in np.unique(pred[t]))


# (seed, day): seeds the segmentation was not tuned on (tools/eval_traits.py ran seeds 0-19).
@pytest.mark.parametrize("seed,day", [(21, 5), (22, 11)])
def test_segmentation_and_traits_against_the_generator(seed, day):
    pts, _, truth_organ, truth = day_cloud(seed, day)
    result = measure_plant(pts, TraitsConfig())
    traits = result.traits
    # Measured on seeds 0-19 (BENCHMARKS.md): leaf count exact on 95 % of days, never too many.
    assert truth["leaf_count"] - 1 <= traits.leaf_count <= truth["leaf_count"]
    # Measured on these two: +0.10 and -0.26 %; seeds 0-19: 98 % of days within 1 %.
    assert abs(traits.plant_height_m / truth["plant_height_m"] - 1) < 0.01
    assert best_iou(result.organ, truth_organ, organs.STEM) > 0.7
    # The large leaves, each matched to the predicted leaf holding most of its points: area within
    # 5 % at the median and 12 % each (measured on seeds 0-19: median 2 %), length 10 %, width
    # 15 %, inclination 10 deg, azimuth 5 deg, insertion height 1 cm.
    big = [t for t in truth["leaves"] if t["area_m2"] > 0.1 * truth["total_leaf_area_m2"]]
    area_errors = []
    for t in big:
        on_leaf = truth_organ == t["id"]
        ids, counts = np.unique(result.organ[on_leaf], return_counts=True)
        got_id = int(ids[np.argmax(counts)])
        got = next(leaf for leaf in traits.leaves if leaf.id == got_id)
        iou = np.count_nonzero(on_leaf & (result.organ == got_id)) / np.count_nonzero(on_leaf | (result.organ == got_id))
        assert iou > 0.85
        area_errors.append(abs(got.area_m2 / t["area_m2"] - 1))
        assert abs(got.length_m / t["length_m"] - 1) < 0.10
        assert abs(got.max_width_m / t["max_width_m"] - 1) < 0.15
        assert abs(got.inclination_deg - t["inclination_deg"]) < 10
        assert abs((got.azimuth_deg - t["azimuth_deg"] + 180) % 360 - 180) < 5
        assert abs(got.insertion_height_m - t["insertion_height_m"]) < 0.01
    assert len(big) >= 2 and np.median(area_errors) < 0.05 and max(area_errors) < 0.12
    # Every input point gets an organ; the 1 % outliers are mostly left unassigned.
    assert len(result.organ) == len(pts)
    outliers = truth_organ == organs.UNASSIGNED
    assert np.mean(result.organ[outliers] == organs.UNASSIGNED) > 0.8


@pytest.mark.parametrize("seed,day", [(34, 7), (25, 11)])
def test_the_youngest_leaf_at_the_stem_top_is_found(seed, day):
    """A youngest leaf of 8-16 mm shares the stem's top slices; the emerging-leaf test finds it
    from the points it lifts out of the stem's surface noise (both days were one leaf short
    before, BENCHMARKS.md), and the leaf found is that leaf."""
    pts, _, truth_organ, truth = day_cloud(seed, day)
    result = measure_plant(pts, TraitsConfig())
    assert result.traits.leaf_count == truth["leaf_count"]
    youngest = truth["leaves"][-1]
    assert youngest["length_m"] < 0.02
    on_leaf = truth_organ == youngest["id"]
    ids, counts = np.unique(result.organ[on_leaf], return_counts=True)
    leaf_ids = ids >= organs.FIRST_LEAF
    found = result.organ == ids[leaf_ids][np.argmax(counts[leaf_ids])]
    assert np.count_nonzero(found & on_leaf) >= 0.8 * np.count_nonzero(found)


@pytest.mark.parametrize("seed", [14, 15])
def test_a_noisy_stem_top_is_no_leaf(seed):
    """On a young plant the 1 mm noise is as large as the point spacing: the stem's top lifts
    pieces of points two point scales off its surface (BENCHMARKS.md: an emerging-leaf test of two
    scales counted one leaf too many on these days), but not three sigmas of its noise."""
    pts, _, _, truth = day_cloud(seed, 0)
    assert measure_plant(pts, TraitsConfig()).traits.leaf_count == truth["leaf_count"]


@pytest.mark.parametrize("cut", ["base", "edge"])
def test_a_leaf_cut_in_two_is_joined_again(cut):
    """The pieces a trained cloud's slices make of one leaf (BENCHMARKS.md: a base that hugs the
    stem for a slice, a young blade's two edges), cut here from a correct segmentation, are one leaf
    again and the leaves keep their numbers; the other leaves are left alone."""
    from growsplat.traits.segment import SegmentConfig, _join_split_leaves

    pts, _, _, truth = day_cloud(24, 8)
    result = measure_plant(pts, TraitsConfig())
    seg, samples, config = result.segmentation, result.samples, SegmentConfig()
    assert result.traits.leaf_count == truth["leaf_count"]
    sizes = {i: np.count_nonzero(seg.organ == i) for i in seg.leaf_ids}
    if cut == "base":  # the 15 points of the largest leaf nearest the stem
        leaf = max(sizes, key=sizes.get)
        on = np.flatnonzero(seg.organ == leaf)
        piece = on[np.argsort(seg.geodesic[on])[:15]]
    else:  # the smallest leaf's left edge: its outer half left of its direction from the stem
        leaf = min(sizes, key=sizes.get)
        on = np.flatnonzero(seg.organ == leaf)
        out = samples[on].mean(axis=0) - seg.cluster_centroid[seg.leaf_attachment[leaf]]
        side = (samples[on] - samples[on].mean(axis=0)) @ (np.array([-out[1], out[0], 0.0]) / np.hypot(*out[:2]))
        piece = on[side > 0.5 * side.max()]
    cut_organ = seg.organ.copy()
    extra = int(seg.organ.max()) + 1
    cut_organ[piece] = extra
    clusters = dict(seg.leaf_clusters) | {extra: []}
    attachment = dict(seg.leaf_attachment) | {extra: seg.leaf_attachment[leaf]}
    graph = neighbour_graph(samples, config.k, config.edge_factor, config.max_edge_factor * seg.scale)
    organ, clusters, attachment = _join_split_leaves(samples, cut_organ, graph, seg.geodesic, seg.axis,
                                                     clusters, attachment, seg.slice_width, config)
    np.testing.assert_array_equal(organ, seg.organ)
    assert sorted(clusters) == sorted(attachment) == seg.leaf_ids
    assert attachment == seg.leaf_attachment


def test_a_young_leaf_inside_an_older_leafs_slices_is_its_own_leaf():
    # Seed 8 day 14's youngest leaf (24 mm) leaves the stem's top 133 deg round it from leaf 7,
    # inserted 15 mm lower, and its points fell into leaf 7's slices (46 of 47 before
    # segment._far_side_near_top).
    pts, _, truth_organ, truth = day_cloud(8, 14)
    result = measure_plant(pts, TraitsConfig())
    assert result.traits.leaf_count == truth["leaf_count"] == 8
    youngest = truth_organ == 8
    ids, counts = np.unique(result.organ[youngest], return_counts=True)
    own = int(ids[np.argmax(counts)])
    assert own not in (organs.STEM, organs.UNASSIGNED)
    assert counts.max() > 0.5 * youngest.sum()
    assert np.count_nonzero(result.organ == own) < 3 * youngest.sum()


@pytest.mark.parametrize("seed,day", [(26, 8), (28, 4)])
def test_a_leaf_fragment_at_the_base_leaves_the_stem_diameter_alone(seed, day):
    """A short piece lying on the ground beside the stem's foot (seen on real maize plant04
    2023-02-15) falls into the stem's lowest slices; the base ring is measured without it (it made
    these days' base 2.2x and 2.8x too wide before)."""
    pts, _, _, truth = day_cloud(seed, day)
    rng = np.random.default_rng(seed)
    diameter = truth["stem"]["base_diameter_m"]
    t = rng.random(40)
    fragment = np.c_[diameter / 2 + 0.02 * t, rng.uniform(-0.003, 0.003, 40), 0.004 * t] + rng.normal(0, 5e-4, (40, 3))
    traits = measure_plant(np.r_[pts, fragment], TraitsConfig()).traits
    # Measured: within 5 % (without the piece: within 3 %).
    assert abs(traits.stem.base_diameter_m / diameter - 1) < 0.1
    assert traits.leaf_count == truth["leaf_count"]


@pytest.mark.parametrize("offset_m", [-0.03, 0.02])
def test_heights_are_from_the_stems_foot_when_the_frames_origin_misses_it(offset_m):
    """A frame whose origin lies centimetres off the stem's foot along the axis (real maize
    corn_plant01 2023-02-23's fit: 7.5 cm above it) measures from the foot: the height and each
    leaf's insertion as in the true frame (measured there: -0.26 % and within 1 cm)."""
    pts, _, _, truth = day_cloud(22, 11)
    result = measure_plant(pts + [0.0, 0.0, offset_m], TraitsConfig())
    assert result.foot_z_m == pytest.approx(offset_m, abs=0.003)
    assert abs(result.traits.plant_height_m / truth["plant_height_m"] - 1) < 0.01
    got = sorted(leaf.insertion_height_m for leaf in result.traits.leaves)
    want = sorted(leaf["insertion_height_m"] for leaf in truth["leaves"])
    assert len(got) == len(want) and np.max(np.abs(np.subtract(got, want))) < 0.01


def test_traits_are_invariant_to_the_point_order():
    pts, _, _, _ = day_cloud(23, 6, 8000)
    order = np.random.default_rng(0).permutation(len(pts))
    a = measure_plant(pts).traits.to_json()
    b = measure_plant(pts[order]).traits.to_json()
    assert a["leaf_count"] == b["leaf_count"]
    assert abs(a["total_leaf_area_m2"] / b["total_leaf_area_m2"] - 1) < 0.02


def test_real_maize_against_the_hand_measurements(shared_data):
    from growsplat.commands.traits import plant_frame_of
    from growsplat.cloud import Cloud
    from growsplat.geometry import invert_transform, transform_points

    data = np.loadtxt(shared_data / "corn_plant01" / "2023-02-28_organs.xyzl")
    T = plant_frame_of(Cloud(data[:, :3]), (0.0, 0.0, 1.0))
    traits = measure_plant(transform_points(invert_transform(T), data[:, :3])).traits
    hand_cm2 = {1: 54.85, 2: 123.25, 3: 146.2, 4: 83.77, 5: 16.43}  # means of the three repeats
    total = sum(hand_cm2.values())
    # Measured: 415.6 cm^2 (-2.1 %); the target is 15 %. Leaf 5 (16 cm^2, rolled in the whorl
    # against leaf 4's base) is found by its tip above leaf 4's insertion (3.5 cm^2 of it).
    assert abs(1e4 * traits.total_leaf_area_m2 / total - 1) < 0.15
    assert traits.leaf_count == 5
    # The whorl leaf is the highest and, as by hand, the smallest.
    assert traits.leaves[-1].area_m2 == min(leaf.area_m2 for leaf in traits.leaves)
    areas = sorted(1e4 * leaf.area_m2 for leaf in traits.leaves)[-3:]
    for got, hand in zip(areas, sorted(hand_cm2.values())[-3:]):
        assert abs(got / hand - 1) < 0.2


@pytest.mark.parametrize("name", ["corn_plant01/2023-02-15", "corn_plant01/2023-02-23", "corn_plants_04_12/plant04_2023-02-15",
                                  "corn_plants_04_12/plant04_2023-02-23", "corn_plants_04_12/plant12_2023-02-15",
                                  "corn_plants_04_12/plant12_2023-02-23"])
def test_every_real_maize_capture_has_a_stem_and_leaves(shared_data, name):
    """shared/'s other maize captures, without labels: each is a plant (stem and leaves) with a
    stem as wide as a maize seedling's, and its height is the file's own vertical extent (these
    captures stand upright in z, the lowest point a stem's foot or a leaf tip beside it):
    measured within 2.5 %. Refused before: the young plant04 and plant12 of 2023-02-15 (a leaf
    piece at the foot widened the stem to 77 mm; a stem fit on a leaf put the base 5 cm up), and
    with the hint's own stem pass the 2023-02-23 plant measured 28 % short from a base fitted 7.5 cm
    above the stem's foot."""
    from growsplat.cloud import Cloud
    from growsplat.commands.traits import plant_frame_of
    from growsplat.geometry import invert_transform, transform_points

    points = np.loadtxt(shared_data / f"{name}.xyzrgb")[:, :3]
    T = plant_frame_of(Cloud(points), (0.0, 0.0, 1.0))
    traits = measure_plant(transform_points(invert_transform(T), points)).traits
    assert traits.leaf_count >= 2
    # Measured 3.8 mm (plant01 2023-02-15, 1.4 mm sampling) to 17.5 mm.
    assert 0.003 < traits.stem.base_diameter_m < 0.025
    extent = np.ptp(points[:, 2])
    assert abs(traits.plant_height_m / extent - 1) < 0.05


def test_traits_cli_writes_json_and_labels_in_input_order(tmp_path, capsys):
    pts, colors, truth_organ, truth = day_cloud(24, 8, 8000)
    path = tmp_path / "plant.xyz"
    np.savetxt(path, np.c_[pts, np.round(colors * 255)])
    assert main(["traits", str(path), "--device", "cpu", "--json", str(tmp_path / "t.json"),
                 "--labels", str(tmp_path / "organs.ply")]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out == json.loads((tmp_path / "t.json").read_text())
    for key in ("plant_height_m", "leaf_count", "total_leaf_area_m2", "convex_hull_volume_m3", "projected_area_m2",
                "stem", "internode_lengths_m", "leaves", "plant_frame"):
        assert key in out
    assert out["leaf_count"] in (truth["leaf_count"] - 1, truth["leaf_count"])
    cloud, organ = read_labelled_cloud_ply(tmp_path / "organs.ply")
    np.testing.assert_allclose(cloud.points, pts, atol=1e-6)
    assert set(np.unique(organ)) <= {organs.UNASSIGNED, organs.STEM, *range(1, out["leaf_count"] + 1)}
    assert best_iou(organ, truth_organ, organs.STEM) > 0.6
    # The same cloud in millimetres: refused without --unit, the same traits (in metres) with it.
    mm = tmp_path / "plant_mm.xyz"
    np.savetxt(mm, pts * 1000)
    assert main(["traits", str(mm), "--device", "cpu"]) == 1
    assert "--unit mm" in capsys.readouterr().err
    assert main(["traits", str(mm), "--unit", "mm", "--device", "cpu"]) == 0
    out_mm = json.loads(capsys.readouterr().out)
    assert out_mm["leaf_count"] == out["leaf_count"]
    assert abs(out_mm["total_leaf_area_m2"] / out["total_leaf_area_m2"] - 1) < 0.02


@pytest.mark.parametrize("what", ["empty", "nan", "few", "leaf", "blob"])
def test_traits_cli_bad_input_is_a_clear_error(tmp_path, capsys, what):
    pts, _, truth_organ, _ = day_cloud(24, 8, 8000)
    rng = np.random.default_rng(0)
    content = {
        "empty": np.zeros((0, 3)),
        "nan": np.full((100, 3), np.nan),
        "few": pts[:10],
        "leaf": pts[truth_organ == 2],  # a leaf alone: no stem rises from its lowest points
        "blob": 0.05 * rng.normal(size=(4000, 3)),
    }[what]
    path = tmp_path / f"{what}.xyz"
    np.savetxt(path, content)
    labels = tmp_path / "labels.ply"
    code = main(["traits", str(path), "--device", "cpu", "--labels", str(labels)])
    err = capsys.readouterr().err
    assert code == (2 if what in ("leaf", "blob") else 1)
    assert str(path) in err and "Traceback" not in err
    assert not labels.exists()  # nothing half-written
    if what not in ("leaf", "blob"):
        with pytest.raises(EmptyCloudError):
            measure_plant(content)
