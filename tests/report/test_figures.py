"""Result figures (Table 1, timings, Figs. 9-12, detection failures), the sweep analysis behind
them, and the report's index page with its provenance."""

from __future__ import annotations

import itertools
import json
import math
import subprocess
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import cv2  # noqa: E402
import matplotlib.colors as mcolors  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402
from matplotlib.text import Text  # noqa: E402

from mmdelm.data.cornell import write_rgb  # noqa: E402
from mmdelm.evaluation.sweep_analysis import (  # noqa: E402
    best_point,
    fixed_slice,
    model_order,
    nearest,
    sweep_summary,
)
from mmdelm.features.dataset import PatchSet  # noqa: E402
from mmdelm.io import write_npz  # noqa: E402
from mmdelm.legend import legends  # noqa: E402
from mmdelm.report import index  # noqa: E402
from mmdelm.detection.detector import NO_CANDIDATE, NO_REGION  # noqa: E402
from mmdelm.report.figures import failures, fig9_verdicts, fig10, fig11_12, style, table1, timings  # noqa: E402
from mmdelm.report.figures.fig9_verdicts import plot_verdicts  # noqa: E402
from mmdelm.report.figures.fig10 import plot_fig10  # noqa: E402
from mmdelm.report.figures.fig11_12 import plot_fig11, plot_fig12, slice_tables  # noqa: E402
from mmdelm.report.figures.style import (  # noqa: E402
    model_colour,
    model_label,
    paper_accuracy,
    pow10_label,
    using_legend,
)
from mmdelm.report.figures.table1 import plot_table1  # noqa: E402
from mmdelm.report.figures.timings import plot_timings  # noqa: E402
from mmdelm.report.provenance import Provenance, git_revision  # noqa: E402
from tests.helpers import compose_conf  # noqa: E402

CONFIG = compose_conf()
#: Table 1's models (the config's order) and how the figures show them (the report stage's legend).
MODELS = list(CONFIG["models"])
LEGEND = legends(CONFIG["legend"])


# --------------------------------------------------------------------------------------------
# Fixtures: made-up but plausible tables
# --------------------------------------------------------------------------------------------


def make_sweep(n_hiddens, lams, n_folds=3, models=("mm_delm",), split="image", seed=0, drop=()):
    """Tidy sweep rows; accuracy rises with n_hidden and falls with lambda, plus fold noise."""
    rng = np.random.default_rng(seed)
    rows = []
    for model, nh, lam in itertools.product(models, n_hiddens, lams):
        if (nh, lam) in drop:
            continue
        base = 0.90 - 0.03 * math.exp(-nh / 1500) - 0.004 * abs(math.log10(lam) - 1)
        for fold in range(n_folds):
            rows.append({
                "model": model, "n_hidden": nh, "lambda": float(lam), "lambda_ae": float(lam), "split": split,
                "fold": fold, "accuracy": float(np.clip(base + rng.normal(0, 0.005), 0, 1)),
                "fit_seconds": nh / 1000 + rng.random(), "predict_seconds": nh / 1e5,
            })
    return pd.DataFrame(rows)


def make_results(splits=("image", "object"), n_folds=5, seed=0):
    rng = np.random.default_rng(seed)
    fit = {"rgb": 40.0, "depth": 20.0, "shallow_fusion": 60.0, "mm_delm": 95.0}
    predict = {"rgb": 0.5, "depth": 0.2, "shallow_fusion": 0.6, "mm_delm": 0.004}
    results = {}
    for k, split in enumerate(splits):
        results[split] = {}
        for model in MODELS:
            folds = LEGEND[model].paper_accuracy - 1.0 - 3.0 * k + rng.normal(0, 1.0, n_folds)
            results[split][model] = {
                "accuracy": {"mean": float(folds.mean()), "std": float(folds.std()),
                             "folds": {str(i): float(a) for i, a in enumerate(folds)}},
                "fit_seconds": fit[model] * n_folds, "predict_seconds": predict[model] * n_folds,
                "n_hidden": 4000, "lambda": 1.0,
            }
    return results


@pytest.fixture
def sweep():
    return make_sweep([1000, 2000, 3000], [1.0, 1e2, 1e4, 1e6])


# --------------------------------------------------------------------------------------------
# Checks on written files and drawn figures
# --------------------------------------------------------------------------------------------


def check_written(paths, stem, min_side=300):
    """PNG + SVG at ``stem``; the PNG decodes to a sane size; the SVG's text."""
    png, svg = stem.with_name(stem.name + ".png"), stem.with_name(stem.name + ".svg")
    assert png in paths and svg in paths
    image = cv2.imread(str(png))
    assert image is not None, f"{png} does not decode"
    h, w = image.shape[:2]
    assert min(h, w) >= min_side and max(h, w) <= 6000, (h, w)
    assert image.std() > 5, "blank image"
    text = svg.read_text(encoding="utf-8")
    assert text.lstrip().startswith("<?xml") and "</svg>" in text
    # No temporary files left beside the targets.
    assert not [p for p in stem.parent.iterdir() if p.name.startswith(".")]
    return text


def svg_text(svg: str) -> str:
    """The SVG with XML escapes undone, for matching labels."""
    return svg.replace("&amp;", "&").replace("&lt;", "<").replace("&gt;", ">").replace("&#x27;", "'")


def drawn_texts(fig):
    """(text, window extent) of every non-empty text as it is drawn.

    Recorded during the draw: 3-D axes place their tick labels only then (asking an axis for
    its tick labels afterwards resets them to 2-D positions).
    """
    drawn = []
    original = Text.draw

    def recording_draw(self, renderer):
        original(self, renderer)
        if self.get_visible() and self.get_text().strip():
            drawn.append((self, self.get_window_extent(renderer)))

    Text.draw = recording_draw
    try:
        fig.canvas.draw()
    finally:
        Text.draw = original
    return drawn


