"""Do loose detector boxes cost plans? Test-set tasks planned from the labelled scan and from bare scans with boxes.

For each of the first ``--grasp`` grasp and ``--place`` placement tasks of a test set, the scan is offered to
the node's own request logic (``bag.requests.PlanningSession``, ``service.request_core.RequestSession``, as the
offline replay runs it) under each condition:

- ``labelled``: the scan with its labels (object 1, placement area 2), no box;
- ``aligned``: the bare scan (x, y, z only) and a box axis-aligned in the world frame around the target's
  points (the object, or the placement area), grown by ``--margin`` on every side;
- ``oriented``: the same with the box along the points' horizontal principal axes;
- ``aligned-base``: axis-aligned in the base frame, sent in the base frame.

A placement holds the task's object. Each condition gets a fresh session (the same planner seed). The box
conditions are planned only for the tasks the labelled scan publishes (``--all``: for every task). Prints
one JSON object: per kind and condition the tasks planned and published, and for the box conditions how many
of the tasks published with labels also publish with the box (``kept``, ``kept_fraction``); then every
request.

    nice -n 10 .venv/bin/python -m m2diffuser_ros.tools.box_check --set two --grasp 20 --place 20 --margin 0.03
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time

import numpy as np

CONDITIONS = ("labelled", "aligned", "oriented", "aligned-base")
START_NS = 1_700_000_000_000_000_000


def box_pose(points: np.ndarray, margin: float, how: str, world_from_base: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(4, 4) pose and (3,) size of a box around points (N, 3), grown by ``margin``: axis-aligned in the world
    (``aligned``), in the base frame (``aligned-base``, pose in the base frame) or along the points'
    horizontal principal axes (``oriented``)."""
    R = np.eye(3)
    pts = np.asarray(points, np.float64)
    if how == "oriented":
        xy = pts[:, :2] - pts[:, :2].mean(axis=0)
        _, _, vt = np.linalg.svd(xy, full_matrices=False)
        a = vt[0]
        R[:2, :2] = np.column_stack([a, [-a[1], a[0]]])  # right-handed: z stays up
    elif how == "aligned-base":
        inv = np.linalg.inv(world_from_base)
        pts = pts @ inv[:3, :3].T + inv[:3, 3]
    local = pts @ R
    lo, hi = local.min(axis=0) - margin, local.max(axis=0) + margin
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, R @ ((lo + hi) / 2)
    return T, hi - lo


def box_marker(T: np.ndarray, size: np.ndarray, frame: str, stamp_ns: int):
    """visualization_msgs/Marker CUBE (rosbags) of a box pose and size."""
    from ..bag import messages as m
    from ..service.targets import MARKER_CUBE, matrix_quaternion

    w, x, y, z = matrix_quaternion(T[:3, :3])
    pose = m.make("geometry_msgs/msg/Pose",
                  position=m.make("geometry_msgs/msg/Point", x=float(T[0, 3]), y=float(T[1, 3]), z=float(T[2, 3])),
                  orientation=m.make("geometry_msgs/msg/Quaternion", w=w, x=x, y=y, z=z))
    scale = m.make("geometry_msgs/msg/Vector3", x=float(size[0]), y=float(size[1]), z=float(size[2]))
    return m.make(m.MARKER, header=m.header(frame, stamp_ns), type=MARKER_CUBE, action=0, pose=pose, scale=scale)


