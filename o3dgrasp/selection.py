"""Gripper selection (paper 4.1): the gripper whose contact fits the part best.

A gripper's score is the largest w_og·H_og + w_ow·H_ow over every candidate pixel and
angle of every kept view, on the un-normalised fractions: H_og says how much of the
gripper's contact surface lies on the part, H_ow how much of the part it covers.
"""

from __future__ import annotations

from collections.abc import Sequence

from .fusion import AngleMaps
from .results import GripperResult
from .settings import Weights

__all__ = ["rank_grippers", "selection_score"]


def selection_score(maps: Sequence[AngleMaps], weights: Weights) -> float:
    """max over candidates (pixels and angles) of ``w_og * H_og + w_ow * H_ow``; 0 if none."""
    score = 0.0
    for m in maps:
        for a in range(m.angles):
            can = m.candidates(a)
            if can.any():
                paper = weights.og * m.raw("og", a) + weights.ow * m.raw("ow", a)
                score = max(score, float(paper[can].max()))
    return score


def rank_grippers(results: Sequence[GripperResult]) -> tuple[GripperResult, ...]:
    """Grippers by their selection score, best first; ties keep the input order."""
    order = sorted(range(len(results)), key=lambda i: (-results[i].selection_score, i))
    return tuple(results[i] for i in order)