def assert_legible_and_no_overlap(fig):
    """Every text >= 9 pt, and no two texts of the figure overlap (tick labels included).

    Only axis-aligned texts are compared: the window extent of an obliquely rotated text (the
    axis labels of a 3-D plot) is its bounding box, far larger than the text itself.
    """
    drawn = drawn_texts(fig)
    assert drawn
    small = [(t.get_text(), t.get_fontsize()) for t, _ in drawn if t.get_fontsize() < 9]
    assert not small, small
    aligned = [(t, box) for t, box in drawn if abs(t.get_rotation() % 90) < 1e-6]
    for (a, ba), (b, bb) in itertools.combinations(aligned, 2):
        overlap_w = min(ba.x1, bb.x1) - max(ba.x0, bb.x0)
        overlap_h = min(ba.y1, bb.y1) - max(ba.y0, bb.y0)
        assert overlap_w <= 1 or overlap_h <= 1, f"texts overlap: {a.get_text()!r} and {b.get_text()!r}"


# --------------------------------------------------------------------------------------------
# sweep_summary and best_point
# --------------------------------------------------------------------------------------------


def test_sweep_summary_hand_computed():
    rows = [
        # (model, n_hidden, lambda, fold, accuracy, fit_seconds)
        ("mm_delm", 500, 1.0, 0, 0.80, 1.0),
        ("mm_delm", 500, 1.0, 1, 0.90, 3.0),
        ("mm_delm", 500, 10.0, 0, 0.70, 2.0),
        ("mm_delm", 500, 10.0, 1, 0.70, 2.0),
        ("mm_delm", 500, 10.0, 2, 0.76, 5.0),
        ("rgb", 500, 1.0, 0, 0.50, 0.5),
    ]
    sweep = pd.DataFrame([
        {"model": m, "n_hidden": n, "lambda": lam, "lambda_ae": lam, "split": "image", "fold": f,
         "accuracy": a, "fit_seconds": t, "predict_seconds": t / 10}
        for m, n, lam, f, a, t in rows
    ])
    out = sweep_summary(sweep)
    assert list(out.columns[:8]) == ["model", "split", "n_hidden", "lambda", "accuracy_mean", "accuracy_std",
                                     "n_folds", "fit_seconds_mean"]
    assert len(out) == 3
    assert list(out["model"]) == ["mm_delm", "mm_delm", "rgb"]  # the models in the order they come
    by_key = out.set_index(["model", "lambda"])
    a = by_key.loc[("mm_delm", 1.0)]
    assert a["accuracy_mean"] == pytest.approx(85.0)
    assert a["accuracy_std"] == pytest.approx(5.0)  # population std of 80, 90
    assert a["n_folds"] == 2 and a["fit_seconds_mean"] == pytest.approx(2.0)
    b = by_key.loc[("mm_delm", 10.0)]
    assert b["accuracy_mean"] == pytest.approx(72.0)
    assert b["accuracy_std"] == pytest.approx(math.sqrt(((2**2) * 2 + 4**2) / 3))
    assert b["n_folds"] == 3 and b["fit_seconds_mean"] == pytest.approx(3.0)
    c = by_key.loc[("rgb", 1.0)]
    assert c["accuracy_mean"] == pytest.approx(50.0) and c["accuracy_std"] == 0.0 and c["n_folds"] == 1


def test_sweep_summary_rejects_percent_and_missing_columns(sweep):
    with pytest.raises(ValueError, match="fraction"):
        sweep_summary(sweep.assign(accuracy=sweep["accuracy"] * 100))
    with pytest.raises(ValueError, match="lacks columns"):
        sweep_summary(sweep.drop(columns="fold"))


def test_best_point_hand_made():
    sweep = pd.DataFrame([
        {"model": "mm_delm", "n_hidden": nh, "lambda": lam, "lambda_ae": lam, "split": "image", "fold": f,
         "accuracy": acc, "fit_seconds": 1.0, "predict_seconds": 0.1}
        for nh, lam, accs in [
            (1000, 1.0, [0.90, 0.92]),  # mean 91
            (2000, 1.0, [0.93, 0.95]),  # mean 94 (best)
            (2000, 1e3, [0.94, 0.93]),  # mean 93.5
            (3000, 1e3, [0.80, 0.82]),
        ]
        for f, acc in enumerate(accs)
    ])
    best = best_point(sweep)
    assert set(best) == {"n_hidden", "lambda", "accuracy_mean", "accuracy_std"}
    assert best["n_hidden"] == 2000 and best["lambda"] == 1.0
    assert best["accuracy_mean"] == pytest.approx(94.0) and best["accuracy_std"] == pytest.approx(1.0)
    assert isinstance(best["n_hidden"], int) and isinstance(best["lambda"], float)


def test_best_point_ties_prefer_smaller_std_then_smaller_model():
    sweep = pd.DataFrame([
        {"model": "mm_delm", "n_hidden": nh, "lambda": 1.0, "lambda_ae": 1.0, "split": "image", "fold": f,
         "accuracy": acc, "fit_seconds": 1.0, "predict_seconds": 0.1}
        for nh, accs in [(3000, [0.9, 0.9]), (1000, [0.9, 0.9]), (2000, [0.88, 0.92])]
        for f, acc in enumerate(accs)
    ])
    assert best_point(sweep)["n_hidden"] == 1000


def test_model_order_is_the_order_the_models_come_in():
    # the cv stage writes Table 1's models in the config's order: the order is kept, not imposed
    assert model_order(["svm", "mm_delm", "rgb", "svm", "knn", "rgb"]) == ["svm", "mm_delm", "rgb", "knn"]
    assert model_order(reversed(MODELS)) == MODELS[::-1]


def test_nearest_log_and_linear_distance():
    assert nearest([1.0, 1e2, 1e4], 3e3, log=True) == 1e4  # log10: 3.48 is nearer 4 than 2
    assert nearest([1.0, 1e2, 1e4], 3e3, log=False) == 1e2  # linear: 2900 < 7000
    assert nearest([1000, 2000, 3000], 2400, log=False) == 2000
    assert nearest([2000, 1000], 1500, log=False) == 1000  # a tie goes to the smaller value


def test_fixed_slice_exact_and_nearest(sweep):
    summary = sweep_summary(sweep)
    rows, lam = fixed_slice(summary, "lambda", 1e2)
    assert lam == 1e2 and set(rows["lambda"]) == {1e2} and sorted(rows["n_hidden"]) == [1000, 2000, 3000]
    rows, lam = fixed_slice(summary, "lambda", 3e3)
    assert lam == 1e4 and set(rows["lambda"]) == {1e4}
    rows, nh = fixed_slice(summary, "n_hidden", 2400)
    assert nh == 2000 and set(rows["n_hidden"]) == {2000} and len(rows) == 4
    with pytest.raises(ValueError, match="fixed must be"):
        fixed_slice(summary, "fold", 0)


