"""Trait series over a plant's days: the tables, the biological priors and the plot.

Priors (the paper's future work): a leaf's area and length do not shrink, and the leaf count and
total leaf area do not drop unless a leaf is lost from view. Beside each raw series the tables give
a smoothed one that respects its prior, the non-decreasing least-squares fit over the days
(isotonic regression, pool-adjacent-violators), and each day on which a raw value fell below an
earlier day's raw value names that trait in ``prior_violations``. Raw values are never altered.
"""

from __future__ import annotations

import csv
import io
import os

import numpy as np

from growsplat.io.atomic import atomic_path

PLANT_COLUMNS = ("plant_height_m", "leaf_count", "total_leaf_area_m2", "convex_hull_volume_m3", "projected_area_m2",
                 "stem_length_m", "stem_base_diameter_m")  # fmt: skip
LEAF_COLUMNS = ("area_m2", "length_m", "max_width_m", "inclination_deg", "azimuth_deg", "insertion_height_m")
# The traits each prior holds for: non-decreasing over days.
PLANT_MONOTONE = ("leaf_count", "total_leaf_area_m2")
LEAF_MONOTONE = ("area_m2", "length_m")


def isotonic(values: np.ndarray) -> np.ndarray:
    """The non-decreasing sequence nearest ``values`` in least squares (pool adjacent violators)."""
    blocks: list[list[float]] = []  # [mean, count]
    for v in np.asarray(values, dtype=np.float64):
        blocks.append([v, 1.0])
        while len(blocks) > 1 and blocks[-2][0] > blocks[-1][0]:
            m, c = blocks.pop()
            blocks[-1] = [(blocks[-1][0] * blocks[-1][1] + m * c) / (blocks[-1][1] + c), blocks[-1][1] + c]
    return np.concatenate([np.full(int(c), m) for m, c in blocks]) if blocks else np.zeros(0)


def decreases(values: np.ndarray) -> np.ndarray:
    """(n,) bool: values below an earlier one (a violation of a non-decreasing prior)."""
    values = np.asarray(values, dtype=np.float64)
    if len(values) == 0:
        return np.zeros(0, dtype=bool)
    running = np.maximum.accumulate(values)
    return np.concatenate([[False], values[1:] < running[:-1]])


def plant_rows(days: list[tuple[str, dict]]) -> list[dict]:
    """traits.csv's rows from (date, traits.json content) per day, in date order."""
    rows = []
    for date, t in days:
        rows.append({"date": date, "plant_height_m": t["plant_height_m"], "leaf_count": t["leaf_count"],
                     "total_leaf_area_m2": t["total_leaf_area_m2"], "convex_hull_volume_m3": t["convex_hull_volume_m3"],
                     "projected_area_m2": t["projected_area_m2"], "stem_length_m": t["stem"]["length_m"],
                     "stem_base_diameter_m": t["stem"]["base_diameter_m"]})  # fmt: skip
    _add_priors(rows, PLANT_MONOTONE)
    return rows


def leaf_rows(days: list[tuple[str, dict]]) -> list[dict]:
    """leaves.csv's rows: one per day and leaf (tracked ids), each leaf's series with its priors."""
    per_leaf: dict[int, list[dict]] = {}
    for date, t in days:
        for leaf in t["leaves"]:
            per_leaf.setdefault(int(leaf["id"]), []).append({"date": date, "leaf_id": int(leaf["id"]),
                                                             **{c: leaf[c] for c in LEAF_COLUMNS}})  # fmt: skip
    rows = []
    for leaf_id in sorted(per_leaf):
        series = per_leaf[leaf_id]
        _add_priors(series, LEAF_MONOTONE)
        rows.extend(series)
    return sorted(rows, key=lambda r: (r["date"], r["leaf_id"]))


