"""Command-line interface: a thin shell over the Python API (no physics here).

Exit codes: 0 success, 2 bad input (nothing written), 3 simulation diverged (nothing written).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from . import __version__
from .params import ScenarioError

EXIT_OK, EXIT_BAD_INPUT, EXIT_DIVERGED = 0, 2, 3


def _metrics_document(scenario, result) -> dict:
    return {"dcffr_version": __version__, "scenario": scenario.name,
            "scenario_hash": scenario.hash(), "status": result.status[0],
            "metrics": result.metrics(0)}


def cmd_run(args: argparse.Namespace) -> int:
    from .results import write_run_outputs
    from .scenario import load_scenario
    from .solver import simulate

    scenario = load_scenario(args.scenario)
    result = simulate(scenario, record=True)
    if not result.ok(0):
        print(f"error: simulation {result.status[0]}; no output written", file=sys.stderr)
        return EXIT_DIVERGED
    doc = _metrics_document(scenario, result)
    write_run_outputs(Path(args.out), result, doc)
    if args.json:
        print(json.dumps(doc, indent=2))
    else:
        print(f"wrote {Path(args.out) / 'timeseries.csv'} and {Path(args.out) / 'metrics.json'}")
    return EXIT_OK


def cmd_reproduce(args: argparse.Namespace) -> int:
    from .paper.reproduce import reproduce

    reproduce(Path(args.out), model=args.model)
    return EXIT_OK


def cmd_sweep(args: argparse.Namespace) -> int:
    from .sweep import run_sweep_file

    run_sweep_file(Path(args.sweep), Path(args.out), scheduler=args.scheduler,
                   workers=args.workers, chunk_size=args.chunk_size)
    return EXIT_OK


def cmd_stability(args: argparse.Namespace) -> int:
    from .scenario import load_scenario
    from .stability import analyse, loop_model, result_document
    from .stability.outputs import write_stability_outputs

    scenario = load_scenario(args.scenario)
    result = analyse(scenario, pade_order=args.pade_order)
    doc = {"dcffr_version": __version__, "scenario": scenario.name,
           "scenario_hash": scenario.hash(), **result_document(result)}
    if args.out:
        write_stability_outputs(Path(args.out), loop_model(scenario), result, doc)
    if args.json:
        print(json.dumps(doc, indent=2))
    else:
        gm = "none" if doc["gain_margin"] is None else f"{doc['gain_margin']:.3g}"
        dm = "none" if doc["delay_margin_s"] is None else f"{doc['delay_margin_s']:.3g} s"
        print(f"{scenario.name}: {'stable' if result.stable else 'UNSTABLE'}; gain margin {gm}, "
              f"delay margin {dm} at K = {result.gain_mw_per_hz:g} MW/Hz and "
              f"{result.delay_s:g} s delay")
        for t, k in result.max_stable_gain:
            print(f"  delay {t:6.3f} s: largest stable gain {k:.4g} MW/Hz")
        if args.out:
            print(f"wrote {Path(args.out)}")
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="dcffr", description="Fast frequency response from data centers.")
    parser.add_argument("--version", action="version", version=f"dcffr {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="simulate one scenario file")
    run.add_argument("scenario", help="scenario TOML file")
    run.add_argument("--out", required=True, help="output folder (timeseries.csv, metrics.json)")
    run.add_argument("--json", action="store_true", help="print the metrics as JSON")
    run.set_defaults(func=cmd_run)

    rep = sub.add_parser("reproduce", help="redo the paper's case study and write the report")
    rep.add_argument("--out", default="out/reproduce", help="output folder")
    rep.add_argument("--model", choices=("aggregate", "network", "both"), default="both")
    rep.set_defaults(func=cmd_reproduce)

    sw = sub.add_parser("sweep", help="run a parameter sweep (resumable)")
    sw.add_argument("sweep", help="sweep TOML file")
    sw.add_argument("--out", required=True, help="output folder")
    sw.add_argument("--scheduler", default=None, help="Dask scheduler address tcp://HOST:PORT")
    sw.add_argument("--workers", type=int, default=None, help="start a local Dask cluster with N workers")
    sw.add_argument("--chunk-size", type=int, default=None, help="scenarios per chunk (default: automatic)")
    sw.set_defaults(func=cmd_sweep)

    st = sub.add_parser("stability", help="small-signal stability of the data-center loop "
                        "(aggregate grid): margins and largest stable gain vs delay")
    st.add_argument("scenario", help="scenario TOML file")
    st.add_argument("--out", default=None, help="output folder (stability.json, "
                    "max_stable_gain.csv, gain_vs_delay.png, bode.png, nyquist.png)")
    st.add_argument("--json", action="store_true", help="print the result as JSON only")
    st.add_argument("--pade-order", type=int, default=6,
                    help="order of the Padé delay approximation for the eigenvalues")
    st.set_defaults(func=cmd_stability)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except ScenarioError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