def test_evaluation_does_not_import_the_report():
    # data -> features -> models -> evaluation -> report: the analysis must load without drawing code.
    code = ("import sys, mmdelm.evaluation.sweep_analysis; "
            "print(sorted(m for m in sys.modules if m.startswith(('mmdelm.report', 'matplotlib'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


# --------------------------------------------------------------------------------------------
# Table 1 and timings
# --------------------------------------------------------------------------------------------


def test_plot_table1(tmp_path):
    results = make_results()
    stem = tmp_path / "table1"
    with using_legend(LEGEND):
        paths = plot_table1(results, stem)
        fig = table1.figure_table1(results)
    svg = svg_text(check_written(paths, stem))
    assert "accuracy (%)" in svg and "not 0" in svg  # zoomed axis, and it says so
    for model in MODELS:
        assert LEGEND[model].label.split()[0] in svg
        assert f"{LEGEND[model].paper_accuracy:.2f}" in svg  # the paper's value labelled on its bar
        assert f"{results['image'][model]['accuracy']['mean']:.2f}" in svg
    assert "image-wise" in svg and "object-wise" in svg and "paper" in svg
    assert_legible_and_no_overlap(fig)
    assert fig.axes[0].get_ylim()[0] > 50


def test_plot_table1_single_split_and_low_values_start_at_zero(tmp_path):
    results = make_results(splits=("image",))
    for row in results["image"].values():
        row["accuracy"]["mean"] = 40.0
    paths = plot_table1(results, tmp_path / "t1")
    svg = svg_text(check_written(paths, tmp_path / "t1"))
    assert "object-wise" not in svg and "not 0" not in svg
    assert table1.figure_table1(results).axes[0].get_ylim()[0] == 0


def test_plot_timings(tmp_path):
    results = make_results()
    stem = tmp_path / "timings"
    svg = svg_text(check_written(plot_timings(results, stem), stem))
    assert "training time per fold (s)" in svg and "prediction time per fold (s)" in svg
    fig = timings.figure_timings(results)
    train_ax, predict_ax = fig.axes[:2]
    assert train_ax.get_yscale() == "linear"  # 20..95 s: narrow range
    assert predict_ax.get_yscale() == "log"  # 4 ms..0.6 s: wide range
    assert "95.0 s" in svg and "475" not in svg  # per fold (475 s total / 5 folds)
    assert_legible_and_no_overlap(fig)


def test_model_colours_and_labels_come_from_the_legend():
    legend_colours = {entry.colour for entry in LEGEND.values()}
    with using_legend(LEGEND):
        for name, entry in LEGEND.items():
            assert model_colour(name) == entry.colour and model_label(name) == entry.label
            assert paper_accuracy(name) == entry.paper_accuracy
        # An unknown model keeps its name as label and gets a stable colour no legend model has.
        assert model_label("something_else") == "something_else" and paper_accuracy("something_else") is None
        assert model_colour("something_else") == model_colour("something_else") in style.EXTRA_COLOURS
    assert len(legend_colours) == len(LEGEND)
    assert not set(style.EXTRA_COLOURS) & legend_colours


def test_outside_a_legend_a_model_is_labelled_by_its_name():
    results = make_results(splits=("image",))
    with using_legend(LEGEND):
        assert model_label("mm_delm") == LEGEND["mm_delm"].label
    # the legend is in force inside the block only
    assert [model_label(m) for m in MODELS] == MODELS and {paper_accuracy(m) for m in MODELS} == {None}
    assert all(model_colour(m) in style.EXTRA_COLOURS for m in MODELS)
    ax = table1.figure_table1(results).axes[0]
    assert [t.get_text() for t in ax.get_xticklabels()] == MODELS
    assert len(ax.patches) == len(MODELS)  # no paper bars: no paper accuracies known


def test_table1_bars_and_tick_labels_in_legend_colours():
    results = make_results(splits=("image",))
    results["image"]["svm"] = dict(results["image"]["rgb"])  # a model the legend does not know
    with using_legend(LEGEND):
        ax = table1.figure_table1(results).axes[0]
        models = MODELS + ["svm"]
        colours = [model_colour(m).lower() for m in models]
    ours = ax.patches[:len(models)]  # our bars first (Table 1's order, the unknown model last)
    assert [mcolors.to_hex(bar.get_facecolor()) for bar in ours] == colours
    assert colours[:-1] == [LEGEND[m].colour.lower() for m in MODELS]
    assert [mcolors.to_hex(t.get_color()) for t in ax.get_xticklabels()] == colours
    labels = [t.get_text().replace("\n", " ") for t in ax.get_xticklabels()]
    assert labels == [LEGEND[m].label for m in MODELS] + ["svm"]
    # The paper's bars: one per legend model with a paper accuracy, none for "svm".
    assert len(ax.patches) == len(models) + sum(LEGEND[m].paper_accuracy is not None for m in MODELS)


# --------------------------------------------------------------------------------------------
# Fig. 10
# --------------------------------------------------------------------------------------------


def test_plot_fig10(tmp_path, sweep):
    paths = plot_fig10(sweep, tmp_path / "fig10_surface", tmp_path / "fig10_heatmap")
    assert len(paths) == 4
    surface = svg_text(check_written(paths, tmp_path / "fig10_surface"))
    heatmap = svg_text(check_written(paths, tmp_path / "fig10_heatmap"))
    for svg in (surface, heatmap):
        assert "number of hidden nodes" in svg and "mean test accuracy (%)" in svg and "Fig. 10" in svg
    assert "accuracy (%)" in surface
    # Every cell's value is written in the heatmap.
    summary = sweep_summary(sweep)
    for value in summary["accuracy_mean"]:
        assert f"{value:.1f}" in heatmap


def test_fig10_full_paper_grid_ticks_do_not_collide():
    sweep = make_sweep([500 * k for k in range(1, 11)], [10.0**k for k in range(11)], n_folds=2)
    for fig in (fig10.figure_fig10_heatmap(sweep), fig10.figure_fig10_surface(sweep)):
        assert_legible_and_no_overlap(fig)
    heat = fig10.figure_fig10_heatmap(sweep).axes[0]
    assert [t.get_text() for t in heat.get_yticklabels()] == [pow10_label(10.0**k) for k in range(11)]
    assert len(heat.get_xticklabels()) == 10


def test_fig10_incomplete_grid(tmp_path):
    drop = {(3000, 1e4), (3000, 1e6), (2000, 1e6)}
    sweep = make_sweep([1000, 2000, 3000], [1.0, 1e2, 1e4, 1e6], drop=drop)
    paths = plot_fig10(sweep, tmp_path / "s", tmp_path / "h")
    heatmap = svg_text(check_written(paths, tmp_path / "h"))
    assert "not computed" in heatmap
    check_written(paths, tmp_path / "s")
    image = fig10.figure_fig10_heatmap(sweep).axes[0].images[0].get_array()
    assert np.ma.getmaskarray(image).sum() == len(drop)


@pytest.mark.parametrize("shape", ["row", "column", "point"])
def test_fig10_degenerate_grids(tmp_path, shape):
    nhs, lams = {"row": ([1000, 2000, 3000], [1.0]), "column": ([2000], [1.0, 1e2, 1e4]),
                 "point": ([2000], [1e2])}[shape]
    sweep = make_sweep(nhs, lams)
    paths = plot_fig10(sweep, tmp_path / "s", tmp_path / "h")
    check_written(paths, tmp_path / "s", min_side=200)
    check_written(paths, tmp_path / "h", min_side=200)


def test_fig10_picks_mm_delm_and_image_split():
    sweep = pd.concat([make_sweep([1000, 2000], [1.0, 10.0], models=("rgb", "mm_delm")),
                       make_sweep([1000, 2000], [1.0, 10.0], split="object", seed=1)])
    with using_legend(LEGEND):
        title = fig10.figure_fig10_heatmap(sweep).axes[0].get_title()
        rgb_title = fig10.figure_fig10_heatmap(sweep, model="rgb", split="image").axes[0].get_title()
    assert LEGEND["mm_delm"].label in title and "image-wise" in title
    assert LEGEND["rgb"].label in rgb_title
    with pytest.raises(ValueError, match="split"):
        fig10.figure_fig10_heatmap(sweep, split="nope")


# --------------------------------------------------------------------------------------------
# Figs. 11 and 12
# --------------------------------------------------------------------------------------------


def test_plot_fig11(tmp_path, sweep):
    stem = tmp_path / "fig11"
    svg = svg_text(check_written(plot_fig11(sweep, 1e2, stem), stem))
    assert "number of hidden nodes" in svg and "test accuracy (%)" in svg and "best" in svg
    assert "nearest" not in svg
    fig = fig11_12.figure_fig11(sweep, 1e2)
    assert_legible_and_no_overlap(fig)
    ax = fig.axes[0]
    # The plotted means are those of lambda = 100.
    expected = sweep_summary(sweep).query("`lambda` == 100.0").sort_values("n_hidden")["accuracy_mean"]
    line = next(l for l in ax.get_lines() if len(l.get_xdata()) == 3)
    np.testing.assert_allclose(line.get_ydata(), expected.to_numpy())


def test_fig11_nearest_lambda_fallback(tmp_path, sweep):
    # 3e3 is nearest (in log distance) to 1e4 among {1, 1e2, 1e4, 1e6}.
    fig = fig11_12.figure_fig11(sweep, 3e3)
    title = fig.axes[0].get_title()
    assert "nearest" in title and pow10_label(1e4) in title and pow10_label(3e3) in title
    expected = sweep_summary(sweep).query("`lambda` == 1e4").sort_values("n_hidden")["accuracy_mean"]
    line = next(l for l in fig.axes[0].get_lines() if len(l.get_xdata()) == 3)
    np.testing.assert_allclose(line.get_ydata(), expected.to_numpy())
    svg = svg_text(check_written(plot_fig11(sweep, 3e3, tmp_path / "f"), tmp_path / "f"))
    assert "nearest" in svg


def test_plot_fig12(tmp_path, sweep):
    stem = tmp_path / "fig12"
    svg = svg_text(check_written(plot_fig12(sweep, 2000, stem), stem))
    assert "test accuracy (%)" in svg and "log scale" in svg and "best" in svg
    fig = fig11_12.figure_fig12(sweep, 2000)
    ax = fig.axes[0]
    assert ax.get_xscale() == "log"
    assert [t.get_text() for t in ax.get_xticklabels()] == [pow10_label(10.0**k) for k in range(7)]
    assert "nearest" not in ax.get_title()
    fig = fig11_12.figure_fig12(sweep, 2400)
    assert "nearest" in fig.axes[0].get_title() and "2000" in fig.axes[0].get_title()


def test_fig11_fig12_full_grid_ticks_and_several_models():
    sweep = make_sweep([500 * k for k in range(1, 11)], [10.0**k for k in range(11)], n_folds=2,
                       models=("rgb", "mm_delm"))
    with using_legend(LEGEND):
        figures = (fig11_12.figure_fig11(sweep, 1.0), fig11_12.figure_fig12(sweep, 4000))
    for fig in figures:
        assert_legible_and_no_overlap(fig)
        labels = [t.get_text() for t in fig.legends[0].get_texts()]
        assert any("RGB" in s for s in labels) and any("MM-DELM" in s for s in labels)
    assert len(figures[1].axes[0].get_xticklabels()) == 11
    # One line per model, in the model's legend colour.
    lines = [line for line in figures[0].axes[0].get_lines() if line.get_marker() == "o"]
    expected = [LEGEND[m].colour.lower() for m in ("rgb", "mm_delm")]
    assert [mcolors.to_hex(line.get_color()) for line in lines] == expected


def test_fig11_fig12_single_point(tmp_path):
    sweep = make_sweep([2000], [1.0])
    check_written(plot_fig11(sweep, 1.0, tmp_path / "a"), tmp_path / "a", min_side=200)
    check_written(plot_fig12(sweep, 2000, tmp_path / "b"), tmp_path / "b", min_side=200)


def test_slice_tables_hold_every_model_and_split_at_the_fixed_values():
    sweep = pd.concat([make_sweep([1000, 2000], [1.0, 1e2, 1e4], models=("rgb", "mm_delm")),
                       make_sweep([1000, 2000], [1.0, 1e2, 1e4], split="object", seed=1)])
    tables = slice_tables(sweep, 3e3, 2000)  # 3e3 is not in the sweep: its nearest, 1e4
    assert set(tables) == {"fig11_accuracy_vs_n_hidden", "fig12_accuracy_vs_lambda"}
    fig11, fig12 = tables["fig11_accuracy_vs_n_hidden"], tables["fig12_accuracy_vs_lambda"]
    assert set(fig11["lambda"]) == {1e4} and sorted(fig11["n_hidden"].unique()) == [1000, 2000]
    assert set(fig12["n_hidden"]) == {2000} and sorted(fig12["lambda"].unique()) == [1.0, 1e2, 1e4]
    for table in (fig11, fig12):
        assert set(zip(table["model"], table["split"])) == {("rgb", "image"), ("mm_delm", "image"),
                                                            ("mm_delm", "object")}
        np.testing.assert_allclose(table["log10_lambda"], np.log10(table["lambda"]))


# --------------------------------------------------------------------------------------------
# Fig. 9
# --------------------------------------------------------------------------------------------


def synthetic_panel(image_id, rng):
    rgb = np.full((120, 160, 3), 200, np.uint8)
    cv2.rectangle(rgb, (60, 40), (100, 80), (30, 60, 200), -1)
    corners = np.array([
        [[55, 50], [105, 50], [105, 70], [55, 70]],
        [[70, 35], [90, 35], [90, 85], [70, 85]],
        [[40, 40], [60, 40], [60, 60], [40, 60]],
    ], dtype=float)
    truth = np.array([1, 1, 0])
    predicted = {m: truth.copy() for m in MODELS}
    predicted["rgb"][0] = 0  # one wrong
    predicted["depth"][[0, 2]] = [0, 1]  # two wrong
    return {"image_id": image_id, "rgb": rgb, "corners": corners, "truth": truth, "predicted": predicted}


def test_plot_verdicts(tmp_path):
    rng = np.random.default_rng(0)
    panels = [synthetic_panel(100, rng), synthetic_panel(312, rng)]
    stem = tmp_path / "fig9"
    with using_legend(LEGEND):
        svg = svg_text(check_written(plot_verdicts(panels, stem), stem))
        fig = fig9_verdicts.figure_verdicts(panels)
    for model in MODELS:  # column headers (long labels wrap onto two lines)
        assert LEGEND[model].label.split(" (")[0] in svg
    assert "(MM-DELM)" in svg
    assert "Ground truth" in svg and "2/3 correct" in svg and "1/3 correct" in svg and "3/3 correct" in svg
    assert "image 100" in svg and "image 312" in svg and "wrong verdict" in svg
    assert len(fig.axes) == 2 * (1 + len(MODELS))
    assert_legible_and_no_overlap(fig)
    # Wrong verdicts get an X marker at the rectangle's centre (crop coordinates).
    markers = [l for ax in fig.axes for l in ax.get_lines() if l.get_marker() == "X"]
    assert len(markers) == 2 * 3  # rgb: 1, depth: 2, per panel


def test_verdicts_crop_is_around_rectangles():
    x0, y0, x1, y1 = fig9_verdicts.crop_box(np.array([[[300, 200], [340, 200], [340, 230], [300, 230]]], float),
                                       (480, 640, 3))
    assert x0 < 300 and x1 > 340 and y0 < 200 and y1 > 230
    assert x1 - x0 < 200 and y1 - y0 < 200  # cropped, not the whole image
    # Near the border the crop stays inside the image.
    x0, y0, x1, y1 = fig9_verdicts.crop_box(np.array([[[0, 0], [30, 0], [30, 20], [0, 20]]], float), (480, 640, 3))
    assert x0 == 0 and y0 == 0 and x1 <= 640 and y1 <= 480


def test_verdicts_validate_shapes():
    panel = synthetic_panel(1, None)
    panel["predicted"]["rgb"] = np.array([1, 0])
    with pytest.raises(ValueError, match="rgb"):
        fig9_verdicts.figure_verdicts([panel])


def test_verdicts_on_real_image(tmp_path, real_dir):
    from mmdelm.data.cornell import read_rectangles

    rgb = cv2.cvtColor(cv2.imread(str(real_dir / "pcd0100r.png")), cv2.COLOR_BGR2RGB)
    corners = read_rectangles(real_dir / "pcd0100cpos.txt")
    truth = np.ones(len(corners), int)
    predicted = {m: truth.copy() for m in MODELS}
    predicted["rgb"][0] = 0
    panel = {"image_id": 100, "rgb": rgb, "corners": corners, "truth": truth, "predicted": predicted}
    svg = svg_text(check_written(plot_verdicts([panel], tmp_path / "v"), tmp_path / "v"))
    assert f"{len(corners) - 1}/{len(corners)} correct" in svg


# --------------------------------------------------------------------------------------------
# Detection failures by cause
# --------------------------------------------------------------------------------------------


def detection_rows(cases, split="image", oracle=None) -> pd.DataFrame:
    """Rows of the detection stage's per-image table: ``cases`` (reason, covered, hit, score) for
    images 0, 1, ...; the top-1 a rectangle of that image of :func:`tiny_patches` (NaN without a
    grasp); ``oracle`` per image, or None (no rule: the column left empty)."""
    patches = tiny_patches((2,) * len(cases))
    rows = []
    for i, (reason, covered, hit, score) in enumerate(cases):
        corners = patches.corners[2 * i] if not reason else np.full((4, 2), np.nan)
        rows.append({"split": split, "fold": i % 2, "image_id": i, "object_id": i, "hit": hit, "hit_at_5": hit,
                     "covered": covered, "reason": reason, "score": score if not reason else np.nan,
                     "n_candidates": 0 if reason else 10, "seconds": 0.1,
                     "oracle": None if oracle is None else oracle[i],
                     **{f"{a}{k}": corners[k, j] for k in range(4) for j, a in enumerate("xy")}})
    return pd.DataFrame(rows)


def as_written(rows: pd.DataFrame, tmp_path) -> pd.DataFrame:
    """``rows`` as the report reads them back from the CSV (empty reason and oracle: NaN)."""
    rows.to_csv(tmp_path / "detection_images.csv", index=False)
    return pd.read_csv(tmp_path / "detection_images.csv")


#: (reason, covered, hit, score) -> cause: every cause, and the precedence between them.
CAUSE_CASES = [
    ((NO_REGION, False, False, 0.0), "no region"),
    ((NO_REGION, True, False, 0.0), "no region"),  # a reason wins over covered
    ((NO_CANDIDATE, False, False, 0.0), "no candidate"),
    (("", False, False, 0.4), "no matching candidate"),
    (("", False, True, 0.5), "no matching candidate"),  # not covered wins over a hit (inconsistent row)
    (("", True, False, 0.6), "ranked wrong"),
    (("", True, True, 0.7), "hit"),
]


def test_failure_causes_every_cause_in_order_of_precedence(tmp_path):
    images = as_written(detection_rows([case for case, _ in CAUSE_CASES]), tmp_path)
    assert images["oracle"].isna().all() and images["reason"].isna().sum() == 4  # what the CSV gives back
    causes = failures.failure_causes(images)
    assert causes.name == "cause" and causes.index.equals(images.index)
    assert list(causes) == [cause for _, cause in CAUSE_CASES]


def test_failure_causes_carry_the_rule_where_there_is_one(tmp_path):
    oracle = [False, False, False, True, False, True, False]
    images = as_written(detection_rows([case for case, _ in CAUSE_CASES], oracle=oracle), tmp_path)
    assert list(failures.failure_causes(images)) == [
        "no region", "no region", "no candidate",  # no top-1: nothing to judge
        "no matching candidate (graspable)", "no matching candidate (not graspable)",
        "ranked wrong (graspable)", "hit (not graspable)"]


def test_cause_counts_per_split_in_order():
    image = detection_rows([(NO_REGION, False, False, 0.0)] + [("", True, True, 0.5)] * 3
                           + [("", True, False, 0.5)] * 2)
    obj = detection_rows([("", True, False, 0.5), ("", False, False, 0.5)], split="object")
    counts = failures.cause_counts(pd.concat([obj, image], ignore_index=True))
    assert list(counts.columns) == ["object", "image"]
    assert list(counts.index) == ["no region", "no matching candidate", "ranked wrong", "hit"]
    assert counts["image"].tolist() == [1, 0, 2, 3] and counts["object"].tolist() == [0, 1, 1, 0]


def test_failure_examples_spread_over_scores_deterministic_and_at_most_n_per_cause():
    # Images 0-9 ranked wrong with scores 0.0-0.9, 10-11 hits, 12 no region; an object split ignored.
    cases = ([("", True, False, i / 10) for i in range(10)] + [("", True, True, 0.5)] * 2
             + [(NO_REGION, False, False, 0)])
    images = pd.concat([detection_rows(cases), detection_rows([("", False, False, 0.1)], split="object")],
                       ignore_index=True)
    chosen = failures.failure_examples(images, n_per_cause=4)
    assert chosen["cause"].tolist() == ["no region"] + ["ranked wrong"] * 4 + ["hit"] * 2
    assert chosen["image_id"].tolist() == [12, 1, 3, 6, 8, 10, 11]  # the middles of 4 quarters of the scores
    assert (chosen["split"] == "image").all()
    shuffled = images.sample(frac=1.0, random_state=3)
    assert failures.failure_examples(shuffled, 4)["image_id"].tolist() == chosen["image_id"].tolist()
    assert failures.failure_examples(images, 1)["image_id"].tolist() == [12, 5, 11]  # the median


def test_plot_failures_one_row_per_cause_with_the_counts(tmp_path):
    images = as_written(detection_rows([case for case, _ in CAUSE_CASES],
                                       oracle=[False, False, False, True, False, True, False]), tmp_path)
    patches = tiny_patches((2,) * len(CAUSE_CASES))
    panels = index.failure_panels(images, patches, write_images(tmp_path, range(len(CAUSE_CASES))), n_per_cause=2)
    assert [p["cause"] for p in panels] == list(failures.failure_causes(images))
    assert np.isnan(panels[0]["top1"]).all() and len(panels[0]["truths"]) == 1  # no region: its positives alone
    # An object-wise split with a cause the image-wise one lacks: not in the image-wise title.
    obj = detection_rows([("", True, False, 0.5)], split="object", oracle=[False])
    counts = failures.cause_counts(pd.concat([images, obj], ignore_index=True))["image"]
    stem = tmp_path / "failures"
    svg = svg_text(check_written(failures.plot_failures(panels, counts, stem), stem))
    assert "pcd0003, score 0.40" in svg and "(not graspable)" in svg  # a panel's title: its id, score and cause
    fig = failures.figure_failures(panels, counts)
    assert len(fig.axes) == len(panels)
    title = " ".join(fig.get_suptitle().split())
    assert ("of the 7 image-wise test images, by cause: no region 2, no candidate 1, no matching candidate "
            "(graspable) 1, no matching candidate (not graspable) 1, ranked wrong (graspable) 1, "
            "hit (not graspable) 1.") in title and "ranked wrong (not graspable)" not in title
    assert_legible_and_no_overlap(fig)
    with pytest.raises(ValueError, match="no failure panels"):
        failures.figure_failures([], counts)


def test_failures_text_says_each_cause_and_its_count():
    images = pd.concat([detection_rows([("", True, False, 0.5)] * 2 + [(NO_REGION, False, False, 0)]),
                        detection_rows([("", True, True, 0.5)], split="object")], ignore_index=True)
    text = index.failures_text(images)
    for cause in ("no region", "no candidate", "no matching candidate", "ranked wrong", "hit"):
        assert f"**{cause}**" in text
    assert "| cause | image-wise (of 3) | object-wise (of 1) |" in text
    assert "| no region | 1 | 0 |" in text and "| ranked wrong | 2 | 0 |" in text and "| hit | 0 | 1 |" in text
    assert "no candidate |" not in text  # a cause without an image gets no row


# --------------------------------------------------------------------------------------------
# Labels and saving
# --------------------------------------------------------------------------------------------


def test_pow10_label():
    assert pow10_label(1.0) == "$10^{0}$"
    assert pow10_label(1e10) == "$10^{10}$"
    assert pow10_label(1e-3) == "$10^{-3}$"
    assert pow10_label(3e4) == "$3\\times10^{4}$"


def test_stem_with_dot_keeps_its_name(tmp_path, sweep):
    paths = plot_fig11(sweep, 1.0, tmp_path / "fig11.lam")
    assert sorted(p.name for p in paths) == ["fig11.lam.png", "fig11.lam.svg"]


def test_svg_output_is_reproducible(tmp_path, sweep):
    plot_fig12(sweep, 2000, tmp_path / "a")
    plot_fig12(sweep, 2000, tmp_path / "b")
    assert (tmp_path / "a.svg").read_text() == (tmp_path / "b.svg").read_text()


# --------------------------------------------------------------------------------------------
# The report's index page, its Fig. 9 panels and provenance
# --------------------------------------------------------------------------------------------


PROVENANCE = Provenance(source="synthetic", counts={"images": 12}, rectangles=345, revision="abc1234")


def test_index_markdown(sweep):
    results = make_results()
    results["image"]["svm"] = dict(results["image"]["rgb"])
    config = compose_conf()  # the resolved config as plain containers (what the report stage passes)
    with using_legend(legends(config["legend"])):
        text = index.index_markdown(config, results, sweep, PROVENANCE, "figs", regime_text="REGIME PARAGRAPH",
                                    table2_text="# Table 2\nTABLE TWO", failures_text="FAILURES PARAGRAPH",
                                    predict_pictures=["pcd0100r"])
    assert "**synthetic** (345 rectangles; counts {'images': 12})" in text and "`abc1234`" in text
    assert f"model seed {config['common']['random_state']};" in text
    for model in MODELS:
        row = results["object"][model]["accuracy"]
        assert (f"| {LEGEND[model].label} | object | {row['mean']:.2f} +- {row['std']:.2f} | "
                f"{LEGEND[model].paper_accuracy:.2f} |") in text
    svm = results["image"]["svm"]["accuracy"]
    assert f"| svm | image | {svm['mean']:.2f} +- {svm['std']:.2f} |  |" in text  # no paper number
    best = best_point(sweep)
    assert (f"Best mean accuracy {best['accuracy_mean']:.2f} +- {best['accuracy_std']:.2f} % at "
            f"n_h = {best['n_hidden']}") in text
    for name in ("table1", "timings", "fig10_surface", "fig10_heatmap", "fig11", "fig12", "fig9_verdicts",
                 "regime", "detections", "failures", "contact_sheet"):
        assert f"(figs/{name}.png)" in text
    assert "REGIME PARAGRAPH" in text and "TABLE TWO" in text and "# Table 2" not in text
    assert text.index("TABLE TWO") < text.index("(figs/failures.png)") < text.index("FAILURES PARAGRAPH")
    assert "(predict/pcd0100r.png)" in text
    assert f"lambda scope `{config['sweep']['lam_scope']}`" in text
    yaml_block = text.split("```yaml\n")[1].split("```")[0]
    assert [line for line in yaml_block.splitlines() if not line.startswith(" ")] == [
        f"{group}:" for group in index.CONFIG_GROUPS]


def tiny_patches(rectangles_per_image=(2, 5, 3, 4)) -> PatchSet:
    """Rectangles of a few images, each at its own place, with alternating labels."""
    image_id = np.repeat(np.arange(len(rectangles_per_image)), rectangles_per_image).astype(np.int32)
    n = len(image_id)
    offsets = np.arange(n, dtype=np.float32)[:, None, None]
    square = np.array([[100, 100], [140, 100], [140, 120], [100, 120]], np.float32)
    return PatchSet(np.zeros((n, 1728), np.float32), np.zeros((n, 576), np.float32), np.ones((n, 576), bool),
                    (np.arange(n) % 2).astype(np.int8), image_id, image_id, square + 10 * offsets)


def write_images(folder, ids) -> dict:
    """A plain PNG per image id; id -> path."""
    files = {}
    for image_id in ids:
        files[int(image_id)] = folder / f"pcd{int(image_id):04d}r.png"
        write_rgb(files[int(image_id)], np.full((240, 320, 3), 40 * int(image_id) % 256, np.uint8))
    return files


def test_verdict_panels_pick_the_images_with_most_rectangles(tmp_path):
    patches = tiny_patches()
    test = np.flatnonzero(patches.image_id != 0)  # images 1 (5 rectangles), 2 (3) and 3 (4)
    predicted = {m: 1 - patches.label[test] for m in MODELS}
    panels = index.verdict_panels(patches, test, write_images(tmp_path, range(4)), predicted, n_images=2)
    assert [p["image_id"] for p in panels] == [1, 3]
    for panel in panels:
        rows = test[patches.image_id[test] == panel["image_id"]]
        assert panel["rgb"].shape == (240, 320, 3) and panel["rgb"].dtype == np.uint8
        np.testing.assert_array_equal(panel["corners"], patches.corners[rows])
        np.testing.assert_array_equal(panel["truth"], patches.label[rows])
        assert set(panel["predicted"]) == set(MODELS)
        for verdicts in panel["predicted"].values():
            np.testing.assert_array_equal(verdicts, 1 - patches.label[rows])


def cv_models(models) -> np.ndarray:
    """The ``model_params`` entry of the cv stage's predictions (it lists the models, in Table 1's order)."""
    return np.array(json.dumps({m: {"n_hidden": 40, "lam": 1.0} for m in models}))


def test_fold_predictions_reads_every_model_the_cv_stage_lists(tmp_path):
    models = MODELS[::-1]  # its order, not the config's
    arrays = {f"{m}/image/0/predicted": np.full(3, i, np.int8) for i, m in enumerate(MODELS)}
    arrays["rgb/image/1/predicted"] = np.zeros(2, np.int8)
    write_npz(tmp_path / "p.npz", model_params=cv_models(models), **arrays)
    predicted = index.fold_predictions(tmp_path / "p.npz", "image", 0)
    assert list(predicted) == models
    for i, model in enumerate(MODELS):
        np.testing.assert_array_equal(predicted[model], np.full(3, i))
    with pytest.raises(ValueError, match="fold 1 predictions of"):
        index.fold_predictions(tmp_path / "p.npz", "image", 1)


def test_provenance_from_the_download_manifest(tmp_path):
    manifest = tmp_path / "download.json"
    manifest.write_text(json.dumps({"source": "cornell", "counts": {"images": 1035}, "generated": {}}))
    provenance = Provenance.collect(manifest, 8019)
    assert (provenance.source, dict(provenance.counts), provenance.rectangles) == ("cornell", {"images": 1035}, 8019)
    assert provenance.revision == git_revision()


def test_git_revision_in_and_outside_a_checkout(tmp_path, monkeypatch):
    from tests.helpers import ROOT

    monkeypatch.chdir(ROOT)
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                          check=True).stdout.strip()
    assert git_revision() in (head, head + "+dirty")
    monkeypatch.chdir(tmp_path)
    assert git_revision() == "unknown"


