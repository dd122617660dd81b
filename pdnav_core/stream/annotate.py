"""Draws what the pipeline saw and decided onto a camera frame: verified boxes with scores, track ids at
the people's feet, and an inset floor map with the tracks (dots, velocity arrows), the robot and its plan."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from pdnav_core.schema import Detections, Plan, Tracks

_GREEN, _YELLOW, _CYAN, _RED, _WHITE = (60, 220, 60), (0, 220, 255), (255, 200, 0), (40, 40, 240), (255, 255, 255)


def map_image(occupancy: np.ndarray) -> np.ndarray:
    """An occupancy grid as a grey uint8 image to show: free light, unknown mid, occupied dark; row 0 is the top
    of the map (the largest y), as images are drawn."""
    return np.flipud(np.where(occupancy == 0, 235, np.where(occupancy < 0, 150, 60)).astype(np.uint8))


def _colour(track_id: int) -> tuple[int, int, int]:
    hue = (track_id * 47) % 180
    bgr = cv2.cvtColor(np.uint8([[[hue, 200, 255]]]), cv2.COLOR_HSV2BGR)[0, 0]
    return int(bgr[0]), int(bgr[1]), int(bgr[2])


@dataclass
class FloorInset:
    """The floor map (an OccupancyGrid) drawn at ``width`` px, with world <-> inset pixel conversion."""

    occupancy: np.ndarray
    resolution: float
    origin: tuple[float, float]
    width: int = 240

    def __post_init__(self) -> None:
        ny, nx = self.occupancy.shape
        self.scale = self.width / nx
        self.height = max(int(round(ny * self.scale)), 1)
        img = cv2.resize(map_image(self.occupancy), (self.width, self.height), interpolation=cv2.INTER_NEAREST)
        self.base = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)

    def px(self, xy: np.ndarray) -> np.ndarray:
        """Inset pixel (u, v) of world points (n, 2): row 0 of the inset is the top (max y) of the map."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        u = (xy[:, 0] - self.origin[0]) / self.resolution * self.scale
        v = self.height - (xy[:, 1] - self.origin[1]) / self.resolution * self.scale
        return np.round(np.column_stack([u, v])).astype(np.int32)

    def draw(self, tracks: Tracks | None, plan: Plan | None, robot_xy: tuple[float, float] | None) -> np.ndarray:
        img = self.base.copy()
        if plan is not None and len(plan.waypoints) >= 2:
            cv2.polylines(img, [self.px(plan.waypoints)], False, _RED, 2, cv2.LINE_AA)
        if plan is not None:
            cv2.drawMarker(img, tuple(self.px(plan.goal)[0]), _RED, cv2.MARKER_CROSS, 10, 2)
        if robot_xy is not None:
            cv2.circle(img, tuple(self.px(np.array(robot_xy))[0]), 5, _CYAN, -1)
        for t in (tracks.tracks if tracks else []):
            p = self.px(np.array([t.x, t.y]))[0]
            q = self.px(np.array([t.x + t.vx, t.y + t.vy]))[0]
            cv2.circle(img, tuple(p), 4, _colour(t.id), -1)
            cv2.arrowedLine(img, tuple(p), tuple(q), _colour(t.id), 1, cv2.LINE_AA, tipLength=0.3)
            cv2.putText(img, str(t.id), (int(p[0]) + 5, int(p[1]) - 4), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (0, 0, 0), 1)
        return img


def annotate(bgr: np.ndarray, dets: Detections | None, tracks: Tracks | None, feet_px: dict[int, tuple[int, int]],
             inset: np.ndarray | None, caption: str) -> np.ndarray:
    """A copy of ``bgr`` with boxes, scores, track ids (at ``feet_px``), the inset (top-right) and a caption."""
    out = bgr.copy()
    for x, y, w, h, score in (dets.boxes if dets is not None else np.zeros((0, 5))):
        x0, y0 = int(round(x - 1)), int(round(y - 1))  # boxes are 1-based (toolbox convention)
        cv2.rectangle(out, (x0, y0), (int(round(x0 + w)), int(round(y0 + h))), _GREEN, 2)
        cv2.putText(out, f"{score:.2f}", (x0, max(y0 - 4, 10)), cv2.FONT_HERSHEY_SIMPLEX, 0.45, _GREEN, 1, cv2.LINE_AA)
    for track_id, (u, v) in feet_px.items():
        cv2.circle(out, (u, v), 4, _colour(track_id), -1)
        cv2.putText(out, f"#{track_id}", (u + 5, v + 14), cv2.FONT_HERSHEY_SIMPLEX, 0.5, _colour(track_id), 2,
                    cv2.LINE_AA)
    if inset is not None:
        h, w = inset.shape[:2]
        h, w = min(h, out.shape[0]), min(w, out.shape[1])
        out[:h, -w:] = inset[:h, :w]
        cv2.rectangle(out, (out.shape[1] - w, 0), (out.shape[1] - 1, h - 1), _WHITE, 1)
    cv2.putText(out, caption, (8, out.shape[0] - 10), cv2.FONT_HERSHEY_SIMPLEX, 0.5, _YELLOW, 1, cv2.LINE_AA)
    return out