def _add_priors(rows: list[dict], monotone: tuple[str, ...]) -> None:
    for row in rows:
        row["prior_violations"] = ""
    for name in monotone:
        values = np.array([float(r[name]) for r in rows])
        smooth, broken = isotonic(values), decreases(values)
        for row, s, b in zip(rows, smooth, broken):
            row[f"{name}_monotone"] = float(s)
            if b:
                row["prior_violations"] = ";".join(filter(None, [row["prior_violations"], name]))


def write_csv(path: str | os.PathLike, rows: list[dict], columns: list[str]) -> None:
    """A CSV with a header of ``columns`` (floats in full precision), written atomically."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns, lineterminator="\n", extrasaction="ignore")
    writer.writeheader()
    writer.writerows(rows)
    with atomic_path(path, suffix=".csv") as tmp:
        tmp.write_text(buffer.getvalue())


def plant_csv_columns() -> list[str]:
    return ["date", *PLANT_COLUMNS, *(f"{c}_monotone" for c in PLANT_MONOTONE), "prior_violations"]


def leaf_csv_columns() -> list[str]:
    return ["date", "leaf_id", *LEAF_COLUMNS, *(f"{c}_monotone" for c in LEAF_MONOTONE), "prior_violations"]


def traits_figure(plant: list[dict], leaves: list[dict]):
    """Height, leaf count, total leaf area and each leaf's area over the days (raw as dots, the
    prior's smoothed series as lines, violations as red crosses); a matplotlib Figure (Agg)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    dates = [r["date"] for r in plant]
    x = {d: i for i, d in enumerate(dates)}
    fig = Figure(figsize=(11, 7.5), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 2).ravel()
    panels = (("plant height", "plant_height_m", "height [cm]", 1e2, False),
              ("leaf count", "leaf_count", "leaves", 1.0, True),
              ("total leaf area", "total_leaf_area_m2", "area [cm$^2$]", 1e4, True))  # fmt: skip
    for ax, (title, key, label, factor, prior) in zip(axes, panels):
        xs = np.arange(len(plant))
        ax.plot(xs, [r[key] * factor for r in plant], "o", color="tab:green", label="measured")
        if prior:
            ax.plot(xs, [r[f"{key}_monotone"] * factor for r in plant], "-", color="tab:green", label="non-decreasing fit")
            bad = [i for i, r in enumerate(plant) if key in r["prior_violations"].split(";")]
            ax.plot(bad, [plant[i][key] * factor for i in bad], "x", color="red", markersize=10, label="decrease")
        ax.set_title(title)
        ax.set_ylabel(label)
        ax.legend(fontsize=8)
    ax = axes[3]
    for leaf_id in sorted({r["leaf_id"] for r in leaves}):
        series = [r for r in leaves if r["leaf_id"] == leaf_id]
        xs = [x[r["date"]] for r in series if r["date"] in x]
        line, = ax.plot(xs, [r["area_m2_monotone"] * 1e4 for r in series if r["date"] in x], "-", label=f"leaf {leaf_id}")
        ax.plot(xs, [r["area_m2"] * 1e4 for r in series if r["date"] in x], "o", color=line.get_color(), markersize=4)
    ax.set_title("area of each leaf")
    ax.set_ylabel("area [cm$^2$]")
    if leaves:
        ax.legend(fontsize=7, ncol=2)
    for ax in axes:
        ax.set_xticks(np.arange(len(dates)), dates, rotation=30, ha="right")
    return fig


def write_traits_tables(out_dir, days: list[tuple[str, dict]], plot: bool = True) -> None:
    """traits.csv, leaves.csv and (``plot``) traits.png in ``out_dir`` from (date, traits.json) per day."""
    from pathlib import Path

    out_dir = Path(out_dir)
    plant, leaves = plant_rows(days), leaf_rows(days)
    write_csv(out_dir / "traits.csv", plant, plant_csv_columns())
    write_csv(out_dir / "leaves.csv", leaves, leaf_csv_columns())
    if plot and plant:
        fig = traits_figure(plant, leaves)
        with atomic_path(out_dir / "traits.png", suffix=".png") as tmp:
            fig.savefig(tmp, format="png")
