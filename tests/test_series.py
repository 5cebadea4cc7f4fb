"""Trait series (growsplat.traits.series): the isotonic fit, the prior flags and the tables."""

from __future__ import annotations

import csv
import itertools

import numpy as np
import pytest

from growsplat.traits.series import decreases, isotonic, leaf_csv_columns, plant_csv_columns, write_traits_tables


def brute_force_isotonic(values: np.ndarray) -> np.ndarray:
    """The least-squares non-decreasing fit by enumeration: it is constant on runs of consecutive
    values, each at the run's mean, so try every split into runs and keep the best monotone one."""
    n, best, best_cost = len(values), None, np.inf
    for cuts in itertools.product([False, True], repeat=n - 1):
        edges = [0, *(i + 1 for i, c in enumerate(cuts) if c), n]
        fit = np.concatenate([np.full(b - a, values[a:b].mean()) for a, b in zip(edges, edges[1:])])
        cost = float(((fit - values) ** 2).sum())
        if np.all(np.diff(fit) >= -1e-12) and cost < best_cost - 1e-12:
            best, best_cost = fit, cost
    return best


@pytest.mark.parametrize("seed", range(40))
def test_isotonic_matches_brute_force(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 8))
    values = np.round(rng.normal(size=n) + 0.3 * np.arange(n), 1)  # rounded: ties happen
    assert np.allclose(isotonic(values), brute_force_isotonic(values), atol=1e-12), values


def test_isotonic_keeps_monotone_series_and_handles_empty():
    assert np.array_equal(isotonic([1.0, 1.0, 2.0, 5.0]), [1.0, 1.0, 2.0, 5.0])
    assert np.allclose(isotonic([3.0, 1.0, 2.0]), [2.0, 2.0, 2.0])
    assert len(isotonic([])) == 0


def test_decreases_flag_values_below_an_earlier_one():
    assert decreases([1.0, 3.0, 2.0, 3.0, 0.5, 4.0]).tolist() == [False, False, True, False, True, False]
    assert decreases([2.0, 2.0, 2.0]).tolist() == [False, False, False]  # equal is no decrease
    assert decreases([]).tolist() == []


def day(height: float, leaves: dict[int, float]) -> dict:
    """A traits.json content with the given height [m] and leaf areas [m^2] by tracked id."""
    rows = [{"id": i, "area_m2": a, "length_m": 10 * a, "max_width_m": a, "inclination_deg": 30.0,
             "azimuth_deg": 10.0 * i, "insertion_height_m": 0.01 * i, "point_count": 100}
            for i, a in leaves.items()]  # fmt: skip
    return {"plant_height_m": height, "leaf_count": len(rows), "total_leaf_area_m2": sum(leaves.values()),
            "convex_hull_volume_m3": 1e-4, "projected_area_m2": 2e-3, "stem": {"length_m": height / 2,
            "base_diameter_m": 0.003}, "internode_lengths_m": [], "leaves": rows, "next_leaf_id": max(leaves) + 1,
            "frame": "W"}  # fmt: skip


def read_csv(path) -> tuple[list[str], list[dict]]:
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        return list(reader.fieldnames), list(reader)


def test_tables_hold_a_row_per_day_and_leaf_and_name_the_broken_priors(tmp_path):
    import cv2

    # Leaf 2 shrinks on the third day and leaf 1 is lost from view there (count and total drop);
    # leaf 3 emerges on the second day.
    days = [("2024-03-01", day(0.05, {1: 4e-4, 2: 1e-4})),
            ("2024-03-02", day(0.06, {1: 5e-4, 2: 2e-4, 3: 1e-5})),
            ("2024-03-04", day(0.07, {2: 1.5e-4, 3: 4e-5}))]  # fmt: skip
    write_traits_tables(tmp_path, days)

    header, plant = read_csv(tmp_path / "traits.csv")
    assert header == plant_csv_columns()
    assert [r["date"] for r in plant] == [d for d, _ in days]
    assert [int(r["leaf_count"]) for r in plant] == [2, 3, 2]
    assert float(plant[1]["total_leaf_area_m2"]) == days[1][1]["total_leaf_area_m2"]  # full precision
    assert [r["prior_violations"] for r in plant] == ["", "", "leaf_count;total_leaf_area_m2"]
    assert np.allclose([float(r["leaf_count_monotone"]) for r in plant], [2.0, 2.5, 2.5])

    header, leaves = read_csv(tmp_path / "leaves.csv")
    assert header == leaf_csv_columns()
    assert [(r["date"], int(r["leaf_id"])) for r in leaves] == [
        ("2024-03-01", 1), ("2024-03-01", 2), ("2024-03-02", 1), ("2024-03-02", 2), ("2024-03-02", 3),
        ("2024-03-04", 2), ("2024-03-04", 3)]  # fmt: skip
    flagged = {(r["date"], int(r["leaf_id"])): r["prior_violations"] for r in leaves if r["prior_violations"]}
    assert flagged == {("2024-03-04", 2): "area_m2;length_m"}
    leaf2 = [float(r["area_m2_monotone"]) for r in leaves if r["leaf_id"] == "2"]
    assert np.allclose(leaf2, [1e-4, 1.75e-4, 1.75e-4])
    image = cv2.imread(str(tmp_path / "traits.png"))
    assert image is not None and image.shape[0] > 100
