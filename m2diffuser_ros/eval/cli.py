"""``m2diffuser-eval``: the paper's metrics and tables on our test sets, baselines side by side.

    m2diffuser-eval --task all --set all --methods expert,guided,unguided,langevin,ompl,ompl-gt \\
        --checkpoint models/m2diffuser_cpu --out docs/results
    m2diffuser-eval --task goal --set one --methods expert,ompl --limit 5 --out runs/eval-smoke
    m2diffuser-eval --task goal --set one --methods guided,langevin --langevin-steps 50,500,1000,2000 \\
        --limit 100 --out runs/table5
    m2diffuser-eval --report-only --out docs/results     # re-render tables, plots and failures.md from raw/

Writes <out>/results.md, results.csv, failures.md, failures.json (where the failures are: reason, body
part, support furniture, waypoint), raw/<set>/<task>/<case>.json and PNG plots. Interrupted runs resume
(finished method runs on disk are kept); --no-resume reruns the given methods. The breakdown alone, from
raw/: python -m m2diffuser_ros.eval.breakdown <out>
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import shlex
import subprocess
import sys
from dataclasses import replace
from pathlib import Path


def _split(text: str) -> list[str]:
    return [t.strip() for t in text.split(",") if t.strip()]


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="m2diffuser-eval", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", default="all", choices=["goal", "grasp", "place", "all"])
    p.add_argument("--set", dest="sets", default="one", choices=["one", "two", "all"],
                   help="test set one (seen layouts), two (unseen layouts) or both")
    p.add_argument("--methods", default="expert,guided,guided-raw,unguided,unguided-raw,langevin,ompl,ompl-gt",
                   help="comma list of expert, guided, unguided, langevin (one per --langevin-steps), langevin-K, "
                        "ompl (scan collision model), ompl-gt (ground truth)")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--limit", type=int, default=None, help="first N tasks of each (set, task)")
    p.add_argument("--checkpoint", default=None, help="model checkpoint folder (default models/m2diffuser_cpu)")
    p.add_argument("--langevin-steps", default=None, help="comma list of Langevin step counts (default config: 50)")
    p.add_argument("--langevin-limit", type=int, default=None, help="run Langevin only on the first N tasks (Table V)")
    p.add_argument("--seed", type=int, default=None, help="base seed (task i gets seed + i)")
    p.add_argument("--config", default=None, help="eval config YAML (default config/eval.yaml)")
    p.add_argument("--planner-config", default=None, help="planner config YAML (default config/planner.yaml)")
    p.add_argument("--data-root", default=None, help="folder holding test1/ and test2/ (default datasets)")
    p.add_argument("--set-dir", default=None, help="explicit records directory (one task, one set label)")
    p.add_argument("--num-candidates", type=int, default=None, help="override the planner's candidates per plan")
    p.add_argument("--threads", type=int, default=None, help="torch threads (default 1: the CPUs are shared)")
    p.add_argument("--device", default=None, help="torch device for the planner (default: planner config)")
    p.add_argument("--ompl-time", type=float, default=None, help="OMPL planning time limit (s)")
    p.add_argument("--no-resume", action="store_true",
                   help="rerun the given methods where results exist (other methods' results are kept)")
    p.add_argument("--no-plots", action="store_true")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--save-trajectories", action="store_true", help="store every trajectory in the raw JSON")
    p.add_argument("--report-only", action="store_true", help="only re-render results from <out>/raw")
    p.add_argument("--physics", action="store_true",
                   help="judge grasping and placement in MuJoCo (close + lift / release + settle) instead of the "
                        "geometric checks; both verdicts and their agreement are reported")
    return p.parse_args(argv)


def _git(*args: str) -> str:
    try:
        return subprocess.run(["git", *args], capture_output=True, text=True, timeout=10,
                              cwd=Path(__file__).resolve().parents[2]).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""


def machine() -> str:
    """One line about the machine: CPU model, cores, torch threads, device."""
    import torch

    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    gpu = f", CUDA {torch.cuda.get_device_name(0)}" if torch.cuda.is_available() else ""
    return f"{cpu}, {os.cpu_count()} cores, torch {torch.__version__} with {torch.get_num_threads()} thread(s){gpu}"


def header(args: argparse.Namespace, checkpoint: str | None, config) -> list[str]:
    commit = _git("rev-parse", "--short", "HEAD")
    dirty = " (working tree modified)" if _git("status", "--porcelain", "--untracked-files=no") else ""
    argv = sys.argv[1:] if args._argv is None else args._argv
    cmd = "m2diffuser-eval " + " ".join(shlex.quote(a) for a in argv)
    lines = [f"- Command: `{cmd}`", f"- Date: {datetime.datetime.now().isoformat(timespec='seconds')}",
             f"- Machine: {machine()}", f"- Code: git {commit or 'unknown'}{dirty}",
             f"- Checkpoint: {checkpoint or 'none (no diffusion model methods)'}",
             f"- Metrics: ground-truth geometry, {config.metrics.surface_points} robot points per waypoint, "
             f"collision tolerance {config.metrics.collision_tolerance * 100:g} cm, dt {config.metrics.dt} s "
             f"(SPARC at {1 / config.metrics.dt:g} Hz, cut-off {config.metrics.sparc.cutoff_hz:g} Hz capped at "
             f"Nyquist {0.5 / config.metrics.dt:g} Hz), smooth threshold {config.metrics.smooth_threshold}"]
    if getattr(args, "physics", False):
        lines.append("- Grasp / placement checks: physics (MuJoCo, m2diffuser_ros/physics; docs/decisions/physics-checks.md), "
                     "the geometric verdicts kept beside them")
    if checkpoint:
        from ..diffusion.checkpoint import read_metadata

        meta = read_metadata(checkpoint)
        keys = [k for k in ("steps", "epochs", "dataset_hash", "git_commit", "wall_seconds") if k in meta]
        if keys:
            lines.append("- Checkpoint metadata: " + ", ".join(f"{k} {meta[k]}" for k in keys))
    return lines


def eval_config(args):
    """The EvalConfig of ``--config`` with the command line's overrides."""
    from .config import load_eval_config

    config = load_eval_config(args.config)
    if args.langevin_steps:
        config = replace(config, langevin_steps=tuple(int(s) for s in _split(args.langevin_steps)))
    if args.seed is not None:
        config = replace(config, seed=args.seed)
    if args.threads is not None:
        config = replace(config, threads=args.threads)
    if args.ompl_time:
        config = replace(config, ompl=replace(config.ompl, time_limit_s=args.ompl_time))
    return config