def test_report_stage_writes_its_declared_outputs(tmp_path):
    """stages.report on tiny artifacts writes every output dvc.yaml declares for it, and Table 1
    from the per-fold CSV."""
    import yaml
    from hydra import compose, initialize_config_dir

    from mmdelm.evaluation.splits import fold_indices, make_splits, save_splits
    from stages import report as report_stage
    from tests.helpers import ROOT, stage_paths

    with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
        cfg = compose("config", overrides=[f"paths.data={tmp_path}/data", f"paths.metrics={tmp_path}/metrics",
                                           f"paths.reports={tmp_path}/reports", "splits.n_folds=2",
                                           "report.n_verdict_images=2", f"paths.ggcnn_results={tmp_path}/ggcnn.json"])
    patches = tiny_patches((3, 4, 2, 5, 3, 2))
    patches.save(cfg.paths.patches)
    write_images(tmp_path / "data" / "raw", np.unique(patches.image_id))
    splits = make_splits(patches.image_id, patches.object_id, patches.label, 2, 0)
    save_splits(cfg.paths.splits, splits)
    arrays, rows = {}, []
    for model, fold in itertools.product(MODELS, range(2)):
        _, test = fold_indices(splits["image"], fold)
        arrays[f"{model}/image/{fold}/predicted"] = patches.label[test]
        rows.append({"model": model, "n_hidden": 40, "lambda": 1.0, "lambda_ae": 1.0, "split": "image", "fold": fold,
                     "accuracy": 0.8 + 0.05 * fold, "fit_seconds": 2.0, "predict_seconds": 0.01})
    write_npz(cfg.paths.predictions, model_params=cv_models(MODELS), **arrays)
    metrics = tmp_path / "metrics"
    metrics.mkdir()
    pd.DataFrame(rows).to_csv(metrics / "table1_folds.csv", index=False)
    make_sweep([500, 1000], [1.0, 1e2], n_folds=2).to_csv(metrics / "sweep.csv", index=False)
    regime = make_sweep([1000], [1.0, 1e2], n_folds=2)
    regime.assign(model=regime["model"].iloc[0], rectangles=8, train_rectangles=4).to_csv(metrics / "regime.csv",
                                                                                          index=False)
    (metrics / "download.json").write_text(json.dumps({"source": "synthetic", "counts": {"images": 6}}))
    (tmp_path / "ggcnn.json").write_text(json.dumps({"method": "GG-CNN", "epochs": 1, "image": {
        "folds": {"0": {"top1_metric": 40.0}}, "top1_metric": {"mean": 40.0, "std": 0.0}, "top1_graspable": 45.0,
        "hit_at_5": 55.0}}))
    (metrics / "detection.json").write_text(json.dumps(
        {"image": {"acc": 50.0, "std": 0.0, "hit_at_5": 60.0, "candidate_recall": 80.0, "no_grasp": 0}}))
    detections = [{"split": "image", "fold": 0, "image_id": int(i), "object_id": 0, "hit": i % 2 == 0, "score": 0.5,
                   "hit_at_5": i % 2 == 0, "covered": i != 1, "reason": "", "n_candidates": 10, "seconds": 0.1,
                   "oracle": None,
                   **{f"{a}{k}": float(patches.corners[patches.image_id == i][0, k, j])
                      for k in range(4) for j, a in enumerate("xy")}}
                  for i in np.unique(patches.image_id)]
    pd.DataFrame(detections).to_csv(metrics / "detection_images.csv", index=False)
    (tmp_path / "reports").mkdir()
    (tmp_path / "reports" / "table2.md").write_text("# Table 2\n| a |\n")

    report_stage.run(cfg)

    for name in stage_paths(yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]["report"], ("outs",), cfg.paths):
        assert Path(name).exists(), name
    text = (tmp_path / "reports" / "index.md").read_text()
    assert "| RGB | image | 82.50 +- 2.50 |" in text and f"({len(patches)} rectangles;" in text
    assert "| no matching candidate | 1 |" in text and "| ranked wrong | 2 |" in text and "| hit | 3 |" in text
    # the reference detector beside ours; no rule on this data, so no graspable column of ours
    assert "| image-wise | GG-CNN | 40.00 +- 0.00 | 40.0 | 45.00 | 55.00 |" in text
    assert "| image-wise | ours | 50.00 +- 0.00 | |  | 60.00 |" in text
    assert not (metrics / "table1.json").exists()


