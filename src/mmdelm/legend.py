"""How tables and figures show a model: the ``legend.<name>`` node of its config file.

Each ``conf/models/<name>.yaml`` writes ``legend.<name>: {label, colour, paper_accuracy}`` beside
the model's own node ``models.<name>`` (:mod:`mmdelm.models.spec`), so that relabelling or
recolouring a model reruns only the stages that draw it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

__all__ = ["Legend", "legends"]

#: The keys of a legend entry (``paper_accuracy`` may be null).
KEYS = ("label", "colour", "paper_accuracy")


@dataclass(frozen=True)
class Legend:
    """How tables and figures show a model: ``label``, ``colour`` (hex) and the paper's Table 1
    accuracy (%, real Cornell data, image-wise) or None."""

    label: str
    colour: str
    paper_accuracy: float | None = None


def legends(node: Mapping[str, Any]) -> dict[str, Legend]:
    """The ``legend`` node as :class:`Legend` entries; ValueError naming the key at fault."""
    out = {}
    for name, entry in node.items():
        if not isinstance(entry, Mapping) or set(entry) - set(KEYS) or not {"label", "colour"} <= set(entry):
            raise ValueError(f"legend.{name}: expected label, colour and (optionally) paper_accuracy, got {entry!r}")
        paper = entry.get("paper_accuracy")
        if paper is not None and (isinstance(paper, bool) or not isinstance(paper, (int, float))):
            raise ValueError(f"legend.{name}.paper_accuracy = {paper!r}: expected a number or null")
        out[name] = Legend(str(entry["label"]), str(entry["colour"]), None if paper is None else float(paper))
    return out