def run_task(planner, scenario, condition: str, margin: float, node_config, scene_config,
             prepare_only: bool = False) -> dict:
    """One request of ``scenario`` under ``condition``: published or not, the message, timings; with
    ``prepare_only`` the request is prepared (inputs, box, observation, task) but not planned, and the row
    keeps the observation's target labels (``target``: indices into its cropped scan)."""
    from ..bag import messages as m
    from ..bag.requests import Inputs, PlanningSession, PlanRefused
    from ..bag.topics import BagTopics
    from ..robot import ARM_JOINTS
    from ..scene.labels import LABEL_OBJECT, LABEL_PLACEMENT
    from ..scene.pointcloud import encode_pointcloud2

    kind = scenario.kind
    labelled = condition == "labelled"
    cloud = encode_pointcloud2(scenario.points, scenario.labels if labelled else None, scenario.frame_id, START_NS)
    inputs = Inputs(scan=m.cloud_message(cloud), scan_ns=START_NS,
                    pose=m.pose_message(m.ODOMETRY, *scenario.start, START_NS, scenario.frame_id), pose_ns=START_NS,
                    joints=m.joint_state_message(ARM_JOINTS, scenario.arm, START_NS), joints_ns=START_NS)
    if not labelled:
        target = scenario.points[scenario.labels == (LABEL_OBJECT if kind == "grasp" else LABEL_PLACEMENT)]
        T, size = box_pose(target, margin, condition, scenario.pose.to_matrix())
        frame = node_config.base_frame if condition == "aligned-base" else node_config.world_frame
        inputs.boxes[kind] = box_marker(T, size, frame, START_NS)
    session = PlanningSession(planner, node_config, scene_config, held=scenario.held)
    out = {"task": scenario.name, "kind": kind, "condition": condition, "category": scenario.meta.get("category", ""),
           "published": False}
    t0 = time.perf_counter()
    try:
        prepared = session.prepare(kind, inputs, START_NS, BagTopics())
        if prepare_only:
            label = LABEL_OBJECT if kind == "grasp" else LABEL_PLACEMENT
            out.update(prepared=True, notes=list(prepared.notes), message="prepared",
                       target=np.flatnonzero(prepared.observation.labels == label),
                       candidates=len(prepared.task.grasp_poses) if kind == "grasp" else None)
            out["wall_s"] = time.perf_counter() - t0
            return out
        executed = session.execute(prepared, START_NS)
    except PlanRefused as exc:
        out["message"] = f"refused: {exc}"
    else:
        out.update(published=executed.published, notes=list(prepared.notes), plan_s=executed.timings_s["plan_s"],
                   message=executed.refused or executed.result.summary())
    out["wall_s"] = time.perf_counter() - t0
    return out


def summarise(rows: list[dict], conditions: list[str]) -> dict:
    """Per kind and condition: tasks, published, and for boxes how many labelled-published tasks still publish."""
    out: dict = {}
    for kind in sorted({r["kind"] for r in rows}):
        by = {c: {r["task"]: r["published"] for r in rows if r["kind"] == kind and r["condition"] == c}
              for c in conditions}
        base = by.get("labelled", {})
        entry = {}
        for c in conditions:
            e = {"tasks": len(by[c]), "published": sum(by[c].values())}
            if c != "labelled" and base:
                ref = [t for t, ok in base.items() if ok]
                kept = sum(by[c].get(t, False) for t in ref)
                e.update(labelled_published=len(ref), kept=kept, kept_fraction=kept / len(ref) if ref else None)
            entry[c] = e
        out[kind] = entry
    return out


def compare_targets(rows: list[dict]) -> None:
    """Prepared rows: each box condition's target against the labelled scan's (same cropped scan, same order):
    ``precision`` (its points that are the labelled target) and ``recall`` (the labelled target's points it has)."""
    labelled = {r["task"]: r for r in rows if r["condition"] == "labelled" and r.get("prepared")}
    for r in rows:
        ref = labelled.get(r["task"])
        if r["condition"] != "labelled" and r.get("prepared") and ref is not None:
            both = len(np.intersect1d(r["target"], ref["target"]))
            r.update(precision=both / max(1, len(r["target"])), recall=both / max(1, len(ref["target"])))
    for r in rows:
        r["target_points"] = len(r.pop("target", ()))


def summarise_prepared(rows: list[dict], conditions: list[str]) -> dict:
    """Per kind and condition: tasks prepared, and the worst / median precision and recall of the box targets."""
    out: dict = {}
    for kind in sorted({r["kind"] for r in rows}):
        entry = {}
        for c in conditions:
            rs = [r for r in rows if r["kind"] == kind and r["condition"] == c]
            e = {"tasks": len(rs), "prepared": sum(bool(r.get("prepared")) for r in rs)}
            for key in ("precision", "recall"):
                v = [r[key] for r in rs if key in r]
                if v:
                    e[f"{key}_min"], e[f"{key}_median"] = float(np.min(v)), float(np.median(v))
            entry[c] = e
        out[kind] = entry
    return out


