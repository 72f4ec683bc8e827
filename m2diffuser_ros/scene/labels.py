"""Point labels of the scan and segment ids of the model input.

Scan labels follow PCL's PointXYZL (a uint32 field named ``label``): 0 scene, 1 target object,
2 placement area. The model input is 4096 scene points followed by 512 task points; each point
carries a one-hot segment feature over NUM_SEGMENTS ids, where the task part is object points
(grasping), placement-area points (placement) or gripper points rendered at the goal pose (goal
reaching, supplied by the caller).
"""

from __future__ import annotations

import numpy as np

from ..tasks import TaskType

LABEL_SCENE = 0
LABEL_OBJECT = 1
LABEL_PLACEMENT = 2
KNOWN_LABELS: tuple[int, ...] = (LABEL_SCENE, LABEL_OBJECT, LABEL_PLACEMENT)
LABEL_NAMES = {LABEL_SCENE: "scene", LABEL_OBJECT: "object", LABEL_PLACEMENT: "placement"}

SEGMENT_SCENE = 0
SEGMENT_OBJECT = 1
SEGMENT_PLACEMENT = 2
SEGMENT_GOAL = 3
NUM_SEGMENTS = 4
SEGMENT_NAMES = {SEGMENT_SCENE: "scene", SEGMENT_OBJECT: "object", SEGMENT_PLACEMENT: "placement", SEGMENT_GOAL: "goal"}
TASK_SEGMENTS: tuple[int, ...] = (SEGMENT_OBJECT, SEGMENT_PLACEMENT, SEGMENT_GOAL)

# Which scan label feeds the task part of the model input (goal points come from the caller).
LABEL_FOR_TASK_SEGMENT = {SEGMENT_OBJECT: LABEL_OBJECT, SEGMENT_PLACEMENT: LABEL_PLACEMENT}
SEGMENT_FOR_TASK_TYPE = {TaskType.GRASP: SEGMENT_OBJECT, TaskType.PLACE: SEGMENT_PLACEMENT, TaskType.GOAL: SEGMENT_GOAL}


def check_task_segment(task_segment: int) -> int:
    """Return ``task_segment`` as int, or raise ValueError unless it is one of TASK_SEGMENTS."""
    if isinstance(task_segment, bool) or int(task_segment) != task_segment or int(task_segment) not in TASK_SEGMENTS:
        names = ", ".join(f"{s} ({SEGMENT_NAMES[s]})" for s in TASK_SEGMENTS)
        raise ValueError(f"task_segment must be one of {names}, got {task_segment!r}")
    return int(task_segment)


def check_labels(labels: np.ndarray, known: tuple[int, ...] = KNOWN_LABELS, field: str = "label") -> None:
    """Raise ValueError naming the unknown values (and how many points carry them)."""
    if labels.size == 0:
        return
    lo, hi = int(labels.min()), int(labels.max())
    contiguous = len(set(known)) == max(known) - min(known) + 1
    if contiguous and min(known) <= lo and hi <= max(known):  # fast path without sorting
        return
    values, counts = np.unique(labels, return_counts=True)
    unknown = ~np.isin(values, np.asarray(known))
    if unknown.any():
        bad = ", ".join(f"{v} ({c} points)" for v, c in zip(values[unknown][:8].tolist(), counts[unknown][:8].tolist()))
        raise ValueError(f"field {field!r} holds values outside the known classes {list(known)}: {bad}")


def class_counts(labels: np.ndarray | None, n_points: int) -> dict[str, int]:
    """Points per known class name; an unlabelled cloud counts entirely as scene."""
    if labels is None:
        return {LABEL_NAMES[LABEL_SCENE]: int(n_points), **{LABEL_NAMES[k]: 0 for k in KNOWN_LABELS[1:]}}
    counts = np.bincount(np.asarray(labels, dtype=np.int64), minlength=len(KNOWN_LABELS))
    return {LABEL_NAMES[k]: int(counts[k]) for k in KNOWN_LABELS}
