"""Typical detection failures, by cause (issue 18): what is left after detection.

Every test image of the detection stage's per-image table (``metrics/detection_images.csv``) gets
one cause (:func:`failure_causes`); the figure shows a few images of each cause, one row per
cause, drawn as in :mod:`.detections`, and its title gives the count of each cause.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from mmdelm.detection.detector import NO_CANDIDATE, NO_REGION
from mmdelm.report.figures.detections import draw_detection
from mmdelm.report.figures.style import new_figure, save_figure, split_label, wrap

#: Causes of an image with a grasp: no searched candidate matches a labelled positive ...
NO_MATCH = "no matching candidate"
#: ... some candidate does but the top-1 misses ...
RANKED_WRONG = "ranked wrong"
#: ... the top-1 matches one.
HIT = "hit"
#: Every cause, in the order of precedence (and of the figure's rows and the report's table).
CAUSES = (NO_REGION, NO_CANDIDATE, NO_MATCH, RANKED_WRONG, HIT)
#: What the generator's rule says of the top-1, where there is a rule (synthetic data).
GRASPABLE, NOT_GRASPABLE = "graspable", "not graspable"
_CELL_INCHES = 2.4


def failure_causes(images: pd.DataFrame) -> pd.Series:
    """Each image's cause: a str Series on ``images``' index, named ``cause``.

    ``images``: the detection stage's per-image rows, at least ``reason`` (empty or NaN where a
    grasp was found), ``covered`` (some candidate searched matches a labelled positive), ``hit``
    (the top-1 does) and ``oracle`` (the generator's rule on the top-1; NaN without a rule).

    The cause is the first that applies, in this order:

    1. the ``reason`` there is no grasp, as the detection stage writes it (:data:`NO_REGION`: no
       object region; :data:`NO_CANDIDATE`: a region without candidates), whatever ``covered``;
    2. :data:`NO_MATCH`: not ``covered``, the candidates' fault;
    3. :data:`RANKED_WRONG`: covered but the top-1 misses, the ranking's fault;
    4. :data:`HIT`.

    Where ``oracle`` is filled, causes 2-4 also say whether the rule finds the top-1 graspable:
    ``"ranked wrong (graspable)"`` is a miss by the rectangle metric that the rule accepts (the
    labels', not the ranking's, fault), ``"hit (not graspable)"`` a hit the rule refuses.
    """
    # An all-empty column reads back from the CSV as float NaN.
    reason = np.where(images["reason"].isna(), "", images["reason"].astype(str)).astype(str)
    covered, hit = images["covered"].astype(bool).to_numpy(), images["hit"].astype(bool).to_numpy()
    cause = np.select([reason != "", ~covered, ~hit], [reason, NO_MATCH, RANKED_WRONG], HIT).astype(object)
    oracle = images["oracle"]
    judged = (oracle.notna().to_numpy()) & (reason == "")
    rule = np.where(oracle.eq(True).to_numpy(), GRASPABLE, NOT_GRASPABLE)
    cause[judged] = [f"{c} ({r})" for c, r in zip(cause[judged], rule[judged])]
    return pd.Series(cause, index=images.index, name="cause", dtype=str)


def _rank(cause: str) -> tuple[int, str]:
    """Sort key of a cause: its place in :data:`CAUSES` (a reason the list lacks: last), then
    graspable before not graspable."""
    base = cause.split(" (")[0]
    return (CAUSES.index(base) if base in CAUSES else len(CAUSES)), cause


def cause_counts(images: pd.DataFrame) -> pd.DataFrame:
    """Test images per cause (rows, causes without an image left out) and split (columns, in the
    order the table first lists them), from :func:`failure_causes`."""
    counts = pd.crosstab(failure_causes(images), images["split"])
    return counts.reindex(index=sorted(counts.index, key=_rank), columns=list(dict.fromkeys(images["split"])))


def failure_examples(images: pd.DataFrame, n_per_cause: int) -> pd.DataFrame:
    """Up to ``n_per_cause`` rows of each cause among the test images of the first split (all its
    folds), with their ``cause``; by cause (:func:`cause_counts`' order), then score.

    The examples are spread evenly over the cause's scores (its images sorted by score, then
    image id, and the middle one of each of ``n_per_cause`` equal parts taken), so that they show
    the range from the least to the most confident top-1 of that cause, and the choice depends on
    neither the rows' order nor a seed.
    """
    first = images[images["split"] == images["split"].iloc[0]]
    first = first.assign(cause=failure_causes(first)).sort_values(["score", "image_id"], na_position="last")
    chosen = []
    for cause in sorted(first["cause"].unique(), key=_rank):
        rows = first[first["cause"] == cause]
        k = min(n_per_cause, len(rows))
        chosen.append(rows.iloc[[(2 * i + 1) * len(rows) // (2 * k) for i in range(k)]])
    return pd.concat(chosen)


def figure_failures(panels: Sequence[Mapping[str, Any]], counts: pd.Series) -> Figure:
    """One row per cause of its example images. ``panels``: the dicts of
    :func:`mmdelm.report.figures.detections.figure_detections` with a ``cause``, grouped by cause;
    ``counts``: test images per cause of one split, named by the split (a column of
    :func:`cause_counts`)."""
    if not panels:
        raise ValueError("no failure panels to draw")
    rows = [[p for p in panels if p["cause"] == cause] for cause in dict.fromkeys(p["cause"] for p in panels)]
    cols = max(len(row) for row in rows)
    # Constrained layout keeps the three-line titles and the suptitle clear of the images.
    width = _CELL_INCHES * cols
    fig = new_figure(figsize=(width, (_CELL_INCHES + 0.5) * len(rows) + 0.8), layout="constrained")
    for r, row in enumerate(rows):
        for c, panel in enumerate(row):
            ax = fig.add_subplot(len(rows), cols, r * cols + c + 1)
            draw_detection(ax, panel)
            score = "" if np.isnan(panel["score"]) else f", score {panel['score']:.2f}"
            # The rule's verdict on its own line: "no matching candidate (not graspable)" is wider than a cell.
            cause = panel["cause"].replace(" (", "\n(")
            ax.set_title(f"pcd{panel['image_id']:04d}{score}\n{cause}", fontsize=9)
    summary = ", ".join(f"{cause} {n}" for cause, n in counts.items() if n)
    fig.suptitle(wrap(f"Detection outcomes of the {counts.sum()} {split_label(str(counts.name))} test images, by "
                      f"cause: {summary}. Top-1 blue: hit, red: miss; positive rectangles green.", round(12 * width)),
                 fontsize=10)
    return fig


def plot_failures(panels: Sequence[Mapping[str, Any]], counts: pd.Series, stem: Path) -> list[Path]:
    """:func:`figure_failures` written as ``<stem>.png`` and ``<stem>.svg``; the paths."""
    return save_figure(figure_failures(panels, counts), stem)