def _read_rows(path: str) -> list[dict]:
    with open(path) as f:
        return [json.loads(line) for line in f if line.strip()]


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="box_check", description=__doc__.split("\n\n")[0])
    parser.add_argument("--set", default="two", choices=("one", "two"), help="test set")
    parser.add_argument("--grasp", type=int, default=20, help="the first N grasp tasks")
    parser.add_argument("--place", type=int, default=20, help="the first N placement tasks")
    parser.add_argument("--margin", type=float, default=0.03, help="box margin around the target's points (m)")
    parser.add_argument("--conditions", default="labelled,aligned,oriented",
                        help=f"comma-separated, of {', '.join(CONDITIONS)}")
    parser.add_argument("--checkpoint", default="models/m2diffuser_cpu")
    parser.add_argument("--datasets", default="datasets")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--rows", default="", help="append every request to this JSON-lines file as it is done; "
                        "the requests already in it are not planned again (a run cut short goes on)")
    parser.add_argument("--prepare-only", action="store_true",
                        help="prepare every request (box, segmentation, observation, task) without planning; compare "
                             "each box's target with the labelled scan's (precision, recall)")
    parser.add_argument("--all", action="store_true",
                        help="plan the box conditions also for tasks the labelled scan does not publish")
    parser.add_argument("--summarise", default="", metavar="ROWS",
                        help="plan nothing: print the summary of a --rows file (a run cut short)")
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    conditions = [c.strip() for c in args.conditions.split(",") if c.strip()]
    unknown = sorted(set(conditions) - set(CONDITIONS))
    if unknown or not conditions:
        parser.error(f"unknown conditions {unknown}; choose from {', '.join(CONDITIONS)}")
    if args.summarise:
        rows = _read_rows(args.summarise)
        print(json.dumps({"rows": args.summarise, "conditions": conditions, "summary": summarise(rows, conditions)},
                         indent=1, default=float))
        return 0
    if args.grasp < 0 or args.place < 0 or args.margin < 0:
        parser.error("--grasp, --place and --margin must be >= 0")
    import torch

    from ..bag.scenario import from_test_set
    from ..planner import MotionPlanner
    from ..planner.defaults import default_planner_config
    from ..resources import resolve_checkpoint
    from ..service.config import PlannerNodeConfig
    from ..service.startup import default_scene_config

    torch.set_num_threads(max(1, args.threads))
    planner = MotionPlanner.from_checkpoint(resolve_checkpoint(args.checkpoint), default_planner_config())
    node_config, scene_config = PlannerNodeConfig(), default_scene_config()
    # the points the node could use: the observation's crop box around the robot, with the floor (a support)
    keep = dataclasses.replace(scene_config.crop, z_range=(-1.0, scene_config.crop.z_range[1]))
    jobs = [(kind, i) for i in range(max(args.grasp, args.place)) for kind, count in
            (("grasp", args.grasp), ("place", args.place)) if i < count]  # interleaved: a cut-short run stays balanced
    if args.prepare_only:
        rows = []
        for kind, i in jobs:
            scenario = from_test_set(args.set, kind, i, args.datasets).reduced(keep)
            for condition in conditions:
                rows.append(run_task(planner, scenario, condition, args.margin, node_config, scene_config, True))
                r = rows[-1]
                print(f"{r['task']} {condition}: {r['message'][:200]}", file=sys.stderr, flush=True)
        compare_targets(rows)
        print(json.dumps({"set": args.set, "margin_m": args.margin, "conditions": conditions, "prepare_only": True,
                          "summary": summarise_prepared(rows, conditions), "requests": rows}, indent=1, default=float))
        return 0
    rows = _read_rows(args.rows) if args.rows and os.path.exists(args.rows) else []  # a run cut short goes on
    done = {(r["task"], r["condition"]): r for r in rows}
    log = open(args.rows, "a") if args.rows else None  # noqa: SIM115  (open for the whole run)
    for kind, i in jobs:
        name = f"{args.set}-{kind}-{i:05d}"
        if all((name, c) in done for c in conditions):
            continue
        scenario = from_test_set(args.set, kind, i, args.datasets).reduced(keep)
        for condition in conditions:
            if (name, condition) in done:
                continue
            labelled = done.get((name, "labelled"))
            if condition != "labelled" and labelled is not None and not labelled["published"] and not args.all:
                continue  # the box conditions count only over the tasks published with labels
            row = run_task(planner, scenario, condition, args.margin, node_config, scene_config)
            done[(name, condition)] = row
            rows.append(row)
            print(f"{row['task']} {condition}: {'published' if row['published'] else 'not published'} "
                  f"({row['wall_s']:.1f} s): {row['message'][:160]}", file=sys.stderr, flush=True)
            if log is not None:
                log.write(json.dumps(row, default=float) + "\n")
                log.flush()
    print(json.dumps({"set": args.set, "margin_m": args.margin, "conditions": conditions,
                      "summary": summarise(rows, conditions), "requests": rows}, indent=1, default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
