"""Command lines behind bench/run.py, bench/report.py, bench/more_episodes.py, bench/stage_eval.py,
bench/export_runs.py and bench/compare_runs.py."""

from __future__ import annotations

import argparse
import functools
import os
import sys
from pathlib import Path

from gap_rl.grid.api import ApiUnavailable, load_api, real_api_available
from gap_rl.devices import DeviceError, check_device_name
from gap_rl.grid.plumbing import plumbing_grid
from gap_rl.grid.spec import GridError, filter_runs, keys_no_run_sets, load_grid, parse_filters, with_where
from gap_rl.numerics import CpuIsaError, pin_cpu_isa

__all__ = ["run_main", "report_main", "more_episodes_main", "stage_eval_main", "export_runs_main",
           "compare_runs_main"]


def _add_selection_args(p: argparse.ArgumentParser) -> None:
    """``--grid``, ``--only`` and ``--results-root``: which runs a command acts on, and where they live."""
    p.add_argument("--grid", required=True, help="grid name (configs/grids/<name>.yaml) or path to a grid file")
    p.add_argument("--only", action="append", default=[], metavar="KEY=VALUE",
                   help="keep runs whose config has KEY (dotted path) = VALUE (YAML); repeat a key for "
                        "'any of', different keys must all match")
    p.add_argument("--results-root", type=Path, default=Path("results"),
                   help="results go to <results-root>/<grid name>/ (default results/)")


def _pin_cpu_isa() -> bool:
    """:func:`gap_rl.numerics.pin_cpu_isa` for a command that produces results; a bad
    ``GAP_RL_CPU_ISA`` is printed as the command's error (False)."""
    try:
        pin_cpu_isa()
    except CpuIsaError as e:
        print(f"error: {e}", file=sys.stderr)
        return False
    return True


def _run_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="bench/run.py",
        description="Run a grid of GAP experiments (configs/grids/<name>.yaml), resumably, then report.",
    )
    _add_selection_args(p)
    p.add_argument("--dry-run", action="store_true",
                   help="validate, then list the runs and the shared artefacts they need, in build order")
    p.add_argument("--launcher", choices=["local", "ray"], default="local")
    p.add_argument("--workers", type=int, default=None,
                   help="local: processes (default 1 = this process); ray: most tasks in flight (default: no limit)")
    p.add_argument("--address", default="auto", help="ray: cluster address, 'auto' or host:port (default auto)")
    p.add_argument("--ray-num-cpus", type=float, default=1.0, help="ray: CPUs each task asks for")
    p.add_argument("--ray-num-gpus", type=float, default=0.0, help="ray: GPUs each task asks for")
    p.add_argument("--shared-dir", type=Path, default=None,
                   help="shared artefacts folder (default <results-root>/_shared)")
    p.add_argument("--api", default=None, metavar="MODULE:ATTR",
                   help="experiment API to call (default gap_rl.experiment; tests pass fakes)")
    p.add_argument("--device", default=None,
                   help="run every model on this device ('auto', 'cpu', 'cuda', 'cuda:N'), overriding the grid's "
                        "'device'; where a run executes is not part of its id, so finished runs still count")
    p.add_argument("--plumbing", action="store_true",
                   help="run each distinct run of the grid once at toy sizes (random-init backbones, 2 demos, "
                        "3 steps, 1 episode) into <results-root>/<grid>_plumbing/: checks that every run gets "
                        "through on this machine before the real grid; its numbers mean nothing")
    p.add_argument("--no-report", action="store_true", help="do not write the report at the end")
    p.add_argument("--no-progress", action="store_true",
                   help="no progress bars: neither the grid's nor its runs' stages' (local workers)")
    return p


def _silence_progress_bars() -> None:
    """``--no-progress``: every bar, the grid's and each run's stages' (GAP, training, evaluation).

    tqdm reads ``TQDM_DISABLE``, in this process and in the local worker processes started after it
    (their interleaved bars are what makes a two-worker log unreadable); Ray workers keep their own
    environment. It lasts for the command only (:func:`_command`).
    """
    os.environ["TQDM_DISABLE"] = "1"