def test_the_reference_detector_beside_table2_says_which_finds_more_graspable_grasps():
    from mmdelm.report.index import reference_detector_text

    ggcnn = {"method": "GG-CNN (Morrison et al. 2018)", "epochs": 5, "torch": "2.13.0",
             "image": {"folds": {"0": {"top1_metric": 40.0}, "1": {"top1_metric": 44.0}},
                       "top1_metric": {"mean": 42.0, "std": 2.0}, "top1_graspable": 81.5, "hit_at_5": 70.25}}
    ours = {"image": {"acc": 48.05, "std": 2.19, "hit_at_5": 86.1, "candidate_recall": 99.1, "no_grasp": 1,
                      "oracle": 75.92}, "detection_s": 650.0}
    text = reference_detector_text(ggcnn, ours)
    assert "| image-wise | GG-CNN (Morrison et al. 2018) | 42.00 +- 2.00 | 40.0, 44.0 | 81.50 | 70.25 |" in text
    assert "| image-wise | ours | 48.05 +- 2.19 | | 75.92 | 86.10 |" in text
    assert "image-wise: **GG-CNN (Morrison et al. 2018)** finds a graspable top-1 more often" in text
    ours["image"]["oracle"] = 90.0
    assert "image-wise: **ours** finds a graspable top-1 more often by the generator's rule (81.50 against 90.00 %)" \
        in reference_detector_text(ggcnn, ours)
    assert reference_detector_text(None, ours).startswith("No reference detector was run")
