"""``pdrkit evaluate CORPUS_DIR --out DIR [--jobs N]`` and ``pdrkit evaluate --seed-tables``."""

from __future__ import annotations


def register(sub) -> None:
    p = sub.add_parser(
        "evaluate",
        help="run and score every recording with a .truth.json below a folder",
        description="Run the pipeline on every recording below CORPUS_DIR that has a <name>.truth.json "
        "sidecar (and on every recording that carries its own reference: RoNIN sequence folders against their Tango track, OxIOD syn/ sequences against their Vicon track) and write DIR/results.csv (one row per recording), DIR/summary.md (medians and worst "
        "cases by source and placement), DIR/summary.html (the table, linking reports written with --reports) and DIR/step_length_cv.{csv,md} (leave-one-source-out "
        "cross-validation of the step-length models). With --seed-tables, regenerate the seed report's "
        "Tables 1-3 in docs/accuracy.md instead.",
    )
    p.add_argument("corpus", nargs="?", metavar="CORPUS_DIR", help="folder searched for *.truth.json")
    p.add_argument("--out", help="output folder (created)")
    p.add_argument("--jobs", type=int, default=None, help="worker processes (default 2)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run the recordings on an existing Dask distributed cluster, e.g. tcp://HOST:8786 "
                        "(workers read them from the same paths; pip install 'pdrkit[cluster]')")
    p.add_argument("--profile", help="step-length profile from 'pdrkit calibrate' (default: built-in defaults)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    p.add_argument("--reports", action="store_true",
                   help="also write each recording's run outputs and report.html under DIR/reports/<path>/ "
                   "(runs every recording a second time), linked from DIR/summary.html")
    p.add_argument("--seed-tables", action="store_true",
                   help="regenerate the seed tables (CORPUS_DIR defaults to ../shared/data) into --docs")
    p.add_argument("--docs", help="markdown file whose generated block to replace: the seed tables with "
                   "--seed-tables (default docs/accuracy.md), else the corpus summary and cross-validation")
    p.set_defaults(func=main)


def main(args) -> int:
    import shlex
    import time

    from ..errors import PdrkitError

    if args.seed_tables:
        from .. import seedtables

        tables = seedtables.compute(args.corpus or seedtables.default_corpus())
        path = seedtables.update_docs(args.docs or seedtables.default_docs(), tables)
        print(f"wrote the seed tables into {path}")
        return 0
    if not args.corpus or not args.out:
        raise PdrkitError("give CORPUS_DIR and --out DIR (or --seed-tables)")
    from .. import evaluation
    from ..step_length import StepLengthProfile, load_profile

    if args.scheduler and args.jobs is not None:
        raise PdrkitError("--jobs is the number of local workers; with --scheduler the cluster has its own")
    jobs = evaluation.default_jobs() if args.jobs is None else args.jobs
    if jobs < 1:
        raise PdrkitError(f"--jobs must be at least 1; got {jobs}")
    profile = load_profile(args.profile) if args.profile else StepLengthProfile()
    tick = time.perf_counter()
    if args.scheduler:
        from ..batch import evaluate_corpus_on_dask

        evals = evaluate_corpus_on_dask(args.corpus, args.scheduler, profile=profile, progress=not args.no_progress)
    else:
        evals = evaluation.evaluate_corpus(args.corpus, jobs=jobs, profile=profile, progress=not args.no_progress)
    parts = ["pdrkit", "evaluate", args.corpus, "--out", args.out]
    parts += ["--scheduler", args.scheduler] if args.scheduler else ["--jobs", str(jobs)]
    if args.profile:
        parts += ["--profile", args.profile]
    command = " ".join(shlex.quote(a) for a in parts)
    csv, md = evaluation.write_results(evals, args.out, command=command)
    reports = _write_reports(evals, args.corpus, args.out, profile) if args.reports else set()
    from ..report import write_summary_html

    html = write_summary_html(evaluation.results_frame(evals), args.out, command=command, reports=reports)
    walks = [e.walk for e in evals if e.walk is not None]
    cv_paths = evaluation.write_cv(evaluation.cross_validate_step_length(walks), args.out)
    if args.docs:
        import datetime as _dt

        from .._version import __version__

        body = (f"Generated {_dt.date.today().isoformat()} by `{command}` (pdrkit {__version__}), "
                f"{time.perf_counter() - tick:.0f} s on "
                + (f"the Dask cluster {args.scheduler}" if args.scheduler else f"{jobs} worker(s)") + ".\n\n"
                + "\n".join(x for x in md.read_text().split("\n")[2:] if not x.startswith("Command:")).lstrip("\n")
                + "\n" + cv_paths[1].read_text())
        body = "\n".join("#" + x if x.startswith("## ") else x for x in body.split("\n"))
        evaluation.update_doc_block(args.docs, "corpus", body)
    n_ok = sum(e.row["status"] == "ok" for e in evals)
    print(f"{n_ok} of {len(evals)} recordings evaluated in {time.perf_counter() - tick:.0f} s; "
          f"wrote {csv}, {md}, {html}, {', '.join(str(p) for p in cv_paths)}")
    return 0


def _write_reports(evals, corpus, out, profile) -> set:
    """Run outputs with report.html of every recording evaluated without error, one after another;
    returns the paths of the recordings whose report was written."""
    from pathlib import Path

    from ..errors import PdrkitError
    from ..io import read
    from ..outputs import write_outputs
    from ..pipeline import run
    from ..report import write_report
    from ..report.summary import report_dir_for

    written = set()
    for e in evals:
        rel = e.row.get("path")
        if e.row.get("status") != "ok" or not rel:
            continue
        d = report_dir_for(out, rel)
        try:
            res = run(read(Path(corpus) / rel), profile=profile)
            write_outputs(res, d, figures=False)
            write_report(res, d)
            written.add(rel)
        except PdrkitError as err:
            print(f"  {rel}: no report ({err})")
    return written
