"""Command line: ``tcirl-drake run|learn ...``.

A mistake the user can make (a bad scenario or log, an impossible grid, demonstrations
that teach nothing) ends in one sentence on stderr and exit status 2; anything else is a
bug and keeps its traceback.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from tcirl_drake.learning.demo_log import read_demonstration_logs
from tcirl_drake.learning.model import (PLANNERS, LearningSettings, extend_task_model,
                                        learn_task_model)
from tcirl_drake.learning.planning import END
from tcirl_drake.runs.main_job import USER_ERRORS, broke_off, run_scenario
from tcirl_drake.runs.report import (constraints_text, extension_text, plain, run_report_json,
                                run_report_text)
from tcirl_drake.workcell.scenario import load_scenario
from tcirl_drake.task.grid import AssemblyGrid


SIMULATION_FAILED = 3   # exit status: the report was written, but the simulation broke off


class CliError(Exception):
    """A usage problem found by the command line itself."""


def _cmd_run(args) -> int:
    scenario = load_scenario(args.scenario)
    out = Path(args.out) if args.out else Path("out") / (scenario.name or Path(args.scenario).stem)
    out.mkdir(parents=True, exist_ok=True)
    demo_grid = scenario.teaching.grid.grid()
    collab_grid = scenario.collaboration.grid.grid()
    print(f"Scenario {scenario.source}: teach on {demo_grid} x{scenario.teaching.demonstrations}, "
          f"collaborate on {collab_grid}; output in {out}/")
    started = time.perf_counter()
    if args.scripted:
        result = run_scenario(scenario, out, scripted=True)
    else:
        from tcirl_drake.runs.sweep import dask_client
        workers = run_workers(args.workers, scenario.teaching.demonstrations, os.cpu_count() or 1)
        with dask_client(args.scheduler, workers) as client:
            result = run_scenario(scenario, out, meshcat=not args.no_meshcat, client=client)
    elapsed = time.perf_counter() - started
    print()
    print(run_report_text(result, elapsed))
    if args.json:
        report = run_report_json(scenario.source, "scripted" if args.scripted else "simulated",
                                 result, elapsed)
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(report, indent=2) + "\n")
        print(f"Report written to {args.json}")
    record = result.record
    if broke_off(record.stopped_reason):
        print(f"tcirl-drake: error: the run is incomplete: {record.stopped_reason}", file=sys.stderr)
        return SIMULATION_FAILED
    return 0


def _cmd_table3(args) -> int:
    from tcirl_drake.runs.sweep import dask_client, progress_bar, run_sweep
    from tcirl_drake.runs.table3 import suite_rows, suite_sweep, table3_text

    sizes = [AssemblyGrid.parse(size) for size in args.sizes.split(",")]
    sweep = suite_sweep(Path(args.folder), sizes, args.scripted)
    mode = "scripted (no physics)" if args.scripted else "simulated in Drake"
    print(f"Table III suite from {args.folder}/, {mode}, on {', '.join(map(str, sizes))}: "
          f"{len(sweep.variants)} runs")
    with dask_client(args.scheduler, args.workers) as client:
        result = run_sweep(sweep, Path(args.out), client, progress_bar())
    rows = suite_rows(result)
    print()
    print(table3_text(rows, sizes))
    print(f"Wall time in all: {result.wall_s:.1f} s ({result.skipped} runs already done in {args.out})")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(plain([vars(r) for r in rows]), indent=2) + "\n")
        print(f"Report written to {args.json}")
    return _sweep_status(result)


def _cmd_sweep(args) -> int:
    from tcirl_drake.runs.sweep import (dask_client, load_sweep, parse_axis_override,
                                        progress_bar, run_sweep, summary_text, write_results)

    overrides = dict(parse_axis_override(text) for text in args.set or [])
    sweep = load_sweep(args.sweep, overrides)
    out = Path(args.out) if args.out else Path("out") / "sweeps" / Path(args.sweep).stem
    where = f"the Dask cluster at {args.scheduler}" if args.scheduler else "a local Dask cluster"
    print(f"Sweep {args.sweep}: {len(sweep.variants)} runs (varying "
          f"{', '.join(sweep.varied) or 'nothing'}) on {where}; output in {out}/")
    with dask_client(args.scheduler, args.workers) as client:
        result = run_sweep(sweep, out, client, progress_bar())
    files = write_results(result, out)
    print()
    print(summary_text(result))
    if sweep.report == "table3":
        from tcirl_drake.runs.table3 import suite_rows, table3_text
        rows = suite_rows(result)
        sizes = list(dict.fromkeys(AssemblyGrid.parse(size) for r in rows for size in r.stopped))
        print()
        print(table3_text(rows, sizes))
    print(f"Wall time: {result.wall_s:.1f} s")
    for path in files:
        print(f"Wrote {path}")
    return _sweep_status(result)


def _sweep_status(result) -> int:
    incomplete = [row for row in result.rows if row["status"] not in ("ok", "stopped")]
    if incomplete:
        print(f"tcirl-drake: error: {len(incomplete)} of {len(result.rows)} runs did not "
              f"complete (first: {incomplete[0]['run']}: {incomplete[0]['reason']})", file=sys.stderr)
        return SIMULATION_FAILED
    return 0


def _parse_after(text: str | None, grid: AssemblyGrid) -> list[int]:
    if not text:
        return []
    try:
        placed = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise CliError(f"--after takes location numbers separated by commas, not {text!r}") from None
    for location in placed:
        grid.col_row(location)
    if len(set(placed)) != len(placed):
        raise CliError(f"--after names a location twice: {text}")
    return placed


def _cmd_learn(args) -> int:
    logs = read_demonstration_logs(args.logs)
    settings = LearningSettings(args.p_he, args.gamma, args.planner)
    model = learn_task_model(logs, settings)
    print(constraints_text(model))
    if args.extend:
        grid = AssemblyGrid.parse(args.extend)
        extended = extend_task_model(model, grid)
        print()
        print(extension_text(extended))
        placed = _parse_after(args.after, grid)
        if placed:
            plan = extended.planner.rollout(placed)
            print(f"Plan after {', '.join(map(str, placed))}: "
                  + (", ".join(grid.label(a) for a in plan) if plan else "nothing left")
                  + (", then end" if plan else ""))
            first = extended.predict(placed)
            if first != END:
                print(f"Next location: {grid.label(first)} ({extended.c_loc.describe(first)})")
    return 0


def _cmd_show(args) -> int:
    from pydrake.geometry import Meshcat, MeshcatParams
    from pydrake.systems.analysis import Simulator

    from tcirl_drake.workcell.station import build_station, frame_workcell

    scenario = load_scenario(args.scenario)
    # Bind to localhost only (Drake's default listens on every interface).
    meshcat = Meshcat(MeshcatParams(host="localhost", port=args.port))
    station = build_station(scenario, meshcat=meshcat)
    frame_workcell(meshcat)
    simulator = Simulator(station.diagram, station.create_context())
    if args.html:
        meshcat.StartRecording()
        simulator.AdvanceTo(args.seconds)
        meshcat.StopRecording()
        meshcat.PublishRecording()
        Path(args.html).parent.mkdir(parents=True, exist_ok=True)
        Path(args.html).write_text(meshcat.StaticHtml())
        print(f"wrote {args.html} ({args.seconds:g} s of the workcell at rest)")
        if args.screenshot:
            from tcirl_drake.viewer.browser import browser_available, meshcat_page, screenshot
            why_not = browser_available()
            if why_not:
                raise CliError(f"--screenshot needs a headless browser: {why_not}")
            with meshcat_page(args.html) as page:
                page.wait_for_timeout(1500)
                screenshot(page, args.screenshot)
            print(f"wrote {args.screenshot}")
        return 0
    simulator.AdvanceTo(0.0)
    print(f"Meshcat: {meshcat.web_url()}  (the {station.grid} workcell of {scenario.source}; "
          f"Ctrl-C to stop)")
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        return 0


def _cmd_diagram(args) -> int:
    from tcirl_drake.runs.main_job import scripted_run
    from tcirl_drake.workcell.simulation import build_workcell
    from tcirl_drake.workcell.station import build_station, diagram_graphviz

    scenario = load_scenario(args.scenario)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    # The collaboration's policy needs a learned model: the scenario's scripted one
    # (milliseconds), since the diagram's wiring does not depend on what was learned.
    extended = scripted_run(scenario, None).extended
    workcell = build_workcell(scenario, extended.grid, scenario.collaboration_human,
                              model=extended, human_first=scenario.collaboration.human_first_placements)
    for name, diagram in (("station", build_station(scenario).diagram),
                          ("collaboration", workcell.station.diagram)):
        path = out / f"{name}.dot"
        path.write_text(diagram_graphviz(diagram))
        print(f"wrote {path}")
        _render_svg(path)
    return 0


def _render_svg(dot_file: Path) -> None:
    import shutil
    import subprocess

    dot = shutil.which("dot")
    if dot is None:
        print("(install graphviz for an SVG rendering: apt-get install graphviz)")
        return
    svg = dot_file.with_suffix(".svg")
    subprocess.run([dot, "-Tsvg", str(dot_file), "-o", str(svg)], check=True)
    print(f"wrote {svg}")


def run_workers(asked: int | None, demonstrations: int, cores: int) -> int:
    """The local cluster of a simulated ``run``: as ``asked``, else one worker per
    demonstration and at least one per core. The collaboration waits for every
    demonstration, so all of them at once (three on two cores) end sooner than two and
    then the third (paper_4x3: 43.5 s against 61.7 s); the person alone, which nothing
    waits for, takes the first worker free."""
    return asked or max(cores, demonstrations)


def _dask_arguments(parser, what: str = "the runs", workers: str = "one per core") -> None:
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help=f"an existing Dask scheduler for {what} (default: a local cluster)")
    parser.add_argument("--workers", type=_worker_count,
                        help=f"worker processes of the local cluster (default: {workers})")


def _worker_count(text: str) -> int:
    """A cluster of no workers would wait for one for ever."""
    try:
        count = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number of worker processes, not {text!r}") from None
    if count < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, not {count}")
    return count


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="tcirl-drake", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="teach, learn, extend and collaborate on a scenario")
    run.add_argument("scenario", help="scenario YAML file (see scenarios/README.md)")
    run.add_argument("--out", help="output folder (default out/<scenario name>)")
    run.add_argument("--json", help="also write the report as JSON to this file")
    run.add_argument("--scripted", action="store_true",
                     help="no physics: scripted demonstrations and collaboration (fast)")
    run.add_argument("--no-meshcat", action="store_true", help="no live Meshcat and no replay file")
    _dask_arguments(run, "the demonstrations and the person alone",
                    "one per demonstration, at least one per core")
    run.set_defaults(func=_cmd_run)
    learn = sub.add_parser("learn", help="learn from your own demonstration logs")
    learn.add_argument("logs", nargs="+", help="demonstration logs (JSON Lines, see README)")
    learn.add_argument("--extend", metavar="HxW", help="extend the model to this grid, e.g. 4x3")
    learn.add_argument("--after", metavar="L1,L2", help="plan from the state after these placements")
    learn.add_argument("--p-he", type=float, default=0.2, help="demonstration error probability")
    learn.add_argument("--gamma", type=float, default=0.9, help="discount of eqs. 22-23")
    learn.add_argument("--planner", choices=PLANNERS, default="auto",
                       help="exact value iteration, receding-horizon, or chosen by grid size")
    learn.set_defaults(func=_cmd_learn)
    table3 = sub.add_parser("table3", help="run the Table III suite and print the table")
    table3.add_argument("folder", nargs="?", default="scenarios/table3",
                        help="folder of scenario files, one per process and hand preference")
    table3.add_argument("--sizes", default="2x5,4x3", help="collaboration sizes (HxW, comma-separated)")
    table3.add_argument("--scripted", action="store_true", help="no physics (seconds, not minutes)")
    table3.add_argument("--out", default="out/table3", help="output folder of the runs")
    table3.add_argument("--json", help="also write the rows as JSON to this file")
    _dask_arguments(table3)
    table3.set_defaults(func=_cmd_table3)
    sweep = sub.add_parser("sweep", help="run many variants of a scenario on Dask")
    sweep.add_argument("sweep", help="sweep YAML file (see scenarios/sweeps/README.md)")
    sweep.add_argument("--out", help="output folder (default out/sweeps/<sweep name>)")
    sweep.add_argument("--set", action="append", metavar="FIELD=VALUES",
                       help="replace or add an axis, e.g. random_seed=[0,1,2] (repeatable)")
    _dask_arguments(sweep)
    sweep.set_defaults(func=_cmd_sweep)
    show = sub.add_parser("show", help="serve the scenario's workcell in Meshcat")
    show.add_argument("scenario", help="scenario YAML file")
    show.add_argument("--html", help="write a self-contained static page instead of serving")
    show.add_argument("--screenshot", metavar="PNG",
                      help="with --html: also render the page in headless Chromium to this PNG")
    show.add_argument("--port", type=int, default=None, help="port (default: a free one)")
    show.add_argument("--seconds", type=float, default=0.5,
                      help="simulated seconds to record with --html")
    show.set_defaults(func=_cmd_show)
    diagram = sub.add_parser("diagram", help="write the station and collaboration diagrams as Graphviz")
    diagram.add_argument("scenario", help="scenario YAML file")
    diagram.add_argument("--out", default="diagrams",
                         help="folder for station.dot and collaboration.dot (and .svg)")
    diagram.set_defaults(func=_cmd_diagram)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except USER_ERRORS + (CliError,) as e:
        print(f"tcirl-drake: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("tcirl-drake: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
