"""Annotated left images for a person to check: what the pipeline saw (perception/debug_image) and the
evaluator's grasp order with the planned grasp poses (perception/grasp_order_image)."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from grasp_fce_perception.pipeline import PipelineResult

_COLOURS = [(255, 64, 64), (64, 160, 255), (255, 200, 0), (200, 64, 255), (0, 220, 120), (255, 128, 0),
            (0, 200, 220), (240, 80, 160)]


def annotate(left_rgb: np.ndarray, result: PipelineResult) -> np.ndarray:
    """Contours (colour per cluster), stalk segment A-B (A dot), berry centres, ids; rejected regions grey;
    an orange arrow from each cluster seen lying on another to that one (pile_order: the upper goes first)."""
    out = left_rgb.copy()
    thick = max(1, round(out.shape[1] / 640))
    for rej in result.rejected:
        cv2.polylines(out, [rej.region.contour.reshape(-1, 1, 2)], True, (160, 160, 160), thick)
        x, y = int(rej.region.x), int(rej.region.y)
        cv2.putText(out, rej.reason, (x, max(y - 4, 10)), cv2.FONT_HERSHEY_SIMPLEX, 0.4 * thick, (200, 200, 200), 1,
                    cv2.LINE_AA)
    for o in result.observations:
        col = _COLOURS[(o.id - 1) % len(_COLOURS)]
        cv2.polylines(out, [o.contour.reshape(-1, 1, 2)], True, col, thick)
        a = tuple(int(v) for v in np.round(o.stalk_a_px))
        b = tuple(int(v) for v in np.round(o.stalk_b_px))
        cv2.line(out, a, b, (255, 0, 255), thick + 1, cv2.LINE_AA)
        cv2.circle(out, a, 3 * thick, (255, 0, 255), -1)
        cv2.circle(out, b, 3 * thick, (255, 255, 255), 1)
        for c in o.berry_centres_px:
            cv2.circle(out, (round(c[0]), round(c[1])), thick, (255, 255, 0), -1)
        u, v = (round(x) for x in o.centroid_px)
        label = f"#{o.id} c{o.category}{' node' if o.has_node else ''}"
        cv2.putText(out, label, (u - 20, v), cv2.FONT_HERSHEY_SIMPLEX, 0.5 * thick, (0, 0, 0), thick + 2, cv2.LINE_AA)
        cv2.putText(out, label, (u - 20, v), cv2.FONT_HERSHEY_SIMPLEX, 0.5 * thick, col, thick, cv2.LINE_AA)
    centre = {o.id: tuple(round(x) for x in o.centroid_px) for o in result.observations}
    for o in result.observations:
        for upper in o.lying_on_it:
            if upper in centre:
                cv2.arrowedLine(out, centre[upper], centre[o.id], (255, 140, 0), thick + 1, cv2.LINE_AA, tipLength=0.08)
    return out


@dataclass(frozen=True)
class RankedTarget:
    """One ranked target as the evaluator published it, placed in the left image."""

    priority: int
    score: float
    grade: int
    grasp_px: tuple[float, float]      # the grasp point projected into the left image
    jaw_px: tuple[float, float]        # unit direction of the closing jaws in the image (from the grasp yaw)


def annotate_order(image_rgb: np.ndarray, targets: list[RankedTarget]) -> np.ndarray:
    """The grasp order on the image: '#rank score gGrade' at each grasp point and the planned jaw line.

    Rank 1 is drawn green and largest, the rest yellow; the jaw line shows where the fingers close
    (across the stalk at the planned yaw), so a person sees at once which cluster goes first and how.
    """
    out = image_rgb.copy()
    thick = max(1, round(out.shape[1] / 640))
    half = 14 * thick
    for t in sorted(targets, key=lambda t: -t.priority):      # rank 1 drawn last, on top
        col = (0, 230, 0) if t.priority == 1 else (255, 210, 0)
        u, v = t.grasp_px
        du, dv = t.jaw_px
        p0 = (round(u - du * half), round(v - dv * half))
        p1 = (round(u + du * half), round(v + dv * half))
        cv2.line(out, p0, p1, (0, 0, 0), 3 * thick + 2, cv2.LINE_AA)
        cv2.line(out, p0, p1, col, 3 * thick, cv2.LINE_AA)
        cv2.circle(out, (round(u), round(v)), 2 * thick, (255, 255, 255), -1)
        label = f"#{t.priority} {t.score:.2f} g{t.grade}"
        scale = (0.8 if t.priority == 1 else 0.6) * thick
        org = (round(u + half * 0.6), round(v - half * 0.6))
        cv2.putText(out, label, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), thick + 3, cv2.LINE_AA)
        cv2.putText(out, label, org, cv2.FONT_HERSHEY_SIMPLEX, scale, col, thick + 1, cv2.LINE_AA)
    return out