def planner_config(args, config):
    """The planner config the methods run with (torch threads are set once, by the evaluation)."""
    from ..config import load_config
    from ..planner import PlannerConfig
    from ..resources import config_dir

    planner = load_config(PlannerConfig, args.planner_config or config_dir() / config.planner_config)
    if args.num_candidates:
        planner = replace(planner, num_candidates=args.num_candidates)
    if args.device:
        planner = replace(planner, device=args.device)
    return replace(planner, threads=0)


def case_groups(args, config, robot) -> list:
    """One DatasetCases per (set, task) asked for; a missing test set is skipped with a message."""
    from .cases import DatasetCases

    tasks = ["goal", "grasp", "place"] if args.task == "all" else [args.task]
    sets = ["one", "two"] if args.sets == "all" else [args.sets]
    groups = []
    for s in sets:
        for t in tasks:
            try:
                groups.append(DatasetCases(s, t, args.data_root or config.data_root, directory=args.set_dir, robot=robot,
                                           limit=args.limit))
            except FileNotFoundError as exc:
                print(f"m2diffuser-eval: skipping {s}/{t}: {exc}", file=sys.stderr)
    return groups


def run_methods(args, config, groups, methods, robot, out: Path) -> None:
    """Every method on every case (Langevin on the first --langevin-limit cases); Ctrl-C keeps what is done."""
    from .cases import DatasetCases
    from .runner import run

    physics = None
    if args.physics:
        from ..physics import PhysicsConfig

        physics = PhysicsConfig()
    options = dict(resume=not args.no_resume, progress=not args.no_progress, save_trajectories=args.save_trajectories,
                   physics=physics)
    langevin = [m for m in methods if m.name.startswith("langevin-")]
    others = [m for m in methods if not m.name.startswith("langevin-")]
    try:
        run(groups, others, robot, config, out, **options)
        if langevin:
            if args.langevin_limit is not None:
                groups = [DatasetCases(g.set_name, g.task_name, args.data_root or config.data_root, directory=args.set_dir,
                                       robot=robot, limit=min(len(g), args.langevin_limit)) for g in groups]
            run(groups, langevin, robot, config, out, **options)
    except KeyboardInterrupt:
        print("\ninterrupted: writing the report of what is on disk (rerun the same command to resume)", file=sys.stderr)


def report_only(args, out: Path) -> int:
    from .report import write_report
    from .runner import load_results

    records = load_results(out)
    if not records:
        print(f"no raw results under {out / 'raw'}", file=sys.stderr)
        return 1
    print(write_report(records, out, [f"- Re-rendered from {len(records)} raw records in {out / 'raw'}"],
                       plots=not args.no_plots))
    return 0


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    args._argv = argv
    out = Path(args.out)
    if args.report_only:
        return report_only(args, out)
    import torch

    from ..resources import DEFAULT_CHECKPOINT
    from ..robot import RobotModel
    from .methods import DIFFUSER, build_methods, expand
    from .report import write_report
    from .runner import load_results

    config = eval_config(args)
    if config.threads:
        torch.set_num_threads(config.threads)
    names = expand(_split(args.methods), config.langevin_steps)
    robot = RobotModel()
    checkpoint = str(args.checkpoint or DEFAULT_CHECKPOINT) if any(n in DIFFUSER for n in names) else None
    try:
        methods = build_methods(names, config, planner_config(args, config), robot, checkpoint)
    except (FileNotFoundError, RuntimeError, ValueError) as exc:
        print(f"m2diffuser-eval: {exc}", file=sys.stderr)
        return 2
    groups = case_groups(args, config, robot)
    if not groups:
        print("m2diffuser-eval: no test set found", file=sys.stderr)
        return 2
    run_methods(args, config, groups, methods, robot, out)
    print(write_report(load_results(out), out, header(args, checkpoint, config), plots=not args.no_plots))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