def _command(main):
    """A command line that leaves ``TQDM_DISABLE`` as it found it, so that calling it in-process
    (a notebook, a test) with ``--no-progress`` does not silence every later bar of that process
    and of the subprocesses it starts afterwards."""

    @functools.wraps(main)
    def command(argv: list[str] | None = None) -> int:
        before = os.environ.get("TQDM_DISABLE")
        try:
            return main(argv)
        finally:
            if before is None:
                os.environ.pop("TQDM_DISABLE", None)
            else:
                os.environ["TQDM_DISABLE"] = before

    return command


def _add_evaluation_args(p: argparse.ArgumentParser) -> None:
    """The options of the commands that evaluate finished runs again."""
    p.add_argument("--workers", type=int, default=None, help="evaluations at once, each in its own process")
    p.add_argument("--device", default=None, help="evaluate on this device ('auto', 'cpu', 'cuda', 'cuda:N'; "
                                                  "default: the run's own)")
    p.add_argument("--no-report", action="store_true")
    p.add_argument("--no-progress", action="store_true", help="no progress bars, the evaluations' included")


def _evaluated_runs(args) -> tuple | None:
    """``(grid, runs, results folder)`` for a command of :func:`_add_evaluation_args`, its CPU
    numerics pinned first (it produces results), or None after printing why there are none."""
    if not _pin_cpu_isa():
        return None
    if args.no_progress:
        _silence_progress_bars()
    try:
        grid, runs = _selected_runs(args.grid, args.only, args.device)
        return grid, runs, _existing_results_dir(args.results_root, grid)
    except (GridError, DeviceError) as e:
        print(f"error: {e}", file=sys.stderr)
        return None


def _report_unless_told_not_to(args, results_dir: Path) -> None:
    if not args.no_report:
        from gap_rl.grid.report import make_report

        make_report(results_dir)
        print(f"report: {results_dir / 'report' / 'report.md'}")


def _selected_runs(grid_name: str, only: list[str], device: str | None = None) -> tuple:
    """``--grid``'s grid and its runs, kept by ``--only`` and placed by ``--device``."""
    grid = load_grid(grid_name)
    filters = parse_filters(only)
    runs = filter_runs(grid.runs, filters)
    if not runs:
        unset = keys_no_run_sets(grid.runs, filters)
        why = (f"; no run's config sets {unset} (keys match the configs as the grid file writes them, "
               f"defaults are not filled in)") if unset else ""
        raise GridError(f"grid {grid.name}: no run matches the --only filters{why}")
    if device is not None:
        runs = with_where(runs, device=check_device_name(device))
    return grid, runs


def _existing_results_dir(results_root: Path, grid) -> Path:
    """``<results-root>/<grid name>/`` of a grid that has run; for commands that read its runs."""
    folder = results_root / grid.name
    if not folder.is_dir():
        raise GridError(f"grid {grid.name}: no results folder {folder}; run the grid first "
                        f"(bench/run.py --grid {grid.name} --results-root {results_root})")
    return folder


