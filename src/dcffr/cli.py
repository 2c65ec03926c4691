"""Command-line interface: a thin shell over the Python API (no physics here).

Exit codes: 0 success, 1 could not finish writing (e.g. disk full; the output folder is left
as it was), 2 bad input (nothing written), 3 simulation diverged (nothing written),
130 interrupted (Ctrl-C). README "Exit codes and safety".
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from . import __version__
from .params import ScenarioError

EXIT_OK, EXIT_WRITE_FAILED, EXIT_BAD_INPUT, EXIT_DIVERGED, EXIT_INTERRUPTED = 0, 1, 2, 3, 130

OUT_REPLACED = ("DIR must be new, empty, or an earlier output of `dcffr {command}`, which is "
                "replaced as a whole (written in a temporary folder, renamed when complete); "
                "anything else needs --force")
OUT_RESUMED = ("DIR must be new, empty, or this same sweep (resumed: its finished chunks are "
               "kept, the table and manifest.json are overwritten file by file, each written "
               "atomically); anything else, a different sweep included, needs --force")


def _metrics_document(scenario, result) -> dict:
    from .results import event_documents, fleet_documents

    doc = {"dcffr_version": __version__, "scenario": scenario.name,
           "scenario_hash": scenario.hash(), "status": result.status[0],
           "metrics": result.metrics(0), "events": event_documents(scenario)}
    if scenario.notes:
        doc["notes"] = list(scenario.notes)
    if scenario.fleets:
        doc["fleets"] = fleet_documents(result)
    return doc


def _print_notes(scenario) -> None:
    for note in scenario.notes:
        print(f"note: {note}", file=sys.stderr)


def cmd_run(args: argparse.Namespace) -> int:
    from .io.files import check_output_dir, remove_output_dir, staged_output_dir
    from .results import is_run_output, write_run_outputs
    from .scenario import load_scenario
    from .solver import simulate
    from .sweep.runner import estimate_run

    scenario = load_scenario(args.scenario)
    out = check_output_dir(args.out, "run", is_run_output, args.force)
    estimate_run(scenario, out, args.allow_large)
    _print_notes(scenario)
    result = simulate(scenario, record=True)
    if not result.ok(0):
        earlier = out.is_dir() and is_run_output(out)
        if earlier:
            remove_output_dir(out)
        print(f"error: simulation {result.status[0]}; no output written"
              + ("; the earlier output in --out was removed" if earlier else ""), file=sys.stderr)
        return EXIT_DIVERGED
    doc = _metrics_document(scenario, result)
    with staged_output_dir(out) as tmp:
        write_run_outputs(tmp, result, doc)
    if args.json:
        print(json.dumps(doc, indent=2))
    else:
        sites = "".join(f", {out / f['sites_file']}" for f in doc.get("fleets", []))
        print(f"wrote {out / 'timeseries.csv'}{sites} and {out / 'metrics.json'}")
    return EXIT_OK


def is_reproduce_output(folder: Path) -> bool:
    """Whether ``folder`` holds a report written by ``dcffr reproduce`` and nothing else."""
    try:
        man = json.loads((folder / "manifest.json").read_text())
        files = set(man["files"]) if "scenario_hashes" in man else set()
    except (OSError, ValueError, KeyError, TypeError):
        return False
    return bool(files) and all(p.name in files for p in folder.iterdir())


def cmd_reproduce(args: argparse.Namespace) -> int:
    from .io.files import check_output_dir, staged_output_dir
    from .paper.reproduce import reproduce

    out = check_output_dir(args.out, "reproduce", is_reproduce_output, args.force)
    with staged_output_dir(out) as tmp:
        reproduce(tmp, model=args.model)
    print(f"wrote {out / 'report.html'}", file=sys.stderr)
    return EXIT_OK


def cmd_sweep(args: argparse.Namespace) -> int:
    from .sweep import run_sweep_file

    run_sweep_file(Path(args.sweep), Path(args.out), scheduler=args.scheduler,
                   workers=args.workers, chunk_size=args.chunk_size, force=args.force,
                   allow_large=args.allow_large)
    return EXIT_OK


def is_stability_output(folder: Path) -> bool:
    """Whether ``folder`` holds only what ``dcffr stability`` writes."""
    from .io.files import holds_only
    from .stability.outputs import OUTPUT_FILES

    return holds_only(folder, "stability.json", OUTPUT_FILES)


def cmd_stability(args: argparse.Namespace) -> int:
    from .io.files import check_output_dir, staged_output_dir
    from .scenario import load_scenario
    from .stability import analyse, result_document
    from .stability.outputs import write_stability_outputs

    scenario = load_scenario(args.scenario)
    out = None if args.out is None else check_output_dir(args.out, "stability",
                                                          is_stability_output, args.force)
    result = analyse(scenario, pade_order=args.pade_order)
    doc = {"dcffr_version": __version__, "scenario": scenario.name,
           "scenario_hash": scenario.hash(), **result_document(result)}
    if out is not None:
        with staged_output_dir(out) as tmp:
            write_stability_outputs(tmp, result, doc)
    if args.json:
        print(json.dumps(doc, indent=2))
        return EXIT_OK
    gm = "none" if doc["gain_margin"] is None else f"{doc['gain_margin']:.3g}"
    dm = "none" if doc["delay_margin_s"] is None else f"{doc['delay_margin_s']:.3g} s"
    print(f"{scenario.name}: {'stable' if result.stable else 'UNSTABLE'}; gain margin {gm}, "
          f"delay margin {dm} at K = {result.gain_mw_per_hz:g} MW/Hz and "
          f"{result.delay_s:g} s delay")
    if len(result.eigenvalues):
        least = min(range(len(result.damping_ratios)), key=result.damping_ratios.__getitem__)
        mode = result.eigenvalues[least]
        print(f"  least damped mode {mode.real:.4g} ± {abs(mode.imag):.4g}j 1/s, damping ratio "
              f"{result.damping_ratios[least]:.3g}")
    for t, k in result.max_stable_gain:
        print(f"  delay {t:6.3f} s: largest stable gain {k:.4g} MW/Hz")
    if out is not None:
        print(f"wrote {out}")
    return EXIT_OK


def _out_options(p: argparse.ArgumentParser, what: str, rule: str, **kw) -> None:
    p.add_argument("--out", metavar="DIR", help=f"output folder ({what}); {rule}", **kw)
    p.add_argument("--force", action="store_true",
                   help="replace --out as a whole whatever it holds (its content is deleted)")


def _large_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--allow-large", action="store_true",
                   help="run although the estimate is above 1 GiB of memory or disk or 1 h of "
                        "compute (what cannot fit in free memory or disk is refused anyway)")


def cmd_replay(args: argparse.Namespace) -> int:
    from .io.files import check_output_dir, staged_output_dir
    from .io.frequency import read_frequency
    from .replay.report import is_replay_output, summary_document, write_replay_outputs
    from .replay.money import (add_net_value, add_wear_cost, net_value_curve,
                               parse_contracted_mw, read_prices, scale_first_service)
    from .replay.run import load_site, replay

    out = check_output_dir(args.out, "replay", is_replay_output, args.force)
    sites = [load_site(p) for p in args.site]
    curve_labels = None
    if args.contracted_mw is not None:       # one variant per level, all in one batched pass
        levels = parse_contracted_mw(args.contracted_mw)
        variants, curve_labels = [], []
        for site in sites:
            for mw, v in zip(levels, scale_first_service(site, levels)):
                variants.append(v)
                curve_labels += [(site.name, dc.name, mw) for dc in v.datacenters]
        sites = variants
    if args.battery_cost is not None and not (args.battery_cost >= 0.0 and args.currency):
        raise ScenarioError(f"--battery-cost = {args.battery_cost!r}: must be >= 0 per kWh of "
                            "capacity lost, with --currency naming the currency")
    if args.prices is not None:
        if args.battery_cost is None:
            raise ScenarioError("--prices: the net value needs the battery wear too: give "
                                "--battery-cost (per kWh of capacity lost) and --currency")
        if not any(dc.control.service for site in sites for dc in site.datacenters):
            raise ScenarioError("--prices: no site has a contracted service (availability "
                                "revenue needs [[datacenter.control.service]])")
    recording = read_frequency(args.trace, time_column=args.time_column,
                               frequency_column=args.frequency_column, unit=args.unit,
                               nominal_hz=args.nominal, gaps=args.gaps,
                               temperature_column=args.temperature_column)
    prices = None if args.prices is None else read_prices(args.prices, recording)
    if prices is not None:
        prices.check(sites)
    result = replay(recording, sites, interpolation=args.interpolation,
                    temperature_c=args.temperature_c, chemistry=args.chemistry, prices=prices)
    del recording             # 16 B/sample: freed before the outputs are drawn
    if args.battery_cost is not None:
        add_wear_cost(result, args.battery_cost, args.currency)
    if prices is not None:
        add_net_value(result.summaries, args.currency)
    extra = {"interpolation": args.interpolation}
    if prices is not None:
        extra["prices_file"] = {"path": prices.path, "sha256": prices.sha256}
    doc = summary_document(result, extra, None if curve_labels is None else
                           net_value_curve(curve_labels, result.summaries))
    with staged_output_dir(out) as tmp:
        write_replay_outputs(tmp, result, doc)
    if args.json:
        print(json.dumps(doc, indent=2))
    else:
        for name, s in zip(result.lane_names, result.summaries):
            years = s["years_to_80_percent"]
            print(f"{name}: {s['activations']} activations, UPS {s['energy_discharged_mwh']:.4g} "
                  f"MWh out / {s['energy_charged_mwh']:.4g} MWh in, "
                  f"{s['equivalent_full_cycles']:.3g} EFC, SOC min {s['soc_min']:.4f}, fade "
                  f"{100 * s['capacity_fade_fraction']:.4f} % (80 % in "
                  f"{'> 100' if years is None else f'{years:.1f}'} years), IT deferred "
                  f"{s['it_energy_deferred_mwh']:.4g} MWh")
        print(f"wrote {out} (summary.json, timeseries.parquet, report.html, plots)")
    return EXIT_OK


def is_qualify_output(folder: Path) -> bool:
    """Whether ``folder`` holds only what ``dcffr qualify`` writes."""
    from .products.report import is_qualify_output as own

    return own(folder)


def cmd_qualify(args: argparse.Namespace) -> int:
    from .io.files import check_output_dir, staged_output_dir
    from .products.qualify import full_document, json_document, qualify
    from .products.report import write_qualify_outputs

    out = None if args.out is None else check_output_dir(args.out, "qualify",
                                                          is_qualify_output, args.force)
    site, results = qualify(args.site, args.product, resolution_mw=args.resolution_mw)
    if out is not None:
        with staged_output_dir(out) as tmp:
            write_qualify_outputs(tmp, site.name, results, full_document(site, results))
    if args.json:
        print(json.dumps(json_document(site, results), indent=2))
        return EXIT_OK
    print(f"{site.name}: which services it can sell (MW; docs/qualify.md)")
    print(f"  {'product':18s} {'max_mw':>8s}  {'with unverified':>15s}  binding")
    for q in results:
        print(f"  {q.product.id:18s} {q.max_mw:8.3f}  {q.max_mw_with_unverified_rules:15.3f}  "
              f"{q.binding}")
    if out is not None:
        print(f"wrote {out} (qualify.json, qualify.csv, report.html, one PNG per product and test)")
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="dcffr", description="Fast frequency response from data centers.")
    parser.add_argument("--version", action="version", version=f"dcffr {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="simulate one scenario file")
    run.add_argument("scenario", help="scenario TOML file")
    _out_options(run, "timeseries.csv, metrics.json (and <fleet>_sites.parquet per fleet)",
                 OUT_REPLACED.format(command="run"),
                 required=True)
    run.add_argument("--json", action="store_true", help="print the metrics as JSON")
    _large_option(run)
    run.set_defaults(func=cmd_run)

    rep = sub.add_parser("reproduce", help="redo the paper's case study and write the report")
    _out_options(rep, "report.html, report.md, tables, figures; default out/reproduce",
                 OUT_REPLACED.format(command="reproduce"), default="out/reproduce")
    rep.add_argument("--model", choices=("aggregate", "network", "both"), default="both")
    rep.set_defaults(func=cmd_reproduce)

    sw = sub.add_parser(
        "sweep", help="run a parameter sweep (resumable)",
        description="Run a sweep file: a base scenario with axes over its parameters (README "
        "'Parameter sweeps'), or site = SITE.toml with [replay] traces = [...] and axes over "
        "site parameters and replay.trace: every trace replayed once through its site variants "
        "(docs/replay.md, 'Sweeps over traces'). One table row per scenario, or per trace × "
        "variant. Bad sweep file: exit 2, nothing written.")
    sw.add_argument("sweep", help="sweep TOML file")
    _out_options(sw, "metrics.parquet, metrics.csv, chunks/, manifest.json", OUT_RESUMED,
                 required=True)
    sw.add_argument("--scheduler", default=None, help="Dask scheduler address tcp://HOST:PORT")
    sw.add_argument("--workers", type=int, default=None, help="start a local Dask cluster with N workers")
    sw.add_argument("--chunk-size", type=int, default=None,
                    help="scenarios per chunk (default: automatic; at most 256 MB per chunk); "
                    "replay sweeps: site variants per replay pass over one trace (default: all "
                    "of them, within the memory cap)")
    _large_option(sw)
    sw.set_defaults(func=cmd_sweep)

    st = sub.add_parser("stability", help="small-signal stability of the data-center loop "
                        "(aggregate grid): margins and largest stable gain vs delay")
    st.add_argument("scenario", help="scenario TOML file")
    _out_options(st, "stability.json, max_stable_gain.csv, gain_vs_delay.png, bode.png, "
                 "nyquist.png; none written without --out",
                 OUT_REPLACED.format(command="stability"))
    st.add_argument("--json", action="store_true", help="print the result as JSON only")
    st.add_argument("--pade-order", type=int, default=6,
                    help="order of the Padé delay approximation for the eigenvalues")
    st.set_defaults(func=cmd_stability)

    rp = sub.add_parser(
        "replay", help="replay measured grid frequency through a site, open loop: battery "
        "cycling and ageing, compute service, activity (docs/replay.md)",
        description="Replay a frequency recording (CSV or Parquet; several files = one "
        "recording) through the site's data centers. Writes summary.json, timeseries.parquet, "
        "PNG plots with their CSVs, report.html and, for product sites, delivery_failures.csv "
        "(every failure) into --out. Bad input: exit 2, nothing written.")
    rp.add_argument("trace", nargs="+", help="frequency file(s), CSV or Parquet")
    rp.add_argument("--site", required=True, action="append",
                    help="SITE.toml ([datacenter] sections); repeat for several site variants")
    _out_options(rp, "summary.json, timeseries.parquet, report.html, PNG plots and their "
                 "CSVs", OUT_REPLACED.format(command="replay"), required=True)
    rp.add_argument("--json", action="store_true", help="print summary.json to stdout")
    rp.add_argument("--time-column", default=None, help="time column (default: found by name)")
    rp.add_argument("--frequency-column", default=None,
                    help="frequency column (default: found by name)")
    rp.add_argument("--unit", default="hz", choices=("hz", "mhz", "hz-deviation",
                                                     "mhz-deviation"))
    rp.add_argument("--nominal", type=float, default=None,
                    help="nominal frequency [Hz] (default: detected, 50 or 60)")
    rp.add_argument("--gaps", default="skip", choices=("skip", "hold", "fail"),
                    help="skip (default): state carried across, gap time in no statistic")
    rp.add_argument("--interpolation", default="hold", choices=("hold", "linear"))
    temp = rp.add_mutually_exclusive_group()
    temp.add_argument("--temperature-c", type=float, default=None,
                      help="cell temperature [°C], constant, -40 to 80 (default 25)")
    temp.add_argument("--temperature-column", default=None, metavar="NAME",
                      help="cell temperature [°C] per sample from this column of the trace "
                      "(every kept sample needs a value within -40 to 80 °C); summary.json's "
                      "temperature_c is then its time-weighted mean")
    rp.add_argument("--chemistry", default="lfp", choices=("lfp", "nmc"))
    rp.add_argument("--battery-cost", type=float, default=None,
                    help="battery cost per kWh of capacity lost (needs --currency)")
    rp.add_argument("--currency", default=None, help="currency of the money figures")
    rp.add_argument("--prices", default=None,
                    help="availability prices CSV, columns time (s from the trace start, or "
                    "ISO-8601) and price_per_mw_h for all services, or one "
                    "price_per_mw_h_<product id> per contracted product (each held to the next "
                    "row); needs --battery-cost and --currency: availability revenue (per "
                    "service) and net value per year")
    rp.add_argument("--contracted-mw", default=None,
                    help="levels of the first service's contracted MW, 'a,b,c' or "
                    "'start:stop:count': each level is one variant of every site, all replayed "
                    "in one batched pass; writes the net value curve (net_value.png)")
    rp.set_defaults(func=cmd_replay)

    qu = sub.add_parser(
        "qualify", help="which frequency-response products a site can sell, how many MW of each "
        "(capability and prequalification tests; docs/qualify.md)",
        description="Capability of the site for each product (power, energy, timing), then the "
        "product's prequalification tests on the prescribed-frequency grid; the largest MW "
        "passing every test by a batched bisection. Bad input: exit 2, nothing written.")
    qu.add_argument("site", help="SITE.toml ([datacenter] sections, one data center; its "
                    "control is replaced by the candidate product)")
    qu.add_argument("--product", required=True,
                    help="a product id, a product TOML file, a comma-separated list, or 'all'")
    _out_options(qu, "qualify.json, qualify.csv, report.html, one PNG and CSV per product and "
                 "test; none written without --out", OUT_REPLACED.format(command="qualify"))
    qu.add_argument("--json", action="store_true", help="print the result as JSON only")
    qu.add_argument("--resolution-mw", type=float, default=0.01,
                    help="resolution of the largest passing MW [MW] (default 0.01)")
    qu.set_defaults(func=cmd_qualify)
    return parser


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        return args.func(args)
    except ScenarioError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("dcffr: interrupted; the output folder is left as it was (a sweep resumes "
              "where it stopped)", file=sys.stderr)
        return EXIT_INTERRUPTED
    except OSError as exc:
        print(f"error: could not finish writing ({exc}); --out keeps its earlier content "
              "(a sweep: its finished chunks)", file=sys.stderr)
        return EXIT_WRITE_FAILED


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
