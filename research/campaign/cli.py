"""The results campaign's command line, run from the repository's root::

    python -m research.campaign run [section.key=value ...] [--root DIR] [--only SPEC[:GLOB] ...] [--workers N] [--finish-by HH:MM] [--dry-run]
    python -m research.campaign collect [--root DIR] [--dest research/results/campaign]
    python -m research.campaign report [--check]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from seqrl.cli import Parser, run_parser


def cmd_campaign_run(args) -> int:
    from research.campaign import run as campaign

    if args.dry_run:
        from seqrl.experiments import load_spec, run_sweep

        for path, pattern in campaign.campaign_passes(args.specs, args.only):
            spec = load_spec(path, list(args.overrides))
            result = run_sweep(spec, campaign.sweep_dir_of(args.root, spec), dry_run=True, make_datasets=not args.no_make_datasets,
                               runs=pattern and [pattern], hooks=campaign.campaign_hooks(spec, path, list(args.overrides), args.results,
                                                            sweep_dir=campaign.sweep_dir_of(args.root, spec)))
            missing = f"\n{result.missing_report()}" if result.missing_datasets else ""
            print(f"{path.name}{f' ({pattern})' if pattern else ''}: {result.summary()}{missing}")
            for outcome in result.outcomes:
                if outcome.status == "running":
                    print(f"  running {outcome.name}: {outcome.error}")
        return 0
    from seqrl.experiments.timing import parse_finish_by

    finish_by = parse_finish_by(args.finish_by) if args.finish_by else None
    result = campaign.run_campaign(args.specs, args.root, args.workers, args.only, list(args.overrides),
                                   make_datasets=not args.no_make_datasets, results_dir=args.results,
                                   collect_finished=args.collect, finish_by=finish_by)
    for line in result.failed:
        print(f"research.campaign: failed: {line}", file=sys.stderr)
    return 1 if result.failed else 0


def cmd_campaign_collect(args) -> int:
    from research.campaign.run import collect

    summary = collect(args.root, args.dest)
    print(f"{summary.runs} finished runs, {summary.unfinished} unfinished; {len(summary.copied)} files written to {args.dest}")
    return 0


def cmd_campaign_report(args) -> int:
    from seqrl.config import ConfigError
    from research.campaign import report
    from research.campaign import datasets as dataset_report
    from research.campaign.run import DATASETS_DIR

    # a mistyped folder would give a page of pending runs, written over the real one
    for option, path, folder in (("--specs", args.specs, True), ("--results", args.results, True),
                                 ("--odt-results", args.odt_results, True), ("--doc", args.doc, False),
                                 ("--datasets-doc", args.datasets_doc, False), ("--readme", args.readme, False)):
        if not (Path(path).is_dir() if folder else Path(path).is_file()):
            raise ConfigError(f"{option} {path}: no such {'folder' if folder else 'page'} (the defaults are the "
                              "repository's: run `python -m research.campaign report` at its root)")
    paths = (args.specs, args.results, args.doc, args.images, args.odt_results)
    records = Path(args.results) / DATASETS_DIR
    if args.check:
        stale_pages = report.stale_pages(*paths, readme=args.readme)
        stale = []
        if Path(args.doc) in stale_pages:
            stale.append(f"{args.doc}: the campaign block differs from what {args.results} gives")
        stale += [f"{page}: the study page differs from what {args.results} gives" for page in stale_pages
                  if page not in (Path(args.doc), Path(args.readme))]
        if not dataset_report.check_report(records, args.datasets_doc):
            stale.append(f"{args.datasets_doc}: the statistics block differs from what {records} gives")
        if Path(args.readme) in stale_pages:
            stale.append(f"{args.readme}: the results at a glance differ from what {args.results} gives")
        for line in stale:
            print(f"research.campaign: {line} (run python -m research.campaign report)", file=sys.stderr)
        if not stale:
            print(f"{args.doc}, its study pages, {args.datasets_doc} and {args.readme}: the generated blocks match {args.results}")
        return 1 if stale else 0
    plots = report.write_report(*paths, readme=args.readme)
    dataset_report.write_report(records, args.datasets_doc)
    print(f"wrote the campaign block of {args.doc} and its study pages, {len(plots)} plots in {args.images}, the statistics of "
          f"{args.datasets_doc} and the results at a glance of {args.readme}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from research.campaign import report
    from research.campaign import run as campaign

    parser = Parser(prog="python -m research.campaign",
                    description="The results campaign: the specs of research/campaign/specs/ run in order, collected, reported.")
    commands = parser.add_subparsers(dest="campaign_command", required=True)
    p = commands.add_parser("run", help="run (or resume) every campaign spec in order, with its datasets and extra evaluations")
    p.add_argument("overrides", nargs="*", help="section.key=value for every run (e.g. a smoke test's train.steps=20)")
    p.add_argument("--specs", default=str(campaign.SPECS_DIR), help="the folder of campaign specs (default: %(default)s)")
    p.add_argument("--root", default=str(campaign.DEFAULT_ROOT), help="the sweeps' folder (default: %(default)s)")
    p.add_argument("--only", nargs="+", metavar="SPEC[:PATTERN]",
                   help="only these specs (file stem or spec name, e.g. 00_calibration), in this order; "
                        "SPEC:PATTERN only its runs matching the glob (e.g. '02_context_length:hopper,*')")
    p.add_argument("--workers", type=int, default=campaign.DEFAULT_WORKERS, help="runs at once (default: %(default)s)")
    p.add_argument("--results", default=str(campaign.RESULTS_DIR),
                   help="the committed results: a run finished there is not trained again (default: %(default)s)")
    p.add_argument("--collect", action="store_true",
                   help="copy each run's result files to --results as it finishes (what `campaign collect` copies)")
    p.add_argument("--no-make-datasets", action="store_true", help="a run whose dataset the store lacks fails, naming it, instead of making it first")
    p.add_argument("--finish-by", metavar="HH:MM",
                   help="until then, start only runs expected to end by then (from the spec's finished and committed "
                        "runs), in order across every spec; the others after them (for a machine whose run folders "
                        "may not outlive that time; also YYYY-MM-DDTHH:MM)")
    p.add_argument("--dry-run", action="store_true", help="list each spec's runs and missing datasets, run nothing")
    p.set_defaults(func=cmd_campaign_run)
    p = commands.add_parser("collect", help="copy the finished runs' small result files and the local datasets' records into the repository")
    p.add_argument("--root", default=str(campaign.DEFAULT_ROOT), help="default: %(default)s")
    p.add_argument("--dest", default=str(campaign.RESULTS_DIR), help="default: %(default)s")
    p.set_defaults(func=cmd_campaign_collect)
    p = commands.add_parser("report", help="write docs/results/README.md's campaign block, its plots and docs/datasets.md's statistics")
    p.add_argument("--specs", default=str(campaign.SPECS_DIR), help="default: %(default)s")
    p.add_argument("--results", default=str(campaign.RESULTS_DIR), help="default: %(default)s")
    p.add_argument("--doc", default=str(report.DOC), help="default: %(default)s")
    p.add_argument("--images", default=str(report.IMAGES), help="default: %(default)s")
    p.add_argument("--odt-results", default=str(report.ODT_RESULTS),
                   help="the collected ODT runs of the offline-vs-online table (default: %(default)s)")
    p.add_argument("--datasets-doc", default="docs/datasets.md", help="the page with the dataset statistics (default: %(default)s)")
    p.add_argument("--readme", default=str(report.README), help="the page with the results at a glance (default: %(default)s)")
    p.add_argument("--check", action="store_true", help="only say whether the pages match the files (exit 1 if not)")
    p.set_defaults(func=cmd_campaign_report)
    return parser


def main(argv: list[str] | None = None) -> int:
    return run_parser(build_parser(), argv)