@_command
def run_main(argv: list[str] | None = None) -> int:
    args = _run_parser().parse_args(argv)
    if not _pin_cpu_isa():
        return 2
    if args.no_progress:
        _silence_progress_bars()
    try:
        grid, runs = _selected_runs(args.grid, args.only, args.device)
    except (GridError, DeviceError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.plumbing:
        grid = plumbing_grid(grid, runs)
        runs = grid.runs
    results_dir = args.results_root / grid.name
    shared_dir = args.shared_dir or args.results_root / "_shared"

    from gap_rl.grid.runner import execute_plan, format_plan, make_plan, prepare_runs, run_line, run_status

    if args.api is None:
        ok, why = real_api_available()
        if not ok:
            if args.dry_run:
                print(f"warning: {why}; runs listed without validation or artefacts", file=sys.stderr)
                print(f"grid {grid.name}: {len(runs)} run(s), results {results_dir}")
                for r in runs:
                    print(run_line(r, results_dir, run_status(r, results_dir)))
                return 0
            print(f"error: {why}", file=sys.stderr)
            return 2
    try:
        api = load_api(args.api)
        plan = make_plan(grid, api, runs)
    except (GridError, ApiUnavailable) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.dry_run:
        print(format_plan(plan, results_dir))
        return 0

    if args.device is not None:  # a device this machine lacks stops the grid here, not in every run
        from gap_rl.devices import resolve_device

        try:
            resolve_device(args.device)
        except DeviceError as e:
            print(f"error: --device: {e}", file=sys.stderr)
            return 2

    try:
        prepare_runs(plan, api, results_dir)
    except GridError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2

    from gap_rl.grid.launchers import RayUnavailable, make_launcher

    try:
        launcher = make_launcher(args.launcher, workers=args.workers, address=args.address,
                                 num_cpus=args.ray_num_cpus, num_gpus=args.ray_num_gpus)
    except (RayUnavailable, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if getattr(launcher, "threads", None):
        print(f"{launcher.capacity} worker process(es), {launcher.threads} thread(s) each")
    summary = execute_plan(plan, api, launcher, results_dir, shared_dir, progress=not args.no_progress)
    print(
        f"grid {grid.name}: {summary['ran_ok']} run(s) finished, {summary['skipped']} skipped (already done), "
        f"{summary['failed']} failed; {summary['artifacts_built']} artefact(s) built"
        + (f", {len(summary['artifacts_failed'])} failed" if summary["artifacts_failed"] else "")
    )
    for rid in summary["failed_runs"]:
        print(f"  failed: {rid} (see {results_dir / rid / 'error.json'})")
    if not args.no_report:
        from gap_rl.grid.report import make_report

        rep = make_report(results_dir)
        print(f"report: {results_dir / 'report' / 'report.md'}")
        if rep["random_init"]:
            print("note: some backbones were randomly initialised; the numbers are not comparable to the paper")
    return 1 if summary["failed"] else 0


def report_main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="bench/report.py",
                                description="Tables (md/csv/tex) and plots from results/<grid>.")
    p.add_argument("results_dir", type=Path, help="results/<grid>")
    p.add_argument("--out", type=Path, default=None, help="output folder (default <results_dir>/report)")
    p.add_argument("--paper", type=Path, default=None, help="paper numbers (default configs/paper_results.yaml)")
    p.add_argument("--paper-table", action="append", default=None,
                   help="compare only against these tables of the paper file (main, proxy, loss, pretrain, "
                        "backbone, square_100); default: the grid's report.paper hint, else all")
    p.add_argument("--no-plots", action="store_true")
    args = p.parse_args(argv)
    if not args.results_dir.is_dir():
        print(f"error: {args.results_dir} is not a folder", file=sys.stderr)
        return 2
    from gap_rl.grid.report import make_report

    rep = make_report(args.results_dir, out_dir=args.out, paper_path=args.paper,
                      paper_tables=args.paper_table, plots=not args.no_plots)
    print(f"{rep['results']} result(s), {rep['failed']} failed, {rep['missing']} not run yet")
    for f in rep["files"]:
        print(f"  wrote {f}")
    return 0


@_command
def more_episodes_main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="bench/more_episodes.py",
        description="Evaluate a grid's finished runs' final policies on more held-out episodes (the seeds "
                    "after those already evaluated, the run's own evaluation settings), then report. "
                    "Resumable: each run is topped up to --total episodes in all.")
    _add_selection_args(p)
    p.add_argument("--total", type=int, required=True,
                   help="episodes each finished run should have in all (the grid's evaluation included)")
    _add_evaluation_args(p)
    args = p.parse_args(argv)
    selected = _evaluated_runs(args)
    if selected is None:
        return 2
    grid, runs, results_dir = selected

    from gap_rl.grid.episodes import EpisodeError
    from gap_rl.grid.launchers import make_launcher
    from gap_rl.grid.more_episodes import add_episodes, plan_more_episodes

    try:
        todo, unfinished = plan_more_episodes(runs, results_dir, args.total)
        launcher = make_launcher("local", workers=args.workers)
    except (EpisodeError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    for rid in unfinished:
        print(f"  not finished, skipped: {rid}")
    print(f"grid {grid.name}: {len(todo)} run(s) to top up to {args.total} episodes, "
          f"{len(runs) - len(todo) - len(unfinished)} already there")
    records = add_episodes(todo, results_dir, launcher, progress=not args.no_progress)
    failed = [r for r in records if r["status"] != "ok"]
    for r in records:
        print(f"  {r['run_id']}: " + (r["file"] if r["status"] == "ok" else f"FAILED {r.get('error', '')[:500]}"))
    _report_unless_told_not_to(args, results_dir)
    return 1 if failed else 0


@_command
def stage_eval_main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="bench/stage_eval.py",
        description="Add the task's stages to the evaluation records of a grid's finished runs that were "
                    "evaluated before the env reported them: each record is evaluated again on its own seeds "
                    "with the run's settings, and gains the stages only if every episode's success and length "
                    "come out as recorded (gap_rl.grid.stage_records). Resumable; then report.")
    _add_selection_args(p)
    _add_evaluation_args(p)
    args = p.parse_args(argv)
    selected = _evaluated_runs(args)
    if selected is None:
        return 2
    grid, runs, results_dir = selected

    from gap_rl.grid.launchers import make_launcher, run_all
    from gap_rl.grid.runner import run_status
    from gap_rl.grid.stage_records import add_stages, evaluations_without_stages

    calls = []
    for run in runs:
        if run_status(run, results_dir) != "done":
            print(f"  not finished, skipped: {run.id}")
            continue
        calls += [(run.id, (run.config, str(results_dir / run.id), str(record), str(policy)))
                  for record, policy in evaluations_without_stages(results_dir / run.id)]
    print(f"grid {grid.name}: {len(calls)} evaluation record(s) to give stages")
    done = run_all(calls, add_stages, make_launcher("local", workers=args.workers), desc="stages",
                   progress=not args.no_progress)
    for run_id, r in done:
        if r["status"] == "ok":
            detail = f"stages reached {r['stage_counts']}"
        elif r["status"] == "mismatch":
            detail = f"MISMATCH in {r['differs_in']}: the record is kept, the rerun is {r['rerun']}"
        else:
            detail = f"FAILED {r.get('error', '')[:500]}"
        print(f"  {run_id} {Path(r['record']).name}: {detail}")
    _report_unless_told_not_to(args, results_dir)
    return 0 if all(r["status"] == "ok" for _, r in done) else 1


def export_runs_main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="bench/export_runs.py",
        description="Copy a grid's finished runs' records (config, result, evaluations, more episodes, "
                    "policy metadata, training scalars; no weights) to a folder that can be committed. "
                    "bench/report.py reads that folder; copied back into results/<grid>/ the runs count as done.")
    _add_selection_args(p)
    p.add_argument("--to", type=Path, required=True, help="folder the run folders go into")
    p.add_argument("--unfinished-to", type=Path, default=None,
                   help="also export the records so far of runs not finished (no result.json) to this "
                        "folder, kept apart from --to so that no report mixes them in")
    args = p.parse_args(argv)
    if args.unfinished_to is not None and args.unfinished_to.resolve() == args.to.resolve():
        p.error("--unfinished-to: expected a folder other than --to")
    try:
        grid, runs = _selected_runs(args.grid, args.only)
        results_dir = _existing_results_dir(args.results_root, grid)
    except GridError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    from gap_rl.grid.export import export_runs

    summary = export_runs(runs, results_dir, args.to, args.unfinished_to)
    partial = {d.name: d for d in summary.exported_unfinished}
    for rid in summary.unfinished:
        print(f"  not finished, records so far exported to {partial[rid]}" if rid in partial
              else f"  not finished, skipped: {rid}")
    for d in summary.exported:
        print(f"  exported {d}")
    print(f"grid {grid.name}: {len(summary.exported)} run(s) exported to {args.to}, "
          f"{len(summary.unfinished)} not finished"
          + (f" ({len(partial)} of them exported to {args.unfinished_to})" if args.unfinished_to else ""))
    return 0


def compare_runs_main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="bench/compare_runs.py",
        description="Check that two runs agree where they overlap (gap_rl.grid.compare): training demos, "
                    "initial adapter, the training loss at every step both logged, and every episode of the "
                    "evaluations at the training steps both evaluated on the same seeds. Exit status 1 when "
                    "anything differs.")
    p.add_argument("run_a", type=Path, help="a run folder (results/<grid>/<run id>, or an exported one)")
    p.add_argument("run_b", type=Path)
    args = p.parse_args(argv)
    from gap_rl.grid.compare import compare_runs

    try:
        checks = compare_runs(args.run_a, args.run_b)
    except (FileNotFoundError, ValueError, KeyError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    width = max(len(c.name) for c in checks)
    for c in checks:
        print(f"{c.name:<{width}}  {c.status:<11}  {c.detail}")
    differing = [c for c in checks if c.status == "differs"]
    print(f"{len(checks) - len(differing)} of {len(checks)} checks without a difference"
          + (f"; differs: {', '.join(c.name for c in differing)}" if differing else ""))
    return 1 if differing else 0
